import json

import h5py
from click.testing import CliRunner

from gridnav.cli import main
from gridnav.validate import validate


def test_demo_renders_a_bundled_scene(tmp_path):
    out = tmp_path / "demo"
    result = CliRunner().invoke(main, ["demo", "-o", str(out), "--size", "16", "--samples", "2"])
    assert result.exit_code == 0, result.output
    path = out / "kitchen.h5"
    assert validate(path) == []
    assert (out / "kitchen_preview.png").stat().st_size > 0
    facts = json.loads(result.output.strip().splitlines()[-1])
    assert facts["env_name"] == "kitchen" and facts["views_per_state"] == 2 and facts["cells"] >= 20
    with h5py.File(path) as f:
        assert f["observations/rgb"].shape[1:] == (2, 16, 16, 3)
        assert f["observations/rgb"][()].std() > 10  # real renders, not blank images
        assert json.loads(f.attrs["provenance"])["gl_backend"] in ("egl", "osmesa")


def test_demo_without_the_scene_is_a_clean_error(tmp_path):
    result = CliRunner().invoke(main, ["demo", "-o", str(tmp_path), "--scene", str(tmp_path / "none.xml")])
    assert result.exit_code == 1 and "none.xml" in result.output and "pass --scene" in result.output

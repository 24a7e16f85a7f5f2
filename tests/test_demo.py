import json

import h5py
from click.testing import CliRunner

from gridnav.cli import main
from gridnav.demo import FLOOR_PLAN, parse_plan
from gridnav.validate import validate


def test_parse_plan_orientation():
    free = parse_plan("###\n#..\n#.#\n")
    # row 0 of the text is the largest y; columns are x
    assert free.shape == (3, 3)
    assert free[1, 1] and free[2, 1] and free[1, 0] and not free[0, 1] and not free[1, 2]


def test_demo_writes_a_valid_rendered_grid(tmp_path):
    out = tmp_path / "demo"
    result = CliRunner().invoke(main, ["demo", "-o", str(out), "--size", "16", "--views", "2"])
    assert result.exit_code == 0, result.output
    path = out / "demo.h5"
    assert validate(path) == []
    assert (out / "demo_preview.png").stat().st_size > 0
    cells = int(parse_plan(FLOOR_PLAN).sum())
    with h5py.File(path) as f:
        assert f["observations/rgb"].shape == (4 * cells, 2, 16, 16, 3)
        rgb = f["observations/rgb"][()]
        provenance = json.loads(f.attrs["provenance"])
    assert rgb.std() > 10  # real renders, not blank images
    assert len({v.tobytes() for v in rgb[:, 0]}) > cells  # views differ between states
    assert provenance["gl"] == "egl" and provenance["renderer"].startswith("mujoco")

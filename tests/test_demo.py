import json

import h5py
import pytest
from click.testing import CliRunner

from gridnav.cli import main
from gridnav.data.validate import validate


@pytest.mark.slow
def test_demo_renders_trains_and_evaluates(tmp_path):
    out, data = tmp_path / "demo", tmp_path / "data"
    args = ["demo", "-o", str(out), "--data", str(data), "--scenes", "tiny_bathroom", "--scenes", "bathroom",
            "--size", "40", "--samples", "2", "--image-size", "40", "--steps", "600", "--episodes", "8",
            "--workers", "1", "--pretrain-samples", "2000"]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 0, result.output
    for name in ("tiny_bathroom", "bathroom"):
        assert validate(data / f"{name}.h5") == []
    assert (out / "tiny_bathroom_preview.png").stat().st_size > 0
    # the paper's task with the trainer's defaults: a random target every episode, pretraining first
    from gridnav.data.dataset import load_grid
    from gridnav.data.grid import central_state
    from merlin.config import TrainConfig

    saved = json.loads((out / "merlin" / "config.json").read_text())
    assert saved["targets"] is None and saved["pretrain_samples"] == 2000
    defaults = TrainConfig()
    assert all(saved[name] == getattr(defaults, name) for name in ("algo", "shaping", "aux_actions", "imitation"))
    assert json.loads((out / "merlin" / "summary.json").read_text())["pretrain"]["samples"] >= 2000
    report = json.loads((out / "merlin" / "evaluation.json").read_text())
    assert [e["env"] for e in report["environments"]] == ["tiny_bathroom", "bathroom"]
    assert report["overall"]["episodes"] == 8 and "| **overall** |" in result.output
    last = result.output.strip().splitlines()[-1]  # the time it took, by stage, at the end
    assert last.startswith("the main job took ") and ": renders " in last and ", training " in last, last
    with h5py.File(data / "bathroom.h5") as f:
        assert f["observations/rgb"].shape[1:] == (2, 40, 40, 3)
    # run again toward one fixed target per room: the renders are up to date and reused
    before = (data / "bathroom.h5").stat().st_mtime_ns
    result = CliRunner().invoke(main, [*args, "--targets", "central"])
    assert result.exit_code == 0 and "bathroom.h5: up to date" in result.output
    assert (data / "bathroom.h5").stat().st_mtime_ns == before
    saved = json.loads((out / "merlin" / "config.json").read_text())  # the run replaced, its most central states
    assert saved["targets"] == [[central_state(load_grid(data / f"{n}.h5").shortest_path)]
                                for n in ("tiny_bathroom", "bathroom")]


def test_data_command_and_unknown_scene(tmp_path):
    result = CliRunner().invoke(main, ["data", "-o", str(tmp_path), "--scenes", "tiny_bathroom", "--size", "16",
                                       "--samples", "1", "--workers", "1"])
    assert result.exit_code == 0, result.output
    assert validate(tmp_path / "tiny_bathroom.h5") == []
    result = CliRunner().invoke(main, ["data", "-o", str(tmp_path), "--scenes", "attic"])
    assert result.exit_code == 1 and "no bundled scene 'attic'" in result.output
    # several scenes: the option repeated or one comma-separated value, every name checked before any render
    small = ["--size", "16", "--samples", "1", "--workers", "1"]
    result = CliRunner().invoke(main, ["data", "-o", str(tmp_path / "two"), "--scenes", "tiny_bathroom,attic", *small])
    assert result.exit_code == 1 and "no bundled scene 'attic'" in result.output and not (tmp_path / "two").exists()
    result = CliRunner().invoke(main, ["data", "-o", str(tmp_path), "--scenes", "tiny_bathroom,tiny_bathroom", *small])
    assert result.exit_code == 0 and result.output.count("tiny_bathroom.h5: up to date") == 2


def test_demo_refuses_unknown_targets_before_any_work(tmp_path):
    import pytest

    from gridnav.errors import GridnavError
    from merlin.demo import DemoConfig, run_demo

    with pytest.raises(GridnavError, match="central or random"):
        run_demo(DemoConfig(out=tmp_path / "demo", data=tmp_path / "data", targets="corner"))
    assert not (tmp_path / "data").exists() and not (tmp_path / "demo").exists()

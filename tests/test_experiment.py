import csv
import json

import cv2
import numpy as np
from click.testing import CliRunner

from conftest import make_grid
from gridnav.cli import main
from gridnav.dataset import write_grid


def test_experiment_table(tmp_path):
    files = []
    for seed, name in ((0, "left"), (1, "right")):
        path = tmp_path / f"{name}.h5"
        write_grid(path, make_grid(np.ones((2, 2), bool), views=1, size=40, seed=seed, name=name))
        files.append(str(path))
    out = tmp_path / "report"
    args = ["experiment", "table", "--data", *files, "--out", str(out), "--steps", "300", "--seeds", "2",
            "--workers", "1", "--envs-per-worker", "2", "--image-size", "40", "--max-steps", "20", "--episodes", "8"]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 0, result.output
    table = json.loads((out / "table.json").read_text())
    assert [row["model"] for row in table["rows"]] == ["Expert_1", "Expert_2", "Joint Expert", "MERLIN"]
    assert table["environments"] == ["left", "right"]
    merlin = table["rows"][-1]
    assert merlin["seeds"] == 2 and merlin["rc_accuracy_pct"] is not None and merlin["success_pct"]["n"] == 2
    assert table["rows"][0]["rc_accuracy_pct"] is None  # zhu2017 has no room classifier
    markdown = (out / "table.md").read_text()
    assert "| MERLIN |" in markdown and "±" in markdown and "left ep. length" in markdown
    rows = list(csv.DictReader(open(out / "table.csv")))
    assert len(rows) == 4 and rows[-1]["model"] == "MERLIN"
    assert cv2.imread(str(out / "curves.png")) is not None
    runs = sorted(p.name for p in (out / "runs").iterdir())
    assert len(runs) == 8 and "merlin_seed1" in runs
    # made again with the same options, the finished runs are reused, not trained again
    before = (out / "runs" / "merlin_seed0" / "checkpoint.pt").stat().st_mtime_ns
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 0 and "training Expert" not in result.output and "training MERLIN" not in result.output
    assert (out / "runs" / "merlin_seed0" / "checkpoint.pt").stat().st_mtime_ns == before


def test_experiment_table_needs_two_files(tmp_path, grid_file):
    result = CliRunner().invoke(main, ["experiment", "table", "--data", str(grid_file), "--out", str(tmp_path / "r")])
    assert result.exit_code == 2 and "at least two" in result.output

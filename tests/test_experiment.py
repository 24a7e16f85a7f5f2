import csv
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner
from conftest import make_grid

from gridnav.cli import main
from gridnav.data.dataset import write_grid


@pytest.mark.slow
def test_experiment_table(tmp_path):
    files = []
    for seed, name in ((0, "left"), (1, "right")):
        path = tmp_path / f"{name}.h5"
        write_grid(path, make_grid(np.ones((2, 2), bool), views=1, size=40, seed=seed, name=name))
        files.append(str(path))
    out = tmp_path / "report"
    args = ["experiment", "table", "--data", *files, "--out", str(out), "--steps", "300", "--seeds", "2",
            "--workers", "1", "--envs-per-worker", "2", "--image-size", "40", "--max-steps", "20", "--episodes", "8",
            "--targets", "1;2,3", "--algo", "a2c",  # in-process (the experiment does not depend on the engine)
            "--pretrain-samples", "0"]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 0, result.output
    table = json.loads((out / "table.json").read_text())
    assert [row["model"] for row in table["rows"]] == ["Expert_1", "Expert_2", "Joint Expert", "MERLIN",
                                                       "Random walk"]
    assert table["environments"] == ["left", "right"]
    assert len(table["runs"]) == 10 and [e["env"] for e in table["runs"][0]["evaluation"]["environments"]] == \
        ["left", "right"]
    assert [r["label"] for r in table["runs"][:2]] == ["Expert_1", "Expert_1"]  # the ablation's key for a run
    merlin, walk = table["rows"][-2:]
    assert merlin["seeds"] == 2 and merlin["rc_accuracy_pct"] is not None and merlin["success_pct"]["n"] == 2
    assert table["rows"][0]["rc_accuracy_pct"] is None  # zhu2017 has no room classifier
    markdown = (out / "table.md").read_text()
    assert "| MERLIN |" in markdown and "±" in markdown and "left ep. length" in markdown
    # the tests: every trained model against MERLIN on the primary metrics, two seeds a side
    tested = {(t["model"], t["metric"]): t for t in table["tests"]}
    assert set(tested) == {(m, k) for m in ("Expert_1", "Expert_2", "Joint Expert") for k in ("success_pct", "spl")}
    assert all(t["n"] == [2, 2] and t["verdict"] in ("separated", "not separated") for t in tested.values())
    assert "Tests, fixed before the runs" in markdown and "| MERLIN − Joint Expert | SPL | Δ " in markdown
    assert "right reach goal %" in markdown  # each environment's success
    rows = list(csv.DictReader((out / "table.csv").read_text().splitlines()))
    assert len(rows) == 5 and rows[-2]["model"] == "MERLIN"
    # the random-walk reference: evaluated on the same episodes, never trained, never "converged"
    assert walk["seeds"] == 2 and walk["rc_accuracy_pct"] is None and rows[-1]["converge step"] == "–"
    assert 0 <= walk["success_pct"]["mean"] <= 100 and "collisions / episode" in rows[-1]
    assert cv2.imread(str(out / "curves.png")) is not None
    runs = sorted(p.name for p in (out / "runs").iterdir())
    assert len(runs) == 8 and "merlin_seed1" in runs
    # fixed targets: an Expert_i trains on its own environment's, the joint models on all
    saved = {name: json.loads((out / "runs" / name / "config.json").read_text())["targets"] for name in runs}
    assert saved["expert_1_seed0"] == [[1]] and saved["expert_2_seed1"] == [[2, 3]]
    assert saved["merlin_seed0"] == saved["joint_expert_seed1"] == [[1], [2, 3]]
    # made again with the same options, the finished runs are reused, not trained again
    before = (out / "runs" / "merlin_seed0" / "checkpoint.pt").stat().st_mtime_ns
    # ... also a run saved before an option existed: a missing option means its value of before
    from merlin.config import BEFORE_OPTION

    saved_config = out / "runs" / "merlin_seed0" / "config.json"
    recorded = json.loads(saved_config.read_text())
    saved_config.write_text(json.dumps({k: v for k, v in recorded.items() if BEFORE_OPTION.get(k, object()) != v}))
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 0 and "training Expert" not in result.output and "training MERLIN" not in result.output
    assert (out / "runs" / "merlin_seed0" / "checkpoint.pt").stat().st_mtime_ns == before
    from dataclasses import replace

    from merlin.config import saved_config as read_saved
    from merlin.runs import run_state

    made = read_saved(json.loads(saved_config.read_text()), "saved")
    assert run_state(saved_config.parent, made) == "finished"
    assert run_state(saved_config.parent, replace(made, shaping=0.5)) == "other"  # another option: retrain


def test_a_saved_config_without_an_option_means_the_behaviour_before_it():
    from merlin.config import BEFORE_OPTION, TrainConfig, saved_config

    old = saved_config({"steps": 5}, "old run")
    assert all(getattr(old, name) == value for name, value in BEFORE_OPTION.items())
    assert saved_config({"lr_schedule": "constant"}, "run").lr_schedule == "constant"
    assert set(BEFORE_OPTION) <= {name for name in TrainConfig.__dataclass_fields__}


def test_experiment_table_needs_two_files(tmp_path, grid_file):
    result = CliRunner().invoke(main, ["experiment", "table", "--data", str(grid_file), "--out", str(tmp_path / "r")])
    assert result.exit_code == 2 and "at least two" in result.output


@pytest.mark.slow
def test_experiment_noise(tmp_path):
    from merlin.config import TrainConfig
    from merlin.trainer import train
    from scenes import ROOM, write_scene

    scenes = [write_scene(tmp_path, ROOM, "a.xml"), write_scene(tmp_path, ROOM.replace("1 0 0 1", "0 1 1 1"), "b.xml")]
    files = []
    for scene in scenes:
        out = tmp_path / f"{scene.stem}.h5"
        assert CliRunner().invoke(main, ["render-scene", str(scene), "-o", str(out), "--size", "40x40",
                                         "--samples", "1", "--no-progress"]).exit_code == 0
        files.append(str(out))
    runs = {}
    for name, model, seed in (("merlin", "merlin", 0), ("zhu2017", "zhu2017", 0), ("merlin_seed1", "merlin", 1)):
        runs[name] = tmp_path / name
        train(TrainConfig(data=files, model=model, steps=300, workers=1, envs_per_worker=2, image_size=40,
                          feature_dim=32, hidden=32, max_steps=20, seed=seed, algo="a2c", pretrain_samples=0),
              runs[name], progress=False,
              echo=lambda *_: None)
    out = tmp_path / "noise"
    result = CliRunner().invoke(main, ["experiment", "noise", *map(str, scenes), "--merlin", str(runs["merlin"]),
                                       "--joint", str(runs["zhu2017"]), "--out", str(out), "--ratios", "0,1",
                                       "--samples", "3", "--episodes", "6", "--size", "40", "--workers", "1"])
    assert result.exit_code == 0, result.output
    rows = json.loads((out / "noise.json").read_text())["rows"]
    assert [(r["ratio"], r["model"]) for r in rows] == [(0.0, "MERLIN"), (0.0, "Joint Expert"), (1.0, "MERLIN"),
                                                         (1.0, "Joint Expert")]
    assert all(r["episodes"] == 6 for r in rows)
    assert cv2.imread(str(out / "noise.png")) is not None
    # the renders use uniform noise of the requested ratio and the requested number of views
    import h5py

    with h5py.File(out / "renders" / "a_uniform1_k3.h5") as f:
        assert f["noise"].attrs["model"] == "uniform" and f["noise"].attrs["ratio"] == 1.0
        assert f["observations/rgb"].shape[1] == 3
    # made again: the renders are reused; at another size they are not (they were, silently, keyed by name).
    # (ratio 1 puts some noisy cameras inside this tiny scene's walls: all-black views, which the reuse check's
    # validation takes for unwritten chunks and renders again)
    again = CliRunner().invoke(main, ["experiment", "noise", *map(str, scenes), "--merlin", str(runs["merlin"]),
                                      "--run", f"Zhu2017, again={runs['zhu2017']}", "--out", str(out), "--ratios",
                                      "0", "--samples", "3", "--episodes", "6", "--size", "40", "--workers", "1"])
    assert again.exit_code == 0 and "a_uniform0_k3.h5: up to date" in again.output, again.output
    rows_again = json.loads((out / "noise.json").read_text())["rows"]
    assert [r["model"] for r in rows_again] == ["MERLIN", "Zhu2017, again"]
    assert rows_again[1]["success_pct"] == rows[1]["success_pct"]  # the same run, renders and seed: the same figure
    for bad in ("no-label", "label=/no/such/run"):
        refused = CliRunner().invoke(main, ["experiment", "noise", *map(str, scenes), "--merlin", str(runs["merlin"]),
                                            "--run", bad, "--out", str(out)])
        assert refused.exit_code == 2 and "--run" in refused.output and "Traceback" not in refused.output, bad
    # runs under one label are seeds of one configuration: another model under MERLIN's label, or a run
    # given twice, is refused before anything is rendered or evaluated
    for bad, why in ((f"MERLIN={runs['zhu2017']}", "different options (model"),
                     (f"again={runs['merlin']}", "given twice")):
        refused = CliRunner().invoke(main, ["experiment", "noise", *map(str, scenes), "--merlin", str(runs["merlin"]),
                                            "--run", bad, "--out", str(tmp_path / "refused")])
        assert refused.exit_code == 1 and why in refused.output and "Traceback" not in refused.output, refused.output
        assert not (tmp_path / "refused" / "noise.json").exists()
    # everything else that can be checked is checked before the first render, and leaves no report folder
    import shutil

    broken = tmp_path / "broken"
    shutil.copytree(runs["merlin"], broken)
    (broken / "checkpoint.pt").write_bytes(b"not a checkpoint")
    for argv, why, code in (([*map(str, scenes), "--joint", str(runs["merlin"])], "a merlin run given as Joint", 1),
                            ([*map(str, scenes[::-1]), "--merlin", str(runs["merlin"])], "not the scene", 1),
                            ([str(scenes[0]), "--merlin", str(runs["merlin"])], "2 environments but 1 scenes", 1),
                            ([*map(str, scenes), "--merlin", str(broken)], "cannot load the checkpoint", 1),
                            ([*map(str, scenes), "--merlin", str(runs["merlin"]), "--ratios", "0,nan"], "--ratios", 2),
                            ([*map(str, scenes), "--merlin", str(runs["merlin"]), "--ratios", "-1"], "--ratios", 2)):
        refused = CliRunner().invoke(main, ["experiment", "noise", *argv, "--out", str(tmp_path / "refused" / "deep")])
        assert refused.exit_code == code and why in refused.output and "Traceback" not in refused.output, \
            refused.output
        assert not (tmp_path / "refused").exists(), why
    # two seeds under one label: their mean and Student's t interval, each run's figure the one it has alone
    # (a 200-step limit, so that the untrained runs reach some targets and the two seeds' figures differ)
    options = ["--ratios", "0,1", "--samples", "3", "--episodes", "20", "--max-steps", "200", "--size", "40",
               "--workers", "1"]
    seeds = CliRunner().invoke(main, ["experiment", "noise", *map(str, scenes), "--merlin", str(runs["merlin"]),
                                      "--merlin", str(runs["merlin_seed1"]), "--out", str(tmp_path / "seeds"),
                                      *options])
    assert seeds.exit_code == 0 and "(2 runs)" in seeds.output, seeds.output
    alone = CliRunner().invoke(main, ["experiment", "noise", *map(str, scenes), "--merlin",
                                      str(runs["merlin_seed1"]), "--out", str(tmp_path / "alone"), *options])
    assert alone.exit_code == 0, alone.output
    grouped = json.loads((tmp_path / "seeds" / "noise.json").read_text())["rows"]
    singles = json.loads((tmp_path / "alone" / "noise.json").read_text())["rows"]
    assert [(r["ratio"], r["model"], r["runs"]) for r in grouped] == [(0.0, "MERLIN", 2), (1.0, "MERLIN", 2)]
    for row, single in zip(grouped, singles):
        first, second = (r["success_pct"] for r in row["per_run"])
        assert first != second  # else the mean and interval below would hold for any averaging
        assert second == single["success_pct"] and single["runs"] == 1 and single["success_pct_ci95"] is None
        assert row["success_pct"] == pytest.approx((first + second) / 2)
        assert row["success_pct_ci95"] == pytest.approx(12.706 * abs(first - second) / 2)  # t(1) · s / √2
    table = (tmp_path / "seeds" / "noise.md").read_text()
    assert "| MERLIN (2) | success % |" in table and " ± " in table
    larger = CliRunner().invoke(main, ["experiment", "noise", *map(str, scenes), "--merlin", str(runs["merlin"]),
                                       "--out", str(out), "--ratios", "0", "--samples", "3", "--episodes", "6",
                                       "--size", "48", "--workers", "1"])
    assert larger.exit_code == 0 and "other options; rendering it again" in larger.output, larger.output
    with h5py.File(out / "renders" / "a_uniform0_k3.h5") as f:
        assert f["observations/rgb"].shape[2:4] == (48, 48)


def test_experiment_ablation_rows_are_named_by_key(tmp_path):
    from merlin.ablation import ROW_KEYS, ROWS

    files = []
    for name in ("a", "b"):
        write_grid(tmp_path / f"{name}.h5", make_grid(np.ones((2, 2), bool), views=1, size=40, seed=0, name=name))
        files.append(str(tmp_path / f"{name}.h5"))
    result = CliRunner().invoke(main, ["experiment", "ablation", "--data", *files, "--out", str(tmp_path / "out"),
                                       "--rows", "merlin,joint-expert"])
    assert result.exit_code == 2 and "joint-expert: not a row of the ablation" in result.output
    assert "Traceback" not in result.output and not (tmp_path / "out").exists()
    assert len(set(ROW_KEYS)) == len(ROWS)
    help_text = "".join(CliRunner().invoke(main, ["experiment", "ablation", "--help"]).output.split())
    assert all(key in help_text for key in ROW_KEYS)  # the help lists every row (wrapped anywhere)


def test_evaluations_are_kept_and_reused_while_checkpoint_files_and_options_are_the_same(tmp_path, monkeypatch):
    import os

    import merlin.runs
    from merlin.runs import evaluate_or_reuse as evaluated

    calls = []
    monkeypatch.setattr(merlin.runs, "evaluate", lambda run, files, **k: calls.append(k) or {"n": len(calls)})
    run, data = tmp_path / "run", tmp_path / "a.h5"
    run.mkdir()
    (run / "checkpoint.pt").write_bytes(b"weights 1")
    data.write_bytes(b"grid")
    first = evaluated(run, [str(data)], episodes=10, seed=0, device="cpu")
    assert evaluated(run, [str(data)], episodes=10, seed=0, device="cpu") == first == {"n": 1} and len(calls) == 1
    assert evaluated(run, [str(data)], episodes=10, seed=0, greedy=True, device="cpu") == {"n": 2}  # other options
    (run / "checkpoint.pt").write_bytes(b"weights 2")  # trained further
    assert evaluated(run, [str(data)], episodes=10, seed=0, device="cpu") == {"n": 3}
    os.utime(data, ns=(1, 1))  # the data file changed
    assert evaluated(run, [str(data)], episodes=10, seed=0, device="cpu") == {"n": 4}
    assert evaluated(run, [str(data)], episodes=10, seed=0, device="cpu") == {"n": 4} and len(calls) == 4
    assert len(list((run / "evaluations").glob("*.json"))) == 4 and not list(run.rglob("*partial*"))
    monkeypatch.setattr(merlin.runs, "REPORT_FORMAT", merlin.runs.REPORT_FORMAT + 1)  # reports gain a field
    assert evaluated(run, [str(data)], episodes=10, seed=0, device="cpu") == {"n": 5}  # a kept one is made again
    assert len(list((run / "evaluations").glob("*.json"))) == 4  # and the one it replaces is gone
    assert evaluated(run, [str(data)], episodes=10, seed=0, device="cpu") == {"n": 5} and len(calls) == 5
    (run / "checkpoint.pt").unlink()  # a finished run as committed: its weights are not in git
    from gridnav.errors import GridnavError

    with pytest.raises(GridnavError, match=r"checkpoint.pt: missing, so .* cannot be evaluated.*train it anew"):
        evaluated(run, [str(data)], episodes=10, seed=0, device="cpu")


def test_only_an_empty_folder_or_a_run_without_a_checkpoint_is_replaced(tmp_path):
    from merlin.config import TrainConfig
    from merlin.runs import _other_run

    config = TrainConfig(data=["a.h5"], steps=400)
    run = tmp_path / "run"
    run.mkdir()
    assert _other_run(run, config) is None  # empty
    (run / "config.json").write_text(json.dumps(config.to_dict()))
    assert _other_run(run, config) is None  # the same options, killed before its first checkpoint
    assert _other_run(run, TrainConfig(data=["a.h5"], steps=900, log_every=10)) is None  # budget and logging
    assert _other_run(run, TrainConfig(data=["a.h5"], seed=3)) == "holds a run with other options (seed)"
    (run / "config.json").write_text("{not json")
    assert "not a gridnav run" in _other_run(run, config)


def test_mean_ci_is_students_t_interval():
    from merlin.ablation import mean_ci

    stat = mean_ci([1.0, 2.0, 3.0])
    # s = 1, t(0.975, 2) = 4.303: 2 ± 4.303 / sqrt(3)
    assert stat["mean"] == 2.0 and abs(stat["ci95"] - 4.303 / 3**0.5) < 1e-9 and stat["n"] == 3
    assert mean_ci([5.0])["ci95"] is None and mean_ci([None, None]) is None


@pytest.mark.slow
def test_experiment_ablation_trains_every_row_on_the_same_footing(tmp_path, monkeypatch):
    import merlin.ablation as ablation

    files = []
    for seed, name in ((0, "left"), (1, "right")):
        path = tmp_path / f"{name}.h5"
        write_grid(path, make_grid(np.ones((2, 2), bool), views=1, size=40, seed=seed, name=name))
        files.append(str(path))
    # every row's configuration, as the command builds it
    from merlin.config import TrainConfig
    from merlin.models import build_model, parameter_count

    configs = dict(ablation.row_configs(TrainConfig(data=files, image_size=40, steps=300, lr_schedule="constant"), 2))
    assert list(configs) == [label for _, label, _ in ablation.ROWS]
    assert {(c.steps, c.lr_schedule, c.image_size) for c in configs.values()} == {(300, "constant", 40)}
    assert configs["MERLIN, one expert, no RC loss"].experts == 1 and configs["MERLIN, no RC loss"].room_weight == 0
    assert configs["Joint Expert"].zhu_heads == "shared" and configs["Zhu2017 + RC"].zhu_room_classifier
    assert not configs["MERLIN, no LayerNorm"].merlin_norm and configs["MERLIN"].merlin_norm
    branches = configs["Zhu2017 + LayerNorm, predictor on the branches"]
    assert branches.zhu_norm and branches.zhu_aux_input == "siamese"
    assert configs["Joint Expert"].zhu_aux_input == "fused"
    size = {label: parameter_count(build_model(c, 2)) for label, c in configs.items()}
    assert abs(size["Joint Expert, MERLIN's size"] - size["MERLIN"]) < 0.01 * size["MERLIN"]
    assert size["Joint Expert"] < 0.6 * size["MERLIN"]  # two rooms: two experts
    # the command, on two of the rows (all nine take too long for the test suite)
    import merlin.runs

    evaluations = []
    evaluate = merlin.runs.evaluate
    monkeypatch.setattr(merlin.runs, "evaluate", lambda *a, **k: evaluations.append(k) or evaluate(*a, **k))
    out = tmp_path / "ablation"
    args = ["experiment", "ablation", "--data", *files, "--out", str(out), "--rows", "zhu-rc,joint", "--steps", "200",
            "--seeds", "2", "--image-size", "40", "--max-steps", "20", "--episodes", "4", "--config",
            str(tmp_path / "c.json"), "--stop-at-convergence"]
    (tmp_path / "c.json").write_text(json.dumps({"workers": 1, "envs_per_worker": 2, "lr_schedule": "constant",
                                                     "algo": "a2c", "pretrain_samples": 0}))  # the suite's time
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 0, result.output
    table = json.loads((out / "ablation.json").read_text())
    assert [row["model"] for row in table["rows"]] == ["Joint Expert", "Zhu2017 + RC"]
    assert table["task"] == "random targets" and len(table["runs"]) == 4 and table["base"]["stop_at_convergence"]
    joint, rc = table["rows"]
    assert joint["success_pct"]["n"] == 2 and joint["greedy_success_pct"]["ci95"] is not None
    assert joint["rc_accuracy_pct"] is None and rc["rc_accuracy_pct"] is not None
    assert "± 95% confidence interval" in (out / "ablation.md").read_text()
    per_run = (out / "ablation.md").read_text().split("Each run (4):")[1].splitlines()
    assert per_run[2].startswith("| model | seed | reach goal % (sampled) |") and "| left % (sampled) |" in per_run[2]
    assert [line.split(" | ")[:2] for line in per_run[4:8]] == [["| Joint Expert", "0"], ["| Joint Expert", "1"],
                                                                ["| Zhu2017 + RC", "0"], ["| Zhu2017 + RC", "1"]]
    assert cv2.imread(str(out / "curves.png")) is not None
    # one more seed: only the new seed's runs are trained
    result = CliRunner().invoke(main, [*args[:args.index("--seeds") + 1], "3", *args[args.index("--seeds") + 2:]])
    assert result.exit_code == 0, result.output
    assert result.output.count("training ") == 2 and "seed 2" in result.output
    assert json.loads((out / "ablation.json").read_text())["rows"][0]["seeds"] == 3
    # the tests against the first row, with three runs a side; tools/report_tests.py makes the same from the file
    tests = json.loads((out / "ablation.json").read_text())["tests"]
    assert {(t["reference"], t["model"], tuple(t["n"])) for t in tests} == {("Joint Expert", "Zhu2017 + RC", (3, 3))}
    assert {t["metric"] for t in tests} == {"success_pct", "spl", "greedy_success_pct"}  # no frozen curves here
    assert all(t["permutation"]["smallest_p"] == pytest.approx(0.1) and t["paired"] is not None for t in tests)
    import subprocess
    import sys

    retest = Path(__file__).resolve().parents[1] / "tools" / "report_tests.py"
    result = subprocess.run([sys.executable, str(retest), str(out / "ablation.json")], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    section = (out / "ablation.md").read_text().split("Tests, fixed before the runs")[1]
    assert section in (out / "tests.md").read_text()
    result = subprocess.run([sys.executable, str(retest), "--reference", "Zhu2017 + RC", str(out / "ablation.json")],
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert "| Zhu2017 + RC − Joint Expert | SPL (sampled) |" in (out / "tests-vs-zhu2017-rc.md").read_text()
    result = subprocess.run([sys.executable, str(retest), "--reference", "nobody", str(out / "ablation.json")],
                            capture_output=True, text=True)
    assert result.returncode == 2 and "no row 'nobody'" in result.stderr
    # the finished runs' evaluations were kept in their folders and reused: only the new runs' ran
    assert len(evaluations) == 2 * 4 + 2 * 2
    assert len(list((out / "runs" / "joint_expert_seed0" / "evaluations").glob("*.json"))) == 2
    # a table sharing the ablation's runs: its Joint Expert is the ablation's, only the rest train
    table_args = ["experiment", "table", "--data", *files, "--out", str(tmp_path / "table"), "--runs",
                  str(out / "runs"), *args[args.index("--steps"):args.index("--seeds")], "--seeds", "1",
                  *args[args.index("--seeds") + 2:]]
    result = CliRunner().invoke(main, table_args)
    assert result.exit_code == 0, result.output
    trainings = [line for line in result.output.splitlines() if line.startswith("training ")]
    assert len(trainings) == 3 and not any("Joint Expert" in line for line in trainings)
    assert not (tmp_path / "table" / "runs").exists() and (out / "runs" / "expert_1_seed0").is_dir()
    # success by start–target distance, from either report (both name a run's row "label")
    tool = Path(__file__).resolve().parents[1] / "tools" / "distance_table.py"
    ablation_rows = ["Joint Expert (3 runs)", "Zhu2017 + RC (3 runs)"]
    table_rows = ["Expert_1 (1 run)", "Expert_2 (1 run)", "Joint Expert (1 run)", "MERLIN (1 run)"]
    for report, options, rows in ((out / "ablation.json", ["--greedy"], ablation_rows),
                                  (tmp_path / "table" / "table.json", ["--env", "right"], table_rows)):
        result = subprocess.run([sys.executable, str(tool), str(report), *options], capture_output=True, text=True)
        assert result.returncode == 0, result.stderr
        header, _, *lines = result.stdout.splitlines()
        assert header.startswith("| reach goal % by shortest path, ") and "1–5 (" in header
        assert [line.split(" | ")[0].lstrip("| ") for line in lines] == rows
    result = subprocess.run([sys.executable, str(tool), str(out / "ablation.json"), "--env", "kitchen"],
                            capture_output=True, text=True)
    assert result.returncode != 0 and "no environment 'kitchen'" in result.stderr and "left, right" in result.stderr


@pytest.mark.slow
def test_trained_resumes_a_stopped_run_and_reuses_a_converged_one(tmp_path):
    """An experiment's run cut short (a kill, a larger budget asked for later) continues from its
    checkpoint; a run that stopped at convergence is finished, whatever its budget."""
    from dataclasses import replace

    from merlin.config import TrainConfig
    from merlin.runs import run_state
    from merlin.runs import train_or_reuse as trained

    path = tmp_path / "wide.h5"
    write_grid(path, make_grid(np.ones((2, 3), bool), views=1, size=40, seed=0, name="wide"))
    config = TrainConfig(data=[str(path)], steps=400, workers=1, envs_per_worker=2, image_size=40, feature_dim=32,
                         hidden=32, max_steps=10, log_every=200, targets=[[1]], seed=0, pretrain_samples=0)
    run = tmp_path / "run"
    first = trained(run, config, "MERLIN", echo=lambda *_: None)
    assert first["steps"] >= 400 and first["training_seconds"] > 0 and run_state(run, config) == "finished"
    assert run_state(run, replace(config, log_every=100)) == "finished"  # how often it logs: the same run
    longer = replace(config, steps=900)
    assert run_state(run, longer) == "stopped"
    said = []
    second = trained(run, longer, "MERLIN", echo=said.append)
    assert "resuming MERLIN, seed 0" in said[0]
    assert second["resumed_from_step"] == first["steps"] and second["steps"] >= 900
    assert second["training_seconds"] > first["training_seconds"]  # both parts together
    assert second["updates"] > first["updates"]
    assert run_state(run, replace(longer, lr=1e-3)) == "other"  # other options: another run
    from gridnav.errors import GridnavError

    with pytest.raises(GridnavError, match=r"a run with other options \(lr\).*another --runs folder"):
        trained(run, replace(longer, lr=1e-3), "MERLIN", echo=lambda *_: None)
    assert run_state(run, longer) == "finished"  # never replaced: its training is kept
    # stopping at convergence: a converged run is done even though its budget was larger
    summary = json.loads((run / "summary.json").read_text())
    (run / "summary.json").write_text(json.dumps(summary | {"converged": {"step": 500, "episodes": 9}}))
    stopping = replace(config, steps=10_000, stop_at_convergence=True)
    (run / "config.json").write_text(json.dumps(stopping.to_dict()))
    assert run_state(run, stopping) == "finished"
    # the stop is a budget, not another run: without it the converged run goes on to its budget ...
    assert run_state(run, replace(stopping, stop_at_convergence=False)) == "stopped"
    assert run_state(run, replace(stopping, stop_at_convergence=False, steps=first["steps"])) == "finished"
    finishing = replace(stopping, finish_steps=100)  # converged, its finishing phase not run: resumed for it
    (run / "config.json").write_text(json.dumps(finishing.to_dict()))
    assert run_state(run, finishing) == "stopped"


def test_curves_add_the_frozen_evaluations_beside_the_training_episodes(tmp_path):
    from merlin.report import write_curves

    def run(name, evaluations):
        folder = tmp_path / name
        folder.mkdir()
        steps = [(s, e) for s in (1000, 2000) for e in (0, 1)]
        rows = ["step,env,rolling_success"] + [f"{s},{e},{0.1 * s / 1000 + e / 10}" for s, e in steps]
        (folder / "metrics.csv").write_text("\n".join(rows) + "\n")
        if evaluations:
            rows = ["step,env,success_pct"] + [f"{s},{e},{10 * e + s / 100}" for s, e in steps]
            (folder / "evaluations.csv").write_text("\n".join(rows) + "\n")
        return {"label": name, "run": str(folder)}

    write_curves(tmp_path / "one.png", [run("a", False), {"label": "Random walk", "run": None}])
    write_curves(tmp_path / "two.png", [run("b", True), run("c", False)])
    one, two = cv2.imread(str(tmp_path / "one.png")), cv2.imread(str(tmp_path / "two.png"))
    assert one.shape[0] == two.shape[0] and two.shape[1] == 2 * one.shape[1]  # a second panel: the frozen weights

    from merlin.report import frozen_curve, label_colours

    labels = ["MERLIN", "Joint Expert", "Zhu2017 + MERLIN's LayerNorm", "Expert_1", "Expert_2", *"abcdefg"]
    colours = label_colours(labels)
    assert colours["MERLIN"] == "tab:red" and colours["Joint Expert"] == "tab:blue"
    assert len(set(colours.values())) == len(labels)  # every row its own: none shares MERLIN's or the JE's
    assert len(label_colours([*labels, *"hijklmnop"])) == len(labels) + 9  # more rows than colours: they repeat
    assert frozen_curve(tmp_path / "b") == ([1000, 2000], [pytest.approx(0.15), pytest.approx(0.25)])
    assert frozen_curve(tmp_path / "c") == ([], [])


@pytest.mark.slow  # runs the tool in a subprocess
def test_frozen_table_sets_runs_side_by_side_at_equal_env_steps(tmp_path):
    import subprocess
    import sys

    def run(name, every, rows):
        folder = tmp_path / name
        folder.mkdir()
        (folder / "config.json").write_text(json.dumps({"eval_every": every}))
        lines = ["step,env,success_pct"] + [f"{step},{env},{success}" for step, env, success in rows]
        (folder / "evaluations.csv").write_text("\n".join(lines) + "\n")

    run("a_seed0", 100, [(100, 0, 10), (100, 1, 30), (200, 0, 50), (200, 1, 70)])
    run("a_seed1", 100, [(104, 0, 30), (104, 1, 50)])  # stopped (converged) before the second evaluation
    run("b_seed0", 100, [(100, 0, 0), (100, 1, 100)])
    run("b_seed1", 100, [])  # just started: not evaluated yet, so not a run that stopped early
    tool = Path(__file__).resolve().parents[1] / "tools" / "frozen_table.py"
    result = subprocess.run([sys.executable, str(tool), f"A={tmp_path}/a_seed*", f"B={tmp_path}/b_seed*"],
                            capture_output=True, text=True, check=True)
    header, _, a, b, _, note, _, test_header, _, test = result.stdout.splitlines()
    assert header == "| frozen success %, mean over rooms | 100 steps | 200 steps |"
    assert a == "| A (2 runs) | 30.0 ± 127.1 | 60.0 (1/2) |"  # 20 and 40: t(1) 12.706 x 10
    assert b == "| B (1 run) | 50.0 | – |"
    assert note.startswith("Tests at each column") and test_header.startswith("| A − ...: Δ, Welch p")
    assert test == "| B | – | – |"  # one run of B: nothing to test
    run("d_seed0", 100, [(100, 0, 60), (100, 1, 60)])
    run("d_seed1", 100, [(100, 0, 62), (100, 1, 62)])
    out = tmp_path / "frozen.md"
    result = subprocess.run([sys.executable, str(tool), "--out", str(out), f"A={tmp_path}/a_seed*",
                             f"D={tmp_path}/d_seed*"], capture_output=True, text=True, check=True)
    from merlin.stats import welch

    expected = welch([20.0, 40.0], [60.0, 62.0])
    assert f"| D | {expected['difference']:+.1f}, p {expected['p']:.3f} / 0.33 | – |" in result.stdout
    assert out.read_text() == f'Written by `python tools/frozen_table.py "A={tmp_path}/a_seed*" ' \
                              f'"D={tmp_path}/d_seed*"`.\n\n' + result.stdout
    run("c_seed0", 50, [(50, 0, 10)])
    result = subprocess.run([sys.executable, str(tool), f"A={tmp_path}/a_seed*", f"C={tmp_path}/c_seed*"],
                            capture_output=True, text=True)
    assert result.returncode != 0 and "different intervals" in result.stderr


def test_noise_labels_average_only_seeds_of_one_configuration(tmp_path):
    from gridnav.errors import GridnavError
    from merlin.config import TrainConfig
    from merlin.runs import seed_groups

    def run(name, trained, **options):
        folder = tmp_path / name
        folder.mkdir()
        config = TrainConfig(data=["a.h5", "b.h5"], steps=1000, **options)
        (folder / "config.json").write_text(json.dumps(config.to_dict()))
        (folder / "checkpoint.pt").write_bytes(b"")  # its presence is checked here, its weights when evaluated
        if trained is not None:
            (folder / "summary.json").write_text(json.dumps({"steps": trained}))
        if name == "logs only":
            (folder / "checkpoint.pt").unlink()
        return folder

    defaults = TrainConfig(data=["a.h5"])
    rollouts = defaults.workers * defaults.envs_per_worker * defaults.t_max
    a = run("a", 1000)
    # the seed, logging, evaluation and stop options may differ, and the steps by the workers' last round
    b = run("b", 1000 + rollouts, seed=1, log_every=7, eval_every=100, stop_at_convergence=False)
    assert seed_groups({"MERLIN": [a, b], "one": str(run("c", 5))}) == {"MERLIN": [a, b], "one": [tmp_path / "c"]}
    refusals = (({"MERLIN": [a, run("lr", 1000, lr=1e-3)]}, r"different options \(lr\)"),
                ({"MERLIN": [a, run("more", 1001 + rollouts)]}, "different numbers of env steps"),
                ({"MERLIN": [a, run("unfinished", None)]}, "different numbers of env steps"),
                ({"MERLIN": [a], "again": [tmp_path / "a"]}, "given twice"),
                ({"MERLIN": [a, tmp_path]}, "not a gridnav run"),
                ({"MERLIN": [a, run("logs only", 1000)]}, "no checkpoint.pt"))
    for runs, why in refusals:
        with pytest.raises(GridnavError, match=why):
            seed_groups(runs)


@pytest.mark.parametrize("command", ["table", "ablation"])
def test_experiments_refuse_bad_grid_files_before_training_and_leave_no_report_folder(tmp_path, grid_file, command):
    not_hdf5 = tmp_path / "notes.h5"
    not_hdf5.write_text("not a grid file")
    truncated = tmp_path / "cut.h5"
    truncated.write_bytes(grid_file.read_bytes()[:2000])
    for bad, words in ((not_hdf5, "not an HDF5 file"), (truncated, "cut.h5"),
                       ("http://127.0.0.1:9/none.h5", "127.0.0.1:9")):
        out = tmp_path / "report" / "deep"
        result = CliRunner().invoke(main, ["experiment", command, "--data", str(grid_file), str(bad), "--out",
                                           str(out), "--steps", "100"])
        assert result.exit_code == 1 and words in result.output and "Traceback" not in result.output, result.output
        assert "training" not in result.output and not (tmp_path / "report").exists()


def test_attention_table_reads_reports_and_kept_evaluations(tmp_path):
    import subprocess
    import sys

    def env(name, weight, first):
        return {"env": name, "attention": {"mean_weight": weight, "first_choice_pct": first}}

    report = tmp_path / "ablation.json"
    report.write_text(json.dumps({"runs": [
        {"label": "MERLIN", "seed": 0, "sampled": {"environments": [env("a", [0.9, 0.1], [95.0, 5.0])]}},
        {"label": "Joint Expert", "seed": 0, "sampled": {"environments": [{"env": "a"}]}}]}))
    kept = tmp_path / "run" / "evaluations" / "key.json"
    kept.parent.mkdir(parents=True)
    kept.write_text(json.dumps({"key": {}, "report": {"environments": [env("b", [0.5, 0.5], [49.0, 51.0])]}}))
    tool = Path(__file__).resolve().parents[1] / "tools" / "attention_table.py"
    out = tmp_path / "attention.md"
    result = subprocess.run([sys.executable, str(tool), "--out", str(out), str(report), f"kept={kept}"],
                            capture_output=True, text=True, check=True)
    header, _, first, second = result.stdout.splitlines()
    assert header == "| mean weight (first choice) | expert 1 | expert 2 | largest first choice |"
    assert first == "| MERLIN, seed 0, a | 0.90 (95%) | 0.10 (5%) | 95% |"  # the Joint Expert has no attention
    assert second == "| kept, b | 0.50 (49%) | 0.50 (51%) | 51% |"
    assert out.read_text().endswith(result.stdout) and out.read_text().startswith("Written by `python tools/")
    bad = subprocess.run([sys.executable, str(tool), str(tmp_path / "missing.json")], capture_output=True, text=True)
    assert bad.returncode != 0 and "missing.json: not a JSON report" in bad.stderr


def test_end_of_training_reads_each_run_and_says_where_the_ends_differ(tmp_path):
    from merlin.ablation import _converge_text, end_of_training
    from merlin.config import TrainConfig
    from merlin.report import mean_ci, mean_ci_text

    def run(name, steps_done, **options):
        folder = tmp_path / name
        folder.mkdir()
        config = TrainConfig(steps=1000, **options)
        (folder / "config.json").write_text(json.dumps(config.to_dict()))
        return {"run": str(folder), "summary": {"steps": steps_done, "updates": steps_done // 80, "finish": None}}

    same = [run("a", 1000), run("b", 1040, stop_at_convergence=True)]
    end, text = end_of_training(same)
    # stop_at_convergence differs, but no run stopped early, so it did not act
    assert end["same_end"] and "stop_at_convergence differs" in text and "The same end for every run." in text
    unfair = same + [run("c", 1000, lr=7e-5), run("d", 600, stop_at_convergence=True)]
    unfair[-1]["summary"]["finish"] = {"from_step": 400, "steps": 200}
    end, text = end_of_training(unfair)
    assert not end["same_end"] and end["options"]["lr"]["values"] == {"0.0007": ["a", "b", "d"], "7e-05": ["c"]}
    assert "Not the same end" in text and "lr, stop_at_convergence, the finishing phase" in text
    assert "stopped before the budget: d" in text and "a finishing phase: d" in text
    # a converge step over some runs only is shown as a lower bound over all of them
    row = {"converged_runs": 2, "seeds": 3, "converge_step": mean_ci([100, 200]),
           "converge_step_all": mean_ci([100, 200, 900])}
    assert _converge_text(row).startswith("≥ 400 (150 ± ")
    assert _converge_text(row | {"converged_runs": 3}) == mean_ci_text(mean_ci([100, 200]), 0)  # all converged


def project_tool(name: str):
    """A script of tools/ imported as a module."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(name, Path(__file__).resolve().parents[1] / "tools" / f"{name}.py")
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    return tool


def two_noise_rooms(tmp_path) -> list[str]:
    """Two L-shaped rooms of 40x40 noise views, 3 a state, as grid files."""
    files = []
    for seed, name in ((0, "left"), (1, "right")):
        path = tmp_path / f"{name}.h5"
        write_grid(path, make_grid(views=3, size=40, seed=seed, name=name))
        files.append(str(path))
    return files


def test_the_imitation_bound_draws_the_episodes_pairs_and_learns_from_their_answers(tmp_path):
    """tools/imitation_bound.py and pretrain_samples' pairs: each is a start that can reach its
    target, a valid view of the start and view 0 of the target, labelled with the shortest
    paths' next actions."""
    from gridnav.env import load_environments

    tool = project_tool("imitation_bound")
    files = two_noise_rooms(tmp_path)
    environments = load_environments(files, 40)
    environments[0].valid[:, 1] = False  # view 1 of room 0 is never shown
    from merlin.pretrain import pair_sampler

    for share in (1, 4):
        pairs = pair_sampler(environments, 200, np.random.default_rng(0), share=share)()
        current, target, optimal, rooms = pairs.views[pairs.current], pairs.views[pairs.target], pairs.optimal, \
            pairs.rooms
        assert current.shape == target.shape == (len(rooms), 40, 40, 3) and set(rooms) == {0, 1}
        # share 4: about 2 x 200 / 4 views for (nearly) 200 pairs, none repeated
        assert len(rooms) == 200 if share == 1 else 180 <= len(rooms) <= 200 and len(pairs.views) <= 2 * 200 / 4 + 4
        assert len(set(zip(pairs.current, pairs.target))) == len(rooms)
        assert optimal.any(axis=1).all()  # every pair has an answer: the start can reach the target and is not it
        check_pairs(environments, current, target, optimal, rooms)
        first = [0, len(environments[0].views)]  # each view's state, numbered across the rooms
        for row, state in zip(pairs.views, pairs.states):
            r = int(state >= first[1])
            assert any(np.array_equal(row, v) for v in environments[r].views[state - first[r]])
    import torch

    threads = torch.get_num_threads()
    run = tool.run_seed(files, 0, samples=256, batch=64, lr=1e-3, eval_every=128, options={"image_size": 40},
                        episodes=(4, 4), echo=lambda *a, **k: None)
    assert torch.get_num_threads() == threads  # the frozen evaluations' one thread is not left to the training
    assert [p["samples"] for p in run["curve"]] == [128, 256] and run["updates"] == 4
    assert run["final"]["rooms"].keys() == {"left", "right"} and run["options"] == {"image_size": 40}
    tool.write_table(tmp_path, [run, run | {"seed": 1}])
    text = (tmp_path / "imitation.md").read_text()
    assert "--seeds 0,1 --samples 256 --batch 64 --lr 0.001 --set image_size=40`" in text and "| 128 | " in text
    # --localise: a head learns which state each view shows, beside the policy's loss
    import merlin.pretrain as pretrain
    from merlin.config import TrainConfig
    from merlin.models import build_model, images

    torch.manual_seed(0)
    model = build_model(TrainConfig(data=files, image_size=40, feature_dim=64, hidden=32), 2)
    head = pretrain.localiser(model, environments)
    optimizer = pretrain.imitation_optimizer(model, 3e-3, head)
    draw = pair_sampler(environments, 64, np.random.default_rng(0))

    def named(pairs):
        with torch.no_grad():
            guess = head(model.extractor(images(pairs.views))).argmax(1).numpy()
        return (guess == pairs.states).mean()

    held = draw()
    before = named(held)
    for _ in range(150):
        pretrain.imitation_step(model, optimizer, draw, "cpu", localise=1.0, head=head)
    after = named(held)
    assert after > max(0.6, before + 0.4), (before, after)  # chance: 1 in 64 states
    # --minutes: training ends at the budget (here after the first update), the last weights evaluated
    short = tool.run_seed(files, 0, samples=256, batch=64, lr=1e-3, eval_every=128, options={"image_size": 40},
                          episodes=(4, 4), echo=lambda *a, **k: None, minutes=1e-9)
    assert short["seen"] == 64 and short["updates"] == 1 and [p["samples"] for p in short["curve"]] == [64]
    tool.write_table(tmp_path, [short])
    assert "--minutes 1e-09 --set image_size=40`" in (tmp_path / "imitation.md").read_text()


def test_the_imitation_bound_stops_at_the_goal_once_confirmed_and_says_what_fails(tmp_path, monkeypatch):
    """--until-goal: a seed stops at the first evaluation whose 1,000-episode check meets the
    goal, and goes on where it does not; the last weights' greedy success and each room's
    success by distance are kept and tabled."""
    tool = project_tool("imitation_bound")
    files = two_noise_rooms(tmp_path)
    quiet = {"options": {"image_size": 40}, "episodes": (4, 8), "echo": lambda *a, **k: None, "until_goal": True}
    monkeypatch.setattr(tool, "GOAL", (0.0, 0.0))  # met by any weights: the first evaluation stops the seed
    met = tool.run_seed(files, 0, samples=256, batch=64, lr=1e-3, eval_every=64, **quiet)
    assert met["goal"] == {"samples": 64, "updates": 1, "seconds": met["seconds"]} and met["seen"] == 64
    assert [p["samples"] for p in met["curve"]] == [64]
    monkeypatch.setattr(tool, "GOAL", (101.0, 101.0))  # met by none: training runs to --samples
    missed = tool.run_seed(files, 0, samples=256, batch=64, lr=1e-3, eval_every=64, **quiet)
    assert missed["goal"] is None and missed["seen"] == 256 and len(missed["curve"]) == 4
    # met on 200 episodes, never on 1,000: not stopped, and the final evaluation is the last weights'
    monkeypatch.setattr(tool, "met_goal", lambda point: "samples" in point)
    unconfirmed = tool.run_seed(files, 0, samples=256, batch=64, lr=1e-3, eval_every=64, **quiet)
    assert unconfirmed["goal"] is None and unconfirmed["seen"] == 256 and len(unconfirmed["curve"]) == 4
    for run in (met, missed, unconfirmed):
        assert set(run["greedy"]["rooms"]) == set(run["final"]["by_distance"]) == {"left", "right"}
        assert sum(b[1] for room in run["final"]["by_distance"].values() for b in room) == 8  # every final episode
    tool.write_table(tmp_path, [met, missed | {"seed": 1}])
    text = (tmp_path / "imitation.md").read_text()
    assert "--until-goal" in text and "seed 0: 64 samples, 1 updates" in text
    assert "seed 1: not within the budget" in text
    assert "| 0 | " in text and "greedy" in text and "by start–target shortest path" in text


def check_pairs(environments, current, target, optimal, rooms):
    """Each pair: a valid view of a start that can reach the target, view 0 of the target, the
    shortest paths' next actions."""
    from gridnav.env.environments import optimal_actions

    for i in range(len(rooms)):
        e = environments[rooms[i]]
        start = [s for s in range(len(e.views)) for v in range(3) if e.valid[s, v]
                 and np.array_equal(e.views[s, v], current[i])]
        goal = [s for s in range(len(e.views)) if np.array_equal(e.views[s, 0], target[i])]
        assert len(goal) == 1 and start and all(e.shortest_path[s, goal[0]] > 0 for s in start)
        assert any(np.array_equal(optimal_actions(e, s, goal[0]), optimal[i]) for s in start)


def test_pretraining_can_draw_rooms_by_their_pairs_and_decay_its_learning_rate(tmp_path):
    """pretrain_rooms pairs: a room is drawn in proportion to its reachable (start, target)
    pairs; pretrain_schedule cosine: the learning rate falls from pretrain_lr to 0."""
    from gridnav.env import load_environments
    from merlin.pretrain import cosine_lr, pair_sampler, room_shares

    files = []
    for name, free in (("small", np.ones((1, 2), dtype=bool)), ("large", np.ones((3, 4), dtype=bool))):
        path = tmp_path / f"{name}.h5"
        write_grid(path, make_grid(free, views=1, size=8, name=name))
        files.append(str(path))
    environments = load_environments(files, 8)
    pairs = [(e.shortest_path[:, e.targets] > 0).sum() for e in environments]
    assert pairs == [8 * 7, 48 * 47]  # every state reaches every other in an open rectangle
    assert np.allclose(room_shares(environments, "uniform"), [0.5, 0.5])
    assert np.allclose(room_shares(environments, "pairs"), np.array(pairs) / sum(pairs))
    drawn = np.concatenate([pair_sampler(environments, 500, np.random.default_rng(s), "pairs")().rooms
                            for s in range(4)])
    assert abs((drawn == 0).mean() - pairs[0] / sum(pairs)) < 0.02  # 2.4% of 2,000 draws: +-0.7 points
    uniform = pair_sampler(environments, 2000, np.random.default_rng(0))().rooms
    assert abs((uniform == 0).mean() - 0.5) < 0.05
    small = load_environments(files[:1], 8)[0]
    small.views[:] = np.arange(len(small.views))[:, None, None, None, None]  # a view says its state
    pairs = pair_sampler([small], 7000, np.random.default_rng(1))()
    starts, goals = pairs.views[pairs.current, 0, 0, 0], pairs.views[pairs.target, 0, 0, 0]
    counts = np.zeros((8, 8), int)
    np.add.at(counts, (starts, goals), 1)
    assert np.all(np.diag(counts) == 0) and counts.sum() == 7000
    assert counts[~np.eye(8, dtype=bool)].min() > 70  # 7000 / 56 = 125 a pair: every start of a target is drawn
    assert abs(counts.sum(axis=0) - 875).max() < 150  # targets uniform too
    with pytest.raises(ValueError, match="uniform or pairs"):
        room_shares(environments, "rooms")
    assert cosine_lr(1e-3, 0, 100) == 1e-3 and cosine_lr(1e-3, 50, 100) == pytest.approx(5e-4)
    assert cosine_lr(1e-3, 100, 100) == pytest.approx(0) and cosine_lr(1e-3, 130, 100) == pytest.approx(0)
    import torch

    from merlin.pretrain import schedule_lr

    optimizer = torch.optim.Adam([torch.zeros(1, requires_grad=True)], lr=1e-3)
    schedule_lr(optimizer, "constant", 1e-3, 50, 100)
    assert optimizer.param_groups[0]["lr"] == 1e-3
    schedule_lr(optimizer, "cosine", 1e-3, 50, 100)
    assert optimizer.param_groups[0]["lr"] == pytest.approx(5e-4)


def test_the_learner_screen_tests_its_rows_against_a_final_table_written_before(tmp_path):
    tool = project_tool("learner_screen")

    def runs(values):
        return [{"seed": s, "success_pct": v, "spl": v / 100, "curve_auc_pct": v - 5} for s, v in enumerate(values)]

    (tmp_path / "final.json").write_text(json.dumps({"rows": {"old": {"runs": runs([50, 47, 55])}}}))
    tool.write_final_tests(tmp_path, "final-new", {"new": {"runs": runs([83, 84, 81])}},
                           f"{tmp_path}/final.json:old", "python tools/learner_screen.py --against X")
    text = (tmp_path / "final-new-tests.md").read_text()
    assert text.startswith("Written by `python tools/learner_screen.py --against X`")
    assert "| old (final.json) − new | frozen success % (1,000 episodes) | Δ -32.0 [" in text and "separated" in text
    tests = json.loads((tmp_path / "final-new-tests.json").read_text())["tests"]
    assert [t["metric"] for t in tests] == ["success_pct", "spl", "curve_auc_pct"]
    assert tests[0]["welch"]["p"] < 0.05


def test_a_learner_screen_row_from_a_base_counts_the_bases_seconds_and_starts_at_its_evaluation(tmp_path):
    """tools/learner_screen.py: a run started from a base (init_from.json) has the base's
    training seconds added to its evaluations' and the base's own evaluation as step 0, found
    in OUT/bases/ wherever the folder was when the run was trained."""
    tool = project_tool("learner_screen")
    run, base = tmp_path / "runs" / "row_seed0", tmp_path / "bases" / "pretrain-1m_seed0"
    run.mkdir(parents=True)
    base.mkdir(parents=True)
    (run / "init_from.json").write_text(json.dumps({"path": "/elsewhere/bases/pretrain-1m_seed0", "step": 0,
                                                     "training_seconds": 300.0}))
    (run / "evaluations.csv").write_text("step,updates,seconds,env,env_name,episodes,success_pct,spl,episode_length\n"
                                         "50000,600,40.0,0,a,50,80.0,0.5,30\n50000,600,40.0,1,b,150,60.0,0.3,40\n")
    assert tool.evaluations(run) == [{"step": 50000, "updates": 600, "seconds": 340.0, "success_pct": 65.0,
                                      "min_room_pct": 60.0, "spl": 0.35}]
    zero = tool.point(0, 0, 300.0, [(100, 70.0, 0.4), (100, 50.0, 0.2)])
    (base / tool.BASE_EVALUATION).write_text(json.dumps(zero))
    assert tool.evaluations(run)[0] == zero == {"step": 0, "updates": 0, "seconds": 300.0, "success_pct": 60.0,
                                                "min_room_pct": 50.0, "spl": 0.3}


def test_the_imitation_benchmark_times_the_loop_in_a_fresh_process(tmp_path):
    """tools/bench_imitation.py: a row is the loop's draw and update times and pairs/s, from a
    subprocess importing merlin from the given checkout."""
    root = Path(__file__).resolve().parents[1]
    tool = project_tool("bench_imitation")
    files = two_noise_rooms(tmp_path)
    for share in (1, 2):
        row = tool.timing(root, files, updates=2, batch=16, options={"image_size": 40, "hidden": 32}, share=share)
        assert row.keys() == {"draw_ms", "update_ms", "pairs_per_s"} and min(row.values()) > 0


def test_view_aliasing_counts_targets_and_views_that_look_like_another_states():
    """tools/view_aliasing.py: a target view with another state's pixels, and the views
    nearer another state's view than their own state's, are counted; distinct ones are not."""
    from gridnav.env import Environment

    tool = project_tool("view_aliasing")
    views = np.zeros((4, 3, 8, 8, 3), dtype=np.uint8)
    for s, v in np.ndindex(4, 3):
        views[s, v] = 40 * s + v  # each state its own shade, its three views one level apart
    paths = np.abs(np.arange(4)[:, None] - np.arange(4)[None, :]).astype(np.int32)  # a corridor
    plain = Environment("room", views.copy(), np.ones((4, 3), dtype=bool), np.zeros((4, 4), dtype=np.int64),
                        paths, np.arange(4))
    counts = tool.room_aliasing(plain)
    assert counts["targets_identical"] == counts["targets_below_0.001"] == counts["views_nearest_elsewhere"] == 0
    assert counts["look_alikes_median"] is None and counts["look_alike_actions_median"] is None
    assert counts["mean_shortest_path"] == 20 / 12  # 6 pairs at 1, 4 at 2, 2 at 3 actions
    views[1, 0] = views[0, 0]  # state 1's target view shows state 0's pixels
    counts = tool.room_aliasing(Environment("room", views, plain.valid, plain.next_state, plain.shortest_path,
                                            plain.targets))
    assert counts["targets_identical"] == counts["targets_below_0.0001"] == 2 and counts["states"] == 4
    assert counts["views_nearest_elsewhere"] == 2 and counts["valid_views"] == 12  # views 0 of states 0 and 1
    assert counts["look_alikes_median"] == 1 and counts["look_alike_actions_median"] == 1  # each other's, 1 apart


def test_target_failures_groups_episodes_by_how_alike_the_target_looks_and_where_failures_end():
    """tools/target_failures.py: targets are classed by their nearest other view 0, each
    class's success and failures counted, and a failure's last state named a look-alike of
    the target, near it or elsewhere."""
    from gridnav.env import Environment

    tool = project_tool("target_failures")
    views = np.zeros((6, 2, 8, 8, 3), dtype=np.uint8)
    for s in range(6):
        views[s] = 40 * s
    views[4, 0] = views[0, 0]  # states 0 and 4 show the same target view
    views[5, 0] = views[1, 0] + 6  # 5 looks like 1 within 1e-3 (6/255 a pixel)
    paths = np.abs(np.arange(6)[:, None] - np.arange(6)[None, :]).astype(np.int32)  # a corridor
    room = Environment("room", views, np.ones((6, 2), dtype=bool), np.zeros((6, 4), dtype=np.int64), paths,
                       np.arange(6))
    assert [tool.target_class(x) for x in (0.0, 5e-5, 5e-4, 0.01)] == ["identical", "below 1e-4", "below 1e-3",
                                                                       "the rest"]
    episodes = [[2, 0, 4, 0, 200, 2],   # target 0 (identical to 4), failed at its look-alike
                [3, 0, 0, 1, 3, 3],     # target 0, reached
                [0, 5, 1, 0, 200, 5],   # target 5 (like 1), failed at its look-alike 1
                [0, 3, 2, 0, 200, 3],   # target 3 (distinct), failed 1 action away
                [5, 2, 0, 0, 200, 3],   # target 2, failed 2 actions away ... near
                [0, 3, 3, 1, 3, 3]]     # target 3, reached
    figures = tool.room_failures(room, episodes)
    classes = {g["class"]: g for g in figures["classes"]}
    assert figures["episodes"] == 6 and figures["failures"] == 4 and abs(figures["success_pct"] - 100 / 3) < 1e-9
    assert (classes["identical"]["targets"], classes["identical"]["episodes"], classes["identical"]["failures"],
            classes["identical"]["success_pct"]) == (2, 2, 1, 50.0)
    assert (classes["below 1e-3"]["targets"], classes["below 1e-3"]["episodes"],
            classes["below 1e-3"]["success_pct"]) == (2, 1, 0.0)
    assert classes["below 1e-4"]["episodes"] == 0 and classes["below 1e-4"]["success_pct"] is None
    rest = classes["the rest"]
    assert (rest["targets"], rest["episodes"], rest["failures"]) == (2, 3, 2)
    assert list(figures["ended"].values()) == [2, 2, 0]


def test_evaluate_policy_lists_every_episode_when_asked(target_run):
    """per_episode: one row per episode, [start, target, last, success, steps, shortest path],
    agreeing with the room's success rate; a reached target is the last state."""
    from gridnav.env import load_environments
    from merlin.evaluate import evaluate_policy, load_run

    config, model, _ = load_run(target_run[0])
    environments = load_environments(config.data, config.image_size, targets=config.targets)
    options = dict(image_size=config.image_size, max_steps=config.max_steps, episodes=20, seed=1,
                   environments=environments)
    plain = evaluate_policy(model, config.data, **options)
    report = evaluate_policy(model, config.data, per_episode=True, **options)
    rows = report["environments"][0]["each_episode"]
    assert "each_episode" not in plain["environments"][0] and len(rows) == 20
    assert report["environments"][0]["success_pct"] == plain["environments"][0]["success_pct"]
    assert 100 * np.mean([r[3] for r in rows]) == report["environments"][0]["success_pct"]
    assert all(target == 3 and start != 3 and shortest >= 1 for start, target, _, _, _, shortest in rows)
    assert all(last == target for _, target, last, success, _, _ in rows if success)
    assert all(steps == config.max_steps for *_, success, steps, _ in rows if not success)

"""gridnav evaluate's reports: kept, never silently replaced by one of other figures."""

import json

import pytest
from click.testing import CliRunner

from gridnav.cli import main


def _evaluate(run, *args):
    return CliRunner().invoke(main, ["evaluate", str(run), *args])


@pytest.mark.slow  # each trains a tiny run (the session's target_run fixture) and evaluates it
def test_a_report_of_other_options_goes_beside_the_kept_one_and_replacing_it_needs_replace(target_run, tmp_path):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(target_run[0], run)
    first = _evaluate(run, "--episodes", "30")
    assert first.exit_code == 0, first.output
    assert "wrote " + str(run / "evaluation-episodes30.json") in first.output
    kept = (run / "evaluation-episodes30.json").read_bytes()
    # the same evaluation again replaces it with the same figures, and says so
    again = _evaluate(run, "--episodes", "30")
    assert again.exit_code == 0 and "replacing the same evaluation" in again.output
    assert json.loads((run / "evaluation-episodes30.json").read_bytes())["overall"] == json.loads(kept)["overall"]
    # the defaults' name; other options are named for what differs, and never land on another report
    assert _evaluate(run, "--episodes", "1000", "--max-steps", "12").exit_code == 0  # 12 is the run's t_lm
    default = (run / "evaluation.json").read_bytes()
    greedy = _evaluate(run, "--episodes", "10", "--greedy", "--seed", "2", "--max-steps", "5")
    assert greedy.exit_code == 0, greedy.output
    assert (run / "evaluation-episodes10-greedy-seed2-maxsteps5.md").is_file()
    assert (run / "evaluation.json").read_bytes() == default
    report = json.loads((run / "evaluation-episodes10-greedy-seed2-maxsteps5.json").read_text())
    assert (report["greedy"], report["seed"], report["max_steps"], report["overall"]["episodes"]) == (True, 2, 5, 10)
    # an explicit --out holding another evaluation is refused, whole, until --replace
    refused = _evaluate(run, "--episodes", "10", "--out", str(run / "evaluation"))
    assert refused.exit_code == 1 and "holds another evaluation (episodes 1000)" in refused.output
    assert "--replace" in refused.output and (run / "evaluation.json").read_bytes() == default
    replaced = _evaluate(run, "--episodes", "10", "--out", str(run / "evaluation"), "--replace")
    assert replaced.exit_code == 0 and "as --replace asked" in replaced.output
    assert json.loads((run / "evaluation.json").read_text())["overall"]["episodes"] == 10


@pytest.mark.slow
def test_a_report_of_another_checkpoint_goes_beside_it_named_for_the_step(target_run, tmp_path):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(target_run[0], run)
    (run / "evaluation.json").write_text(json.dumps({"steps": 1, "greedy": False, "seed": 0, "max_steps": 12,
                                                     "environments": [{"file": str(target_run[1])}],
                                                     "overall": {"episodes": 1000}}))
    (run / "evaluation.md").write_text("an older checkpoint's report\n")
    result = _evaluate(run, "--episodes", "1000")
    assert result.exit_code == 0, result.output
    step = json.loads((run / "summary.json").read_text())["steps"]
    assert f"evaluation-step{step}.json" in result.output and "beside" in result.output
    assert (run / "evaluation.md").read_text() == "an older checkpoint's report\n"


@pytest.mark.slow
def test_evaluate_on_other_files_names_them(target_run, tmp_path):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(target_run[0], run)
    other = tmp_path / "room_uniform0.5.h5"
    shutil.copy(target_run[1], other)
    result = _evaluate(run, "--data", str(other), "--episodes", "8")
    assert result.exit_code == 0, result.output
    assert (run / "evaluation-episodes8-on-room_uniform0_5.json").is_file()

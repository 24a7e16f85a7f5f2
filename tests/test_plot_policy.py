import cv2
import numpy as np
import pytest
from click.testing import CliRunner
from conftest import tiny_run

from gridnav.cli import main


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A tiny run on a random target every episode."""
    return tiny_run(tmp_path_factory.mktemp("policy"), steps=600, hidden=32, max_steps=20)


@pytest.mark.slow
def test_plot_policy_with_video(trained, tmp_path):
    run, data = trained
    png, mp4 = tmp_path / "policy.png", tmp_path / "episode.mp4"
    result = CliRunner().invoke(main, ["plot-policy", str(run), "--data", str(data), "--target", "3", "-o", str(png),
                                       "--video", str(mp4), "--start", "20"])
    assert result.exit_code == 0, result.output
    actions = int(result.output.split("episode of ")[1].split(" actions")[0])
    image = cv2.imread(str(png))
    assert image is not None and image.shape[0] > 100
    from gridnav.data.preview import MISSED, REACHED, TARGET

    reached = "reached the target" in result.output and "did not" not in result.output
    path = REACHED if reached else MISSED  # the episode's path, in drive's colours for its outcome
    assert (np.abs(image.astype(int) - list(path)).sum(axis=2) < 30).any()
    assert (np.abs(image.astype(int) - list(TARGET)).sum(axis=2) < 30).any()  # the target's ring
    video = cv2.VideoCapture(str(mp4))
    assert int(video.get(cv2.CAP_PROP_FRAME_COUNT)) == actions + 1
    assert 1 <= actions <= 20


@pytest.mark.slow
def test_plot_policy_bad_states(trained, tmp_path):
    run, data = trained
    result = CliRunner().invoke(main, ["plot-policy", str(run), "--data", str(data), "--target", "999"])
    assert result.exit_code == 1 and "--target must be a state" in result.output
    result = CliRunner().invoke(main, ["plot-policy", str(run), "--data", str(data), "--target", "3", "--start", "3"])
    assert result.exit_code == 1 and "--start must be a state that can reach the target" in result.output


@pytest.mark.slow
def test_plot_policy_draws_the_runs_own_target_unless_told_and_a_random_target_run_needs_one(target_run, trained,
                                                                                           tmp_path):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(target_run[0], run)
    result = CliRunner().invoke(main, ["plot-policy", str(run), "--data", str(target_run[1])])
    assert result.exit_code == 0, result.output
    assert "target state 3, the run's own" in result.output and (run / "policy_3.png").is_file()
    told = CliRunner().invoke(main, ["plot-policy", str(run), "--data", str(target_run[1]), "--target", "7"])
    assert told.exit_code == 0 and "(--target)" in told.output and (run / "policy_7.png").is_file()
    random_run, data = trained  # trained on a random target every episode
    refused = CliRunner().invoke(main, ["plot-policy", str(random_run), "--data", str(data)])
    assert refused.exit_code == 1 and "random target every episode" in refused.output and "--target S" in refused.output
    wrong = CliRunner().invoke(main, ["plot-policy", str(run), "--data", str(target_run[1]), "--env-index", "4"])
    assert wrong.exit_code == 1 and "has 1 environments" in wrong.output

import cv2
import numpy as np
import pytest
from click.testing import CliRunner
from conftest import make_grid

from gridnav.cli import main
from gridnav.dataset import write_grid
from merlin.config import TrainConfig
from merlin.trainer import train


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    folder = tmp_path_factory.mktemp("policy")
    data = folder / "room.h5"
    write_grid(data, make_grid(views=2, size=40, seed=0, name="room"))
    run = folder / "run"
    train(TrainConfig(data=[str(data)], steps=600, workers=1, envs_per_worker=2, image_size=40, feature_dim=32,
                      hidden=32, max_steps=20), run, progress=False, echo=lambda *_: None)
    return run, data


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
    assert (np.abs(image.astype(int) - [30, 30, 220]).sum(axis=2) < 30).any()  # the episode's path is drawn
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

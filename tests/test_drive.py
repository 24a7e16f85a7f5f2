"""merlin.drive: the policy in the live scene. With exact motion the live drive is the grid."""

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from gridnav.cli import main
from gridnav.motion import Actuation
from merlin.config import TrainConfig
from merlin.drive import LiveScene, drive_episode, open_grid
from merlin.models import build_model
from merlin.policy import Policy
from scenes import write_scene


@pytest.mark.slow
def test_exact_motion_and_greedy_actions_drive_the_grid_episode_action_for_action(tmp_path):
    scene = write_scene(tmp_path)
    path = tmp_path / "room.h5"
    result = CliRunner().invoke(main, ["render-scene", str(scene), "-o", str(path), "--size", "40x40",
                                       "--samples", "1", "--no-progress"])
    assert result.exit_code == 0, result.output
    config = TrainConfig(data=[str(path)], image_size=40, feature_dim=32, hidden=16)
    torch.manual_seed(3)
    policy = Policy(build_model(config, 1), config, greedy=True)  # any weights: the equivalence does not care
    grid = open_grid(path)
    live = LiveScene(scene, grid)
    # the live camera at a state's nominal pose sees the file's view 0 of that state
    np.testing.assert_array_equal(live.view(grid.pose[5]), grid.rgb[5, 0])
    rng = np.random.default_rng(0)
    for start, target in ((0, 20), (9, 2), (14, 31)):
        episode = drive_episode(policy, live, grid, start, target, actuation=Actuation().scaled(0), rng=rng,
                                max_steps=12)
        state, actions, collisions = start, [], 0  # the same policy stepped on the grid
        for _ in range(12):
            action = policy.act(grid.rgb[state, 0], grid.rgb[target, 0]).index
            actions.append(action)
            after = grid.next_state[state, action]
            collisions += after < 0
            state = state if after < 0 else after
            if state == target:
                break
        assert episode.actions == actions and episode.collisions == collisions
        assert episode.success == (state == target)
        assert np.allclose(episode.poses[-1][:2], grid.pose[state][:2], atol=1e-6)
    live.close()
    grid.close()

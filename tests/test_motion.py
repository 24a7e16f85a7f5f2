"""gridnav.motion: discrete actions at continuous poses, with actuation error and collisions."""

import math

import numpy as np
import pytest
from conftest import make_grid

from gridnav.data.grid import nominal_poses
from gridnav.data.schema import FORWARD, TURN_LEFT
from gridnav.sim.motion import Actuation, blocked, move, pose_error
from gridnav.sim.scene import CollisionProbe
from scenes import write_scene


def test_exact_motion_lands_on_the_grids_moves():
    grid = make_grid(np.ones((3, 3), bool), views=1, size=8, step=0.5)
    poses = nominal_poses(grid.cell, grid.rotation, 0.5, grid.pose[0, :2] - grid.cell[0] * 0.5)
    exact, rng = Actuation().scaled(0), np.random.default_rng(0)
    for s in range(grid.num_states):
        for action in range(4):
            after = grid.next_state[s, action]
            if after < 0:
                continue
            distance, turn = pose_error(move(poses[s], action, 0.5, exact, rng), poses[after])
            assert distance < 1e-6 and turn < 1e-4


def test_errors_follow_the_actuation_and_scale_with_the_drift_level():
    rng = np.random.default_rng(1)
    errors = Actuation(translation=0.05, heading_deg=3.0, bias_deg=1.0).scaled(2)
    ends = np.array([move((0.0, 0.0, 0.0), FORWARD, 0.5, errors, rng) for _ in range(4000)])
    assert np.std(ends[:, 0]) == pytest.approx(0.5 * 0.10, rel=0.05)  # twice 5% of the step
    heading = (np.degrees(ends[:, 2]) + 180) % 360 - 180
    assert np.mean(heading) == pytest.approx(2.0, abs=0.3) and np.std(heading) == pytest.approx(6.0, rel=0.05)
    turns = np.array([move((0.0, 0.0, 0.0), TURN_LEFT, 0.5, errors, rng) for _ in range(4000)])
    assert np.allclose(turns[:, :2], 0) and np.degrees(turns[:, 2]).mean() == pytest.approx(92.0, abs=0.3)
    with pytest.raises(ValueError, match="drift level"):
        Actuation().scaled(-1)


def test_a_move_into_furniture_is_blocked(tmp_path):
    probe = CollisionProbe(write_scene(tmp_path), robot_radius=0.18)
    start = (0.75, 0.75, 0.0)  # facing the crate at x 1.15-1.35
    end = move(start, FORWARD, 0.5, Actuation().scaled(0), np.random.default_rng(0))
    assert blocked(probe, start, end, 0.18)
    assert not blocked(probe, start, move(start, TURN_LEFT, 0.5, Actuation().scaled(0), np.random.default_rng(0)),
                       0.18)
    assert not blocked(probe, (0.25, 0.75, 0.0), (0.25, 1.25, math.pi / 2), 0.18)  # a free move up

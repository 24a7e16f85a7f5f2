"""merlin.drive: the policy in the live scene. With exact motion the live drive is the grid."""

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from gridnav.cli import main
from gridnav.sim.motion import Actuation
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
        assert episode.success == (state == target) and episode.nominal[-1] == state  # exact: nominal is true
        assert np.allclose(episode.poses[-1][:2], grid.pose[state][:2], atol=1e-6)
    live.close()
    grid.close()


def _rendered_run(tmp_path, **options):
    """(scene, run folder): a test scene rendered at 40x40 and a tiny MERLIN run trained on it."""
    from merlin.trainer import train

    scene = write_scene(tmp_path)
    path = tmp_path / "room.h5"
    assert CliRunner().invoke(main, ["render-scene", str(scene), "-o", str(path), "--size", "40x40", "--samples",
                                     "1", "--no-progress"]).exit_code == 0
    run = tmp_path / "run"
    train(TrainConfig(data=[str(path)], workers=1, envs_per_worker=2, image_size=40, feature_dim=32, hidden=16,
                      **({"pretrain_samples": 0} | options)), run, progress=False, echo=lambda *_: None)
    return scene, run


@pytest.mark.slow
def test_gridnav_drive_reports_every_drift_level_on_the_same_episodes(tmp_path):
    import json

    scene, run = _rendered_run(tmp_path, steps=200, max_steps=10)
    out = tmp_path / "drive"
    result = CliRunner().invoke(main, ["drive", str(run), "--scene", str(scene), "--out", str(out), "--episodes", "4",
                                       "--drift", "0,2", "--max-steps", "8", "--video", "--video-drives", "1"])
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in out.iterdir()) == ["drive.json", "drive.md", "drive.mp4", "drive.png"]
    report = json.loads((out / "drive.json").read_text())
    assert [level["drift"] for level in report["levels"]] == [0.0, 2.0] and report["env_name"] == "room"
    exact, rough = report["levels"]
    assert [(d["start"], d["target"]) for d in exact["drives"]] == [(d["start"], d["target"]) for d in rough["drives"]]
    for level in report["levels"]:
        assert 0 <= level["success_pct"] <= 100 and all(len(d["poses"]) == len(d["actions"]) + 1
                                                        for d in level["drives"])
    assert "| 2 | 4 |" in (out / "drive.md").read_text()
    import cv2

    # the video: a frame per action and one at the end, for the first drive of each level
    frames = cv2.VideoCapture(str(out / "drive.mp4")).get(cv2.CAP_PROP_FRAME_COUNT)
    assert frames == sum(len(level["drives"][0]["actions"]) + 1 for level in report["levels"])
    plot = cv2.imread(str(out / "drive.png"))
    assert plot is not None and plot.shape[1] > 2 * plot.shape[0] * 0.5  # a panel per level, side by side
    for level in report["levels"]:
        for drive in level["drives"]:
            assert len(drive["nominal"]) == len(drive["poses"])
            assert drive["turn_bursts"] <= len(drive["actions"]) // 3 and 0 <= drive["turns_pct"] <= 100
    # a scene the run was not trained on, with no --env to say which environment it is
    other = write_scene(tmp_path, name="elsewhere.xml")
    refused = CliRunner().invoke(main, ["drive", str(run), "--scene", str(other), "--out", str(tmp_path / "x")])
    assert refused.exit_code == 1 and "none named like this scene" in refused.output
    # a scene of the right name that is not the one the file was rendered from
    changed = tmp_path / "changed"
    changed.mkdir()
    edited = write_scene(changed, scene.read_text().replace("<worldbody>", "<worldbody><!-- edited -->"))
    refused = CliRunner().invoke(main, ["drive", str(run), "--scene", str(edited), "--out", str(tmp_path / "y")])
    assert refused.exit_code == 1 and "not the scene" in refused.output, refused.output
    bad = CliRunner().invoke(main, ["drive", str(run), "--scene", str(scene), "--out", str(out), "--drift", "1,x"])
    assert bad.exit_code == 2 and "--drift" in bad.output


def test_behaviour_counts_turn_bursts_straight_strides_and_pushes():
    from gridnav.data.schema import BACKWARD, FORWARD, TURN_LEFT, TURN_RIGHT
    from merlin.drive import behaviour

    moves = [FORWARD, FORWARD, TURN_LEFT, TURN_LEFT, TURN_RIGHT, FORWARD, FORWARD, BACKWARD, TURN_LEFT, TURN_LEFT]
    x = [0, 1, 2, 2, 2, 2, 2, 2, 2, 2, 2]  # the robot's x after each action: the last forwards and backward blocked
    poses = [(v, 0.0, 0.0) for v in x]
    assert behaviour(moves, poses) == {"turns_pct": 50.0, "turn_bursts": 1, "longest_stride": 2, "longest_push": 3}
    assert behaviour([], [(0.0, 0.0, 0.0)])["turns_pct"] == 0.0
    assert behaviour([TURN_LEFT] * 7, [(0.0, 0.0, 0.0)] * 8)["turn_bursts"] == 1  # one burst, however long


def test_drive_pairs_go_to_the_runs_targets_and_refuse_bad_states_naming_the_option(grid_file):
    from gridnav.data.dataset import GridFile
    from gridnav.errors import GridnavError
    from merlin.drive import drive_pairs

    with GridFile(grid_file) as grid:
        n, distance = grid.num_states, grid.shortest_path[()]
        rng = np.random.default_rng(0)
        own = drive_pairs(grid, 40, rng, targets=[3, 7])
        assert {g for _, g in own} == {3, 7} and all(distance[b, g] > 0 for b, g in own)
        anywhere = drive_pairs(grid, 200, rng)
        assert len({g for _, g in anywhere}) > n // 2 and all(distance[b, g] > 0 for b, g in anywhere)
        fixed = drive_pairs(grid, 5, rng, start=0, targets=[0, 3])  # the start is no target of its own
        assert fixed == [(0, 3)] * 5
        for options, words in (({"start": n}, f"--start {n}: {grid_file} has {n} states (0..{n - 1})"),
                               ({"target": 99999}, "--target 99999"),
                               ({"start": 5, "target": 5}, "--start 5 is the --target"),
                               ({"targets": [n + 1]}, "the run's targets")):
            with pytest.raises(GridnavError, match=words.replace("(", r"\(").replace(")", r"\)")):
                drive_pairs(grid, 3, rng, **options)


@pytest.mark.slow
def test_drive_goes_to_the_runs_own_target_says_so_and_a_refused_drive_leaves_no_folder(tmp_path):
    import json

    scene, run = _rendered_run(tmp_path, steps=100, max_steps=6, targets=[[9]])
    common = ["drive", str(run), "--scene", str(scene), "--episodes", "6", "--drift", "0", "--max-steps", "3"]
    own = CliRunner().invoke(main, [*common, "--out", str(tmp_path / "own")])
    assert own.exit_code == 0, own.output
    assert "targets: the run's own for this environment (9)" in own.output
    report = json.loads((tmp_path / "own" / "drive.json").read_text())
    assert {d["target"] for d in report["levels"][0]["drives"]} == {9} and report["targets"]["source"] == "the run's"
    anywhere = CliRunner().invoke(main, [*common, "--out", str(tmp_path / "any"), "--any-target", "--env", "0"])
    assert anywhere.exit_code == 0 and "--any-target; the run was trained toward 9" in anywhere.output
    drives = json.loads((tmp_path / "any" / "drive.json").read_text())["levels"][0]["drives"]
    assert len({d["target"] for d in drives}) > 1
    for extra, words in ((["--target", "99999"], "--target 99999: "), (["--start", "4", "--target", "4"], "is the"),
                         (["--episodes", "0"], "--episodes"), (["--env-index", "3"], "--env-index 3")):
        out = tmp_path / "refused" / "deep"
        result = CliRunner().invoke(main, [*common, *extra, "--out", str(out)])
        assert result.exit_code in (1, 2) and words in result.output, result.output
        assert not (tmp_path / "refused").exists()
    changed = tmp_path / "changed"
    changed.mkdir()
    edited = write_scene(changed, scene.read_text().replace("<worldbody>", "<worldbody><!-- edited -->"))
    result = CliRunner().invoke(main, ["drive", str(run), "--scene", str(edited), "--out", str(tmp_path / "refused")])
    assert result.exit_code == 1 and "not the scene" in result.output and not (tmp_path / "refused").exists()

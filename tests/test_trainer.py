import dataclasses
import importlib.util
import itertools
import json
import os
from pathlib import Path

import numpy as np
import pytest
import torch
from click.testing import CliRunner
from conftest import make_grid

from gridnav.cli import main
from gridnav.data.dataset import write_grid
from gridnav.errors import GridnavError
from merlin.a3c import worker_environments
from merlin.checkpoint import load_checkpoint
from merlin.config import TrainConfig, config_from_dict, read_config_file
from merlin.evaluate import evaluate, markdown_table
from merlin.learner import build_optimizer, n_step_returns, restore_optimizer
from merlin.models import build_model
from merlin.trainer import train


def test_n_step_returns_against_a_hand_computed_reference():
    gamma = 0.9
    # two environments, four steps; env 0 reaches its target at t = 1, env 1 is truncated at t = 2
    rewards = np.array([[-0.01, -0.01], [10.0, -0.01], [-0.01, -1.01], [-0.01, -0.01]])
    terminated = np.array([[0, 0], [1, 0], [0, 0], [0, 0]], dtype=bool)
    truncated = np.array([[0, 0], [0, 0], [0, 1], [0, 0]], dtype=bool)
    truncated_value = np.array([[0, 0], [0, 0], [0, 2.0], [0, 0]])
    bootstrap = np.array([5.0, 3.0])
    returns = n_step_returns(rewards, terminated, truncated, bootstrap, truncated_value, gamma)
    env0 = [-0.01 + 0.9 * 10.0, 10.0, -0.01 + 0.9 * (-0.01 + 0.9 * 5.0), -0.01 + 0.9 * 5.0]
    r2 = -1.01 + 0.9 * 2.0
    env1 = [-0.01 + 0.9 * (-0.01 + 0.9 * r2), -0.01 + 0.9 * r2, r2, -0.01 + 0.9 * 3.0]
    np.testing.assert_allclose(returns[:, 0], env0)
    np.testing.assert_allclose(returns[:, 1], env1)


def test_workers_split_environments_equally():
    assert [worker_environments(r, 4, 2) for r in range(4)] == [[0], [1], [0], [1]]
    assert [worker_environments(r, 2, 4) for r in range(2)] == [[0, 2], [1, 3]]


@pytest.fixture
def corridor(tmp_path):
    """Four cells in a row; each state's view is its own colour with a stripe as wide as its rotation."""
    grid = make_grid(np.ones((4, 1), bool), views=1, size=40, seed=0, name="corridor")
    palette = np.random.default_rng(0).integers(0, 256, (grid.num_states, 3))
    for s in range(grid.num_states):
        grid.rgb[s, 0] = palette[s]
        grid.rgb[s, 0, :, : 5 * (1 + grid.rotation[s])] = 255 - palette[s]
    path = tmp_path / "corridor.h5"
    write_grid(path, grid)
    return path


def small(data, **kw):
    """A small run of the paper's method (no shaping, auxiliary loss, imitation or pretraining:
    what these tests were written for) unless ``kw`` says otherwise."""
    values = dict(data=[str(p) for p in data], workers=2, envs_per_worker=4, image_size=40, feature_dim=64, hidden=64,
                  max_steps=30, shaping=0.0, aux_actions=0.0, imitation=0.0, pretrain_samples=0,
                  log_every=2000, seed=0)
    values.update(kw)
    return TrainConfig(**values)


@pytest.mark.slow
def test_short_training_run_learns_a_tiny_grid(tmp_path, corridor):
    run = tmp_path / "run"
    # hogwild updates are not deterministic, so the budget is generous and training stops at convergence,
    # judged on frozen evaluations: the training episodes' rolling success once passed 99% while the frozen
    # policy succeeded in 67.5% (their weights learn on the very episode they act in)
    config = small([corridor], steps=60000, targets=[[13]], stop_at_convergence=True, eval_every=1000,
                   eval_episodes=50, converge_on="evaluation")
    summary = train(config, run, progress=False, echo=lambda *_: None)
    assert summary["converged"] is not None, summary
    assert summary["converged"]["step"] <= summary["steps"] < 60000 and summary["episodes"][0] >= 100
    # 200 fresh episodes with other seeds, against 42% for a random walk (random_walk, same starts and targets)
    report = evaluate(run, episodes=200, seed=1)
    assert report["overall"]["success_pct"] >= 80.0, report
    assert report["environments"][0]["rc_accuracy_pct"] == 100.0
    rows = (run / "metrics.csv").read_text().splitlines()
    assert rows[0].startswith("step,updates,env,env_name,episodes,rolling_success")
    assert json.loads((run / "config.json").read_text())["targets"] == [[13]]
    checkpoint = load_checkpoint(run)
    assert checkpoint["step"] == summary["steps"] and checkpoint["config"]["model"] == "merlin"


@pytest.fixture
def two_corridors(tmp_path, corridor):
    """The corridor, and a second room of the same shape in other colours: only the views tell them apart."""
    grid = make_grid(np.ones((4, 1), bool), views=1, size=40, seed=0, name="other")
    palette = np.random.default_rng(7).integers(0, 256, (grid.num_states, 3))
    for s in range(grid.num_states):
        grid.rgb[s, 0] = palette[s]
        grid.rgb[s, 0, : 5 * (1 + grid.rotation[s])] = 255 - palette[s]  # stripes across, not down
    other = tmp_path / "other.h5"
    write_grid(other, grid)
    return [corridor, other]


@pytest.mark.slow
def test_the_room_classifier_learns_to_tell_two_rooms_apart(tmp_path, two_corridors):
    """RC accuracy with two rooms, where a constant answer scores 50%: trained until both rooms
    converge (the budget is generous)."""
    run = tmp_path / "run"
    summary = train(small(two_corridors, steps=80000, targets=[[13], [2]], stop_at_convergence=True, algo="a2c"),
                    run, progress=False, echo=lambda *_: None)  # in-process (the suite's time): RC is the engines'
    assert summary["converged"] is not None, summary
    report = evaluate(run, episodes=200, seed=1)
    accuracy = [e["rc_accuracy_pct"] for e in report["environments"]]
    assert min(accuracy) >= 95.0, accuracy


@pytest.mark.slow
def test_resume_continues_steps_and_optimiser_state(tmp_path, corridor):
    run = tmp_path / "run"
    train(small([corridor], steps=2000, model="zhu2017"), run, progress=False, echo=lambda *_: None)
    first = load_checkpoint(run)
    updates = float(next(iter(first["optimizer"]["state"].values()))["step"])
    # the saved statistics load back into a fresh shared optimiser exactly
    config = config_from_dict(first["config"], "checkpoint")
    model = build_model(config, 1)
    model.load_state_dict(first["model"])
    optimizer = build_optimizer(config, model)
    restore_optimizer(optimizer, first["optimizer"])
    for saved, loaded in zip(first["optimizer"]["state"].values(), optimizer.state.values()):
        torch.testing.assert_close(saved["square_avg"], loaded["square_avg"])
        assert loaded["square_avg"].is_shared()
    with pytest.raises(GridnavError, match="--resume"):
        train(small([corridor], steps=2000), run, progress=False, echo=lambda *_: None)
    with pytest.raises(GridnavError, match="cannot change zhu_aux_input"):  # the predictor's input has its shape
        train(small([corridor], steps=4000, model="zhu2017", zhu_aux_input="siamese"), run, resume=True,
              progress=False, echo=lambda *_: None)
    result = CliRunner().invoke(main, ["train", "--resume", str(run), "--steps", "4000", "--no-progress"])
    assert result.exit_code == 0, result.output
    summary = json.loads((run / "summary.json").read_text())
    assert summary["resumed_from_step"] == first["step"] and summary["steps"] >= 4000
    second = load_checkpoint(run)
    # the optimiser's update count went on from the saved one instead of starting again
    assert float(next(iter(second["optimizer"]["state"].values()))["step"]) > 1.5 * updates
    assert sum(second["history"]["episodes"]) > sum(first["history"]["episodes"])


def test_switches_turn_off_over_a_config_file():
    """A switch a config file or a resumed run turns on (stop_at_convergence) can be turned off."""
    command = main.get_command(None, "train")
    for args, value in (([], None), (["--stop-at-convergence"], True), (["--no-stop-at-convergence"], False)):
        assert command.make_context("train", ["--out", "run", *args]).params["stop_at_convergence"] is value


def test_bad_input(tmp_path, corridor):
    with pytest.raises(GridnavError, match="no training data"):
        train(TrainConfig(data=[]), tmp_path / "a", progress=False)
    with pytest.raises(GridnavError, match="no such grid file"):
        train(TrainConfig(data=[str(tmp_path / "none.h5")]), tmp_path / "a", progress=False)
    with pytest.raises(GridnavError, match="unknown option"):
        config_from_dict({"data": [str(corridor)], "learning_rate": 1}, "cfg.toml")
    bad = tmp_path / "cfg.toml"
    bad.write_text("steps = [")
    with pytest.raises(GridnavError, match="cannot parse"):
        read_config_file(bad)
    result = CliRunner().invoke(main, ["train", "--data", str(corridor), "--out", str(tmp_path / "r"),
                                       "--config", str(bad)])
    assert result.exit_code == 1 and "cfg.toml" in result.output and "Traceback" not in result.output
    result = CliRunner().invoke(main, ["train", "--data", str(corridor)])
    assert result.exit_code == 2 and "--out" in result.output


@pytest.mark.slow
def test_config_file_and_cli_overrides(tmp_path, corridor):
    config = tmp_path / "train.toml"
    config.write_text(f'data = ["{corridor}"]\nsteps = 500\nworkers = 1\nenvs_per_worker = 2\nimage_size = 40\n'
                      f'feature_dim = 32\n'
                      f'hidden = 32\nmodel = "zhu2017"\npretrain_samples = 0\n')
    run = tmp_path / "run"
    result = CliRunner().invoke(main, ["train", "--config", str(config), "--out", str(run), "--steps", "600",
                                       "--no-progress"])
    assert result.exit_code == 0, result.output
    saved = json.loads((run / "config.json").read_text())
    assert saved["steps"] == 600 and saved["model"] == "zhu2017" and saved["workers"] == 1
    result = CliRunner().invoke(main, ["evaluate", str(run), "--episodes", "4", "--out", str(tmp_path / "ev")])
    assert result.exit_code == 0, result.output
    assert "| corridor | 4 |" in result.output and (tmp_path / "ev.md").exists()
    assert json.loads((tmp_path / "ev.json").read_text())["overall"]["rc_accuracy_pct"] is None


@pytest.mark.slow
def test_targets_option_and_mismatched_evaluation(tmp_path, corridor):
    run = tmp_path / "run"
    result = CliRunner().invoke(main, ["train", "--data", str(corridor), "--out", str(run), "--steps", "400",
                                       "--workers", "1", "--envs-per-worker", "2", "--image-size", "40",
                                       "--targets", "13,14", "--pretrain-samples", "0", "--no-progress"])
    assert result.exit_code == 0, result.output
    assert json.loads((run / "config.json").read_text())["targets"] == [[13, 14]]
    result = CliRunner().invoke(main, ["train", "--data", str(corridor), "--out", str(tmp_path / "x"),
                                       "--targets", "a;b"])
    assert result.exit_code == 2 and "expected state numbers" in result.output
    result = CliRunner().invoke(main, ["evaluate", str(run), "--data", str(corridor), str(corridor)])
    assert result.exit_code == 1 and "trained on 1 environments but 2 files" in result.output


def test_evaluation_reports_merlins_attention_per_environment(corridor):
    from merlin.evaluate import evaluate_policy
    from merlin.models import Merlin, Zhu2017

    torch.manual_seed(0)
    model = Merlin(n_experts=3, n_rooms=2, image_size=40, feature_dim=16, hidden=16)
    last = model.attention[-1]
    with torch.no_grad():  # weights independent of the views: softmax([1, 0, 0]) at every step
        last.weight.zero_()
        last.bias.copy_(torch.tensor([1.0, 0.0, 0.0]))
    report = evaluate_policy(model, [corridor, corridor], image_size=40, max_steps=10, episodes=8, batch=4)
    expected = np.exp([1.0, 0.0, 0.0]) / np.exp([1.0, 0.0, 0.0]).sum()
    for environment in report["environments"]:
        assert environment["attention"]["mean_weight"] == pytest.approx(expected, abs=1e-6)
        assert environment["attention"]["first_choice_pct"] == pytest.approx([100, 0, 0])
    with torch.no_grad():
        last.bias.copy_(torch.tensor([0.0, 30.0, 0.0]))  # all on expert 2
    report = evaluate_policy(model, [corridor, corridor], image_size=40, max_steps=10, episodes=8, batch=4)
    assert report["environments"][1]["attention"]["mean_weight"] == pytest.approx([0, 1, 0], abs=1e-6)
    assert report["environments"][1]["attention"]["first_choice_pct"] == pytest.approx([0, 100, 0])
    assert "| corridor | 0.00 (0%) | 1.00 (100%) | 0.00 (0%) |" in markdown_table(
        {"run": "r", "model": "merlin", "steps": 0, **report})
    zhu = evaluate_policy(Zhu2017(image_size=40, feature_dim=16, width=16), [corridor], image_size=40,
                          max_steps=10, episodes=4, batch=4)
    assert zhu["environments"][0]["attention"] is None  # no experts to weigh


@pytest.mark.slow
def test_batched_evaluation_matches_one_episode_at_a_time(tmp_path, corridor):
    run = tmp_path / "run"
    train(small([corridor], steps=600, model="zhu2017"), run, progress=False, echo=lambda *_: None)
    # greedy actions on one view per state: nothing random but the episodes' seeded starts,
    # so stepping 16 episodes together must give exactly the one-at-a-time figures; the
    # policy's logits are spread so that float rounding of a batch cannot break a near-tie
    checkpoint = load_checkpoint(run)
    for key in ("policy_head.0.weight", "policy_head.0.bias"):
        checkpoint["model"][key] *= 1000
    torch.save(checkpoint, run / "checkpoint.pt")
    one = evaluate(run, episodes=40, greedy=True, seed=3, batch=1)
    many = evaluate(run, episodes=40, greedy=True, seed=3, batch=16)
    for key in ("episode_length", "success_pct", "collisions", "spl", "episodes"):
        assert one["overall"][key] == pytest.approx(many["overall"][key]), key
    assert many["batch"] == 16
    assert many["environments"][0]["episodes"] == 40
    with pytest.raises(GridnavError, match="cannot cover"):
        evaluate(run, [corridor, corridor], episodes=1)
    report = evaluate(run, episodes=10, targets=[[13]])
    assert report["environments"][0]["episodes"] == 10


def random_walk_chain(grid, target):
    """The uniform random policy on ``grid`` as a Markov chain (a blocked move stays), ``target`` absorbing."""
    n = grid.num_states
    chain = np.zeros((n, n))
    for s in range(n):
        for nxt in grid.next_state[s]:
            chain[s, s if nxt < 0 else nxt] += 0.25
    chain[target] = 0
    chain[target, target] = 1
    return chain


def test_success_by_distance_matches_the_markov_chain_start_by_start(tmp_path):
    from gridnav.data.dataset import load_grid
    from merlin.evaluate import DISTANCE_BINS, random_walk

    path = tmp_path / "long.h5"
    write_grid(path, make_grid(np.ones((12, 1), bool), views=1, size=8, seed=0, name="long"))
    grid, target, horizon, episodes = load_grid(path, depth=False), 1, 40, 1500
    starts = np.flatnonzero(grid.shortest_path[:, target] > 0)
    reached = (np.eye(grid.num_states)[starts] @ np.linalg.matrix_power(random_walk_chain(grid, target), horizon))
    reached, distance = reached[:, target], grid.shortest_path[starts, target]
    report = random_walk([path], episodes=episodes, seed=0, max_steps=horizon, targets=[[target]])
    pooled = report["overall"]["by_distance"]
    assert pooled == report["environments"][0]["by_distance"]  # one environment: pooled is its own
    assert [(b["low"], b["high"]) for b in pooled] == list(DISTANCE_BINS)
    assert sum(b["episodes"] for b in pooled) == episodes
    for b in pooled:  # starts are uniform, so a bin's share of the episodes is its share of the starts
        inside = (distance >= b["low"]) & (distance <= (b["high"] or np.inf))
        share = inside.mean()  # within 4 standard errors of a share of `episodes` draws
        assert abs(b["episodes"] / episodes - share) < 4 * np.sqrt(share * (1 - share) / episodes) + 1e-9, (b, share)
        if inside.any():
            expected = 100 * reached[inside].mean()
            assert abs(b["success_pct"] - expected) < 4 * 50 / np.sqrt(b["episodes"]), (b, expected)
        else:
            assert b["success_pct"] is None and b["spl"] is None
    near, far = pooled[0]["success_pct"], pooled[2]["success_pct"]
    assert near > far + 20, pooled  # the figure separates near targets from far ones
    assert "by start–target distance" in markdown_table(report)


def test_random_walk_reference_matches_the_markov_chain(corridor):
    from gridnav.data.dataset import load_grid
    from merlin.evaluate import random_walk

    grid, target, horizon = load_grid(corridor, depth=False), 13, 30
    # exact: the uniform policy is a Markov chain (a blocked move stays), the target absorbing
    n, chain = grid.num_states, random_walk_chain(grid, target)
    starts = np.flatnonzero(grid.shortest_path[:, target] > 0)
    occupancy = np.full(len(starts), 1.0 / len(starts)) @ np.eye(n)[starts]
    not_yet = []  # P(target not reached after k steps), k = 0 .. horizon
    for _ in range(horizon + 1):
        not_yet.append(1 - occupancy[target])
        occupancy = occupancy @ chain
    success, length = 100 * (1 - not_yet[horizon]), sum(not_yet[:horizon])
    # the episode length L: P(L > k) = not_yet[k] below the horizon, so E[L²] = Σ (2k + 1)·P(L > k)
    spread = np.sqrt(sum((2 * k + 1) * q for k, q in enumerate(not_yet[:horizon])) - length ** 2)
    episodes = 1200
    report = random_walk([corridor], episodes=episodes, seed=0, max_steps=horizon, targets=[[target]])
    assert report["model"] == "random" and report["overall"]["episodes"] == episodes
    p = success / 100  # within 4 standard errors of the exact figures
    assert abs(report["overall"]["success_pct"] - success) < 400 * np.sqrt(p * (1 - p) / episodes), (
        report["overall"], success)
    assert abs(report["overall"]["episode_length"] - length) < 4 * spread / np.sqrt(episodes), (
        report["overall"], length, spread)


def _exited(pid: int) -> bool:
    """Gone, or a zombie waiting for a parent that will not reap it."""
    try:
        with open(f"/proc/{pid}/stat") as stream:
            return stream.read().rsplit(")", 1)[1].split()[0] == "Z"
    except FileNotFoundError:
        return True


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs Linux /proc")
def test_workers_stop_when_the_main_process_is_killed(tmp_path, corridor):
    import signal
    import subprocess
    import sys
    import time

    run = tmp_path / "run"
    main_process = subprocess.Popen([sys.executable, "-m", "gridnav.cli", "train", "--data", str(corridor), "--out",
                                     str(run), "--steps", "100000000", "--workers", "2", "--envs-per-worker", "2",
                                     "--image-size", "40", "--log-every", "200", "--pretrain-samples", "0",
                                     "--no-progress"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while not (run / "metrics.csv").exists() or len((run / "metrics.csv").read_text().splitlines()) < 2:
            assert main_process.poll() is None and time.monotonic() < deadline, "training did not start"
            time.sleep(0.5)
        children = [int(pid) for pid in Path(f"/proc/{main_process.pid}/task/{main_process.pid}/children")
                    .read_text().split()]
        workers = [pid for pid in children if "spawn_main" in Path(f"/proc/{pid}/cmdline").read_text()]
        assert len(workers) == 2, children
        main_process.send_signal(signal.SIGKILL)  # no clean-up code runs in the main process
        main_process.wait()
        deadline = time.monotonic() + 30
        while not all(_exited(pid) for pid in workers) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert all(_exited(pid) for pid in workers), "workers outlived the killed main process"
    finally:
        main_process.kill()
        main_process.wait()


def _gradients(model, loss):
    model.zero_grad(set_to_none=False)
    loss.backward()
    return {name: p.grad.clone() if p.grad is not None else torch.zeros_like(p)  # none: not in the graph
            for name, p in model.named_parameters()}


@pytest.mark.parametrize("kind, reduction", [("paper", "sum"), ("cross_entropy", "sum"), ("paper", "mean")])
def test_the_trainers_own_loss_routes_gradients_as_the_paper_says(kind, reduction):
    """Through actor_critic_loss, the function both engines learn with: the room classifier's gradient is
    the RC loss's alone, the experts', attention's and heads' the RL loss's alone, the action
    predictor's (an option) its own loss's alone, and the extractor gets the sum of them."""
    from dataclasses import replace

    from merlin.learner import actor_critic_loss
    from merlin.models import Merlin, action_loss, room_loss

    torch.manual_seed(0)
    model = Merlin(n_experts=2, n_rooms=3, image_size=40, feature_dim=32, hidden=16, aux_actions=True)
    g = torch.Generator().manual_seed(1)
    current, target = torch.rand(6, 3, 40, 40, generator=g), torch.rand(6, 3, 40, 40, generator=g)
    actions, rooms = torch.tensor([0, 1, 2, 3, 0, 1]), torch.tensor([0, 1, 2, 0, 1, 2])
    returns = torch.randn(6, generator=g)
    optimal = torch.tensor([[1, 0, 0, 0], [0, 1, 1, 0], [0, 0, 0, 1], [1, 1, 1, 1], [0, 0, 1, 0], [1, 0, 0, 1]],
                           dtype=torch.bool)
    config = TrainConfig(room_loss=kind, room_weight=0.7, aux_actions=0.3, loss_reduction=reduction)
    scale = 1 / 6 if reduction == "mean" else 1.0
    batch = (current, target, actions, rooms, returns, optimal)
    full = _gradients(model, actor_critic_loss(model, config, *batch)[0])
    rl = _gradients(model, actor_critic_loss(model, replace(config, room_weight=0.0, aux_actions=0.0), *batch)[0])
    out = model(current, target)
    rc = _gradients(model, scale * 0.7 * room_loss(out["room_logits"], rooms, kind, reduce=False).sum())
    out = model(current, target)
    act = _gradients(model, scale * 0.3 * action_loss(out["action_logits"], optimal).sum())
    for name in full:
        if name.startswith("room_classifier"):
            own, others = rc, (rl, act)
        elif name.startswith("action_predictor"):
            own, others = act, (rl, rc)
        elif name.startswith(("experts", "expert_policy", "expert_value", "attention")):
            own, others = rl, (rc, act)
        else:  # the shared extractor and the norms: every loss
            torch.testing.assert_close(full[name], rl[name] + rc[name] + act[name], rtol=1e-4, atol=1e-6)
            continue
        torch.testing.assert_close(full[name], own[name])
        assert all(other[name].abs().sum() == 0 for other in others), name
    assert any(rc[n].abs().sum() > 0 for n in rc if n.startswith("extractor"))
    assert any(act[n].abs().sum() > 0 for n in act if n.startswith("extractor"))


def test_the_loss_mean_is_the_sum_over_the_batch_size():
    from dataclasses import replace

    from merlin.learner import actor_critic_loss

    torch.manual_seed(0)
    model = build_model(TrainConfig(image_size=40, feature_dim=32, hidden=16, aux_actions=0.0), 2)
    g = torch.Generator().manual_seed(2)
    batch = (torch.rand(5, 3, 40, 40, generator=g), torch.rand(5, 3, 40, 40, generator=g),
             torch.tensor([0, 1, 2, 3, 0]), torch.tensor([0, 1, 1, 0, 1]), torch.randn(5, generator=g))
    config = TrainConfig(aux_actions=0.0, imitation=0.0)
    total = actor_critic_loss(model, config, *batch)[0]
    mean = actor_critic_loss(model, replace(config, loss_reduction="mean"), *batch)[0]
    torch.testing.assert_close(mean, total / 5)


@pytest.mark.parametrize("model_name", ["merlin", "zhu2017"])
def test_encoding_each_target_once_gives_the_same_loss_and_gradients(model_name):
    """The engines pass each episode's target once with an index per sample: the loss and every
    gradient are those of the per-sample targets (up to float summation order); acting's
    forward (act_only) gives the full forward's policy and value."""
    from merlin.learner import actor_critic_loss

    torch.manual_seed(0)
    config = TrainConfig(model=model_name, image_size=40, feature_dim=32, hidden=16, zhu_width=16, aux_actions=0.5,
                         zhu_room_classifier=True)
    model = build_model(config, 3)
    g = torch.Generator().manual_seed(3)
    current, distinct = torch.rand(8, 3, 40, 40, generator=g), torch.rand(3, 3, 40, 40, generator=g)
    index = torch.tensor([0, 0, 1, 2, 1, 1, 2, 0])
    rest = (torch.tensor([0, 1, 2, 3, 0, 1, 2, 3]), torch.tensor([0, 1, 2, 0, 1, 2, 0, 1]), torch.randn(8, generator=g),
            torch.tensor([[1, 0, 0, 0], [0, 1, 1, 0]] * 4, dtype=torch.bool))
    loss, terms = actor_critic_loss(model, config, current, distinct[index], *rest)
    once, terms_once = actor_critic_loss(model, config, current, distinct, *rest, target_index=index)
    torch.testing.assert_close(once, loss)
    assert terms.keys() == terms_once.keys() and {"rc_loss", "action_loss"} <= terms.keys()
    for name in terms:
        torch.testing.assert_close(terms_once[name], terms[name])
    per_sample, grouped = _gradients(model, loss), _gradients(model, once)
    for name in per_sample:
        torch.testing.assert_close(grouped[name], per_sample[name], rtol=1e-4, atol=1e-6)
    assert any(per_sample[n].abs().sum() > 0 for n in per_sample if n.startswith("extractor"))
    with torch.no_grad():
        full, acting = model(current, distinct[index], env_index=rest[1]), model(current, distinct[index],
                                                                                 env_index=rest[1], act_only=True)
    assert "room_logits" in full and "action_logits" in full and not {"room_logits", "action_logits"} & acting.keys()
    for name in ("policy", "value"):
        torch.testing.assert_close(acting[name], full[name])


def test_the_rollouts_target_index_names_every_steps_own_target(corridor):
    """A3C's rollout and the synchronous learner's keep each episode's target once; indexed back
    per sample it is the target the episode had at that step, across episodes that end."""
    from gridnav.env import GridNavEnv, load_environments
    from merlin.a3c import Episodes, Rollout, collect
    from merlin.sync import Synchronous

    torch.manual_seed(0)
    config = small([corridor], max_steps=2, t_max=5, workers=1, envs_per_worker=3)
    environments = load_environments(config.data, config.image_size)
    slots = [GridNavEnv(environments=environments, max_steps=2) for _ in range(3)]
    episodes = Episodes(slots, [0], np.random.default_rng(0))
    rollout = Rollout(config.t_max, len(slots), (40, 40, 3))
    model = build_model(config, 1)
    seen = []
    step = GridNavEnv.step

    def recording(env, action):  # the target of each slot at each step, from the environment itself
        seen.append(env._target)
        return step(env, action)

    GridNavEnv.step = recording
    try:
        collect(model, episodes, rollout, environments, with_optimal=False)
    finally:
        GridNavEnv.step = step
    grid = environments[0]
    expected = np.stack([grid.views[s, 0] for s in seen]).reshape(rollout.currents.shape)
    np.testing.assert_array_equal(rollout.targets[rollout.target_index], expected)
    assert rollout.n_targets > len(slots)  # t_lm 2 < t_max 5: episodes ended and new targets came
    learner = Synchronous(config, environments, model, build_optimizer(config, model), 0, 0, torch.device("cpu"))
    goals, vec_step = [], learner.vec.step

    def vec_recording(actions):  # one environment: the goal is the state number in it
        goals.append(learner.vec._goal.clone())
        return vec_step(actions)

    learner.vec.step = vec_recording
    learner._collect()
    assert learner.n_targets > 3
    expected = grid.views[torch.stack(goals).numpy(), 0]
    np.testing.assert_array_equal(learner.targets[learner.target_index].numpy(), expected)


@pytest.mark.slow
def test_optimiser_updates_are_counted_beside_env_steps(tmp_path, corridor, monkeypatch):
    import merlin.trainer

    saved = []
    save = merlin.trainer._save_checkpoint
    monkeypatch.setattr(merlin.trainer, "_save_checkpoint", lambda run, model, optimizer, config, step, *rest:
                        saved.append(step) or save(run, model, optimizer, config, step, *rest))
    run = tmp_path / "run"
    config = small([corridor], steps=1200, model="zhu2017", workers=2, envs_per_worker=4, t_max=5, log_every=200,
                   checkpoint_every=500)
    summary = train(config, run, progress=False, echo=lambda *_: None)
    # a checkpoint at the first metrics row 500 steps after the last (not at every row), and at the end
    rows = [int(r.split(",")[0]) for r in (run / "metrics.csv").read_text().splitlines()[1:]]
    assert len(saved) >= 2 and saved[-1] == summary["steps"] and len(rows) > len(saved)
    assert all(b - a >= 500 for a, b in itertools.pairwise([0, *saved[:-1]])) and set(saved[:-1]) <= set(rows)
    # every update learns from one rollout of envs_per_worker x t_max steps
    assert summary["updates"] == summary["steps"] // (4 * 5)
    rows = (run / "metrics.csv").read_text().splitlines()
    assert rows[0].startswith("step,updates,")
    logged = [(int(r.split(",")[0]), int(r.split(",")[1])) for r in rows[1:]]
    # a row's count is read before its step: a worker counts its steps before its update
    assert all(u <= s // 20 for s, u in logged)
    assert summary["updates"] - config.workers <= logged[-1][1] <= summary["updates"]
    assert load_checkpoint(run)["updates"] == summary["updates"]


def test_learning_rate_schedules():
    from merlin.learner import learning_rate

    linear, constant = TrainConfig(steps=1000, lr=1e-3, lr_schedule="linear"), TrainConfig(steps=1000, lr=1e-3)
    assert constant.lr_schedule == "constant"  # the default: a convergence step independent of the budget
    assert [learning_rate(linear, s) for s in (0, 500, 1000, 1200)] == pytest.approx([1e-3, 5e-4, 0.0, 0.0])
    assert [learning_rate(constant, s) for s in (0, 500, 1200)] == [1e-3] * 3
    with pytest.raises(GridnavError, match="lr_schedule must be one of linear, constant"):
        TrainConfig(lr_schedule="cosine")


def test_bundled_configs_parse_the_defaults_are_the_recipe_with_pretraining_and_paper_is_one_file_away():
    """configs/random-targets.toml is the defaults without the imitation pretraining and term,
    configs/paper.toml the paper's method; tools/single_room.py's NOW names the difference."""
    root = Path(__file__).resolve().parents[1]
    defaults = TrainConfig()
    assert defaults.pretrain_samples == 1_000_000 and defaults.imitation == 1.0 and defaults.init_from is None

    def differing(config):
        return {f.name: getattr(defaults, f.name) for f in dataclasses.fields(TrainConfig)
                if getattr(config, f.name) != getattr(defaults, f.name)}

    recipe = config_from_dict(read_config_file(root / "configs" / "random-targets.toml"), "random-targets.toml")
    assert recipe.targets is None and recipe.max_steps == 200  # the paper's task
    assert recipe.pretrain_samples == 0 and recipe.imitation == 0  # what every random-target run in results/ used
    assert differing(recipe).keys() == {"pretrain_samples", "imitation"}, "the recipe is the defaults less those two"
    paper = config_from_dict(read_config_file(root / "configs" / "paper.toml"), "paper.toml")
    assert paper.algo == "a3c" and paper.shaping == 0 and paper.aux_actions == 0 and paper.imitation == 0
    assert paper.pretrain_samples == 0
    spec = importlib.util.spec_from_file_location("single_room", root / "tools" / "single_room.py")
    single_room = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(single_room)
    assert differing(paper) == single_room.NOW, "the defaults are the paper's method plus NOW's options"


def test_collect_refills_one_rollout_of_lockstep_episodes(corridor):
    """The rollout's buffers are allocated once and refilled for every update; every episode
    that ends is reported once and restarted in its slot."""
    from gridnav.env import GridNavEnv, load_environments, optimal_actions
    from merlin.a3c import Episodes, Rollout, collect

    torch.manual_seed(0)
    config = small([corridor], max_steps=3, t_max=4, aux_actions=1.0)
    environments = load_environments(config.data, config.image_size)
    slots = [GridNavEnv(environments=environments, max_steps=3) for _ in range(3)]
    episodes = Episodes(slots, [0], np.random.default_rng(0))
    rollout = Rollout(config.t_max, len(slots), (40, 40, 3))
    model = build_model(config, 1)
    buffers = [id(a) for a in vars(rollout).values() if isinstance(a, np.ndarray)]
    for _ in range(3):
        states = [i["state"] for i in episodes.infos]
        targets = [i["target"] for i in episodes.infos]
        finished = collect(model, episodes, rollout, environments, with_optimal=True)
        assert [id(a) for a in vars(rollout).values() if isinstance(a, np.ndarray)] == buffers
        np.testing.assert_array_equal(rollout.optimal[0], optimal_actions(environments[0], states, targets))
        ended = rollout.terminated | rollout.truncated
        assert len(finished) == ended.sum() and not (rollout.terminated & rollout.truncated).any()
        assert rollout.truncated.any()  # t_lm 3 < t_max 4: some episode ran out of time
        assert (rollout.truncated_value[~rollout.truncated] == 0).all()
        # each step's reward is the paper's: -p_stp, -p_cr more on a blocked move, r_ter or -p_ter at the end
        possible = {-0.01, -0.11, 9.99, 9.89, -1.01, -1.11}
        assert all(any(abs(r - p) < 1e-9 for p in possible) for r in rollout.rewards.flat)
        batch = rollout.batch(config.gamma)
        assert batch[0].shape == (12, 3, 40, 40) and batch[4].shape == (12,) and batch[5].shape == (12, 4)
        assert batch[1].shape == (rollout.n_targets, 3, 40, 40) and batch[6].shape == (12,)
    assert sum(episodes.counts) >= 3


@pytest.mark.slow
def test_one_worker_trains_deterministically(tmp_path, corridor):
    """With one worker nothing interleaves: the same seed gives the same weights, bit for bit
    (hogwild nondeterminism comes only from several workers updating at once)."""
    weights = []
    for name in ("a", "b"):
        config = small([corridor], steps=800, workers=1, envs_per_worker=4, aux_actions=0.5, shaping=0.1)
        train(config, tmp_path / name, progress=False, echo=lambda *_: None)
        weights.append(load_checkpoint(tmp_path / name)["model"])
    assert weights[0].keys() == weights[1].keys()
    assert all(torch.equal(weights[0][k], weights[1][k]) for k in weights[0])
    other = small([corridor], steps=800, workers=1, envs_per_worker=4, aux_actions=0.5, shaping=0.1, seed=1)
    train(other, tmp_path / "c", progress=False, echo=lambda *_: None)
    assert not all(torch.equal(weights[0][k], v) for k, v in load_checkpoint(tmp_path / "c")["model"].items())


@pytest.mark.slow
def test_frozen_evaluations_during_training_and_convergence_judged_on_them(tmp_path, corridor):
    """eval_every: snapshots of the weights evaluated on fresh episodes without learning, in
    RUN/evaluations.csv; converge_on evaluation: convergence is the first such evaluation with
    every environment at the threshold, and it stops the run there."""
    import csv

    with pytest.raises(GridnavError, match="set eval_every"):
        small([corridor], converge_on="evaluation").check()
    run = tmp_path / "run"
    config = small([corridor], steps=60000, targets=[[13]], eval_every=1500, eval_episodes=20,
                   converge_on="evaluation", stop_at_convergence=True, algo="a2c")  # the trainer's, either engine
    summary = train(config, run, progress=False, echo=lambda *_: None)
    rows = list(csv.DictReader((run / "evaluations.csv").read_text().splitlines()))
    assert rows and all(0 <= float(r["success_pct"]) <= 100 and r["env_name"] == "corridor" for r in rows)
    steps = sorted({int(r["step"]) for r in rows})
    assert [s // 1500 for s in steps] == list(range(1, len(steps) + 1))  # one at each multiple of eval_every
    converged = summary["converged"]
    assert converged is not None and converged["on"] == "frozen evaluation", summary
    at = [r for r in rows if int(r["step"]) == converged["step"]]
    assert at and float(at[0]["success_pct"]) >= 99  # judged on the evaluation, not the training episodes
    assert all(float(r["success_pct"]) < 99 for r in rows if int(r["step"]) < converged["step"])
    assert summary["last_evaluation"]["step"] == converged["step"] and summary["steps"] < 60000


def test_a_frozen_evaluation_leaves_the_learners_random_stream_alone(tmp_path, corridor):
    """The synchronous learner samples its actions in the process that evaluates: an evaluation's
    own seed must not reseed it (each evaluation would restart the learner's draws)."""
    from gridnav.env import load_environments
    from merlin.models import build_model
    from merlin.trainer import _frozen_evaluation

    config = small([corridor], targets=[[13]], eval_episodes=4)
    environments = load_environments(config.data, image_size=config.image_size, targets=config.targets)
    model = build_model(config, 1)
    torch.manual_seed(123)
    expected = torch.rand(3)
    torch.manual_seed(123)
    report = _frozen_evaluation(tmp_path, model, config, environments, 100, 2, 1.0, None, None)
    assert report["step"] == 100 and (tmp_path / "evaluations.csv").is_file()
    assert torch.equal(torch.rand(3), expected)


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["a3c", "a2c"])
def test_a_finishing_phase_trains_on_at_a_lower_learning_rate_after_convergence(tmp_path, corridor, algo):
    """finish_steps: at convergence the learning rate drops to lr x finish_lr_factor (every A3C
    worker's, through a shared value), and stop_at_convergence stops finish_steps later; a
    converged run resumed with it goes on finishing (the results' probe of the random-target run)."""
    import csv

    run = tmp_path / "run"
    config = small([corridor], algo=algo, steps=80000, targets=[[13]], stop_at_convergence=True, log_every=1000)
    if algo == "a2c":  # the resume (the trainer's, whichever engine: run with the in-process one for the time)
        first = train(config, run, progress=False, echo=lambda *_: None)
        converged = first["converged"]
        assert converged is not None and first["finish"] is None, first
        finished = train(dataclasses.replace(config, finish_steps=4000), run, resume=True, progress=False,
                         echo=lambda *_: None)
        assert finished["converged"]["step"] == converged["step"] and finished["steps"] >= converged["step"] + 4000
        assert finished["finish"] == {"from_step": converged["step"], "steps": 4000, "lr_factor": 0.1, "done": True}
        rows = [r for r in csv.DictReader((run / "metrics.csv").read_text().splitlines())
                if int(r["step"]) > first["steps"] + 2000 and r["lr"] not in ("", "nan")]
        assert rows and all(float(r["lr"]) == pytest.approx(0.1 * config.lr) for r in rows)
    if algo == "a3c":  # live, in one run, every worker's rate through the shared value: past convergence, then stop
        live = train(dataclasses.replace(config, finish_steps=4000, seed=1), tmp_path / "live", progress=False,
                     echo=lambda *_: None)
        assert live["converged"] and live["finish"]["done"] and live["steps"] >= live["converged"]["step"] + 4000
        # the rows a whole loss report after the convergence step (a row without a report has no lr)
        after = [r for r in csv.DictReader((tmp_path / "live" / "metrics.csv").read_text().splitlines())
                 if int(r["step"]) > live["converged"]["step"] + 1500 and r["lr"] not in ("", "nan")]
        assert after and all(float(r["lr"]) == pytest.approx(0.1 * config.lr) for r in after)


def test_a_runs_relative_data_paths_are_found_from_another_folder(tmp_path, monkeypatch):
    from merlin.evaluate import locate_data

    project = tmp_path / "project"
    (project / "data").mkdir(parents=True)
    (project / "data" / "room.h5").write_bytes(b"")
    run = project / "results" / "runs" / "merlin_seed0"
    run.mkdir(parents=True)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    assert locate_data(["data/room.h5", "data/gone.h5"], run) == [str(project / "data" / "room.h5"), "data/gone.h5"]
    monkeypatch.chdir(project)  # from where it was trained, the stored path is kept as it is
    assert locate_data(["data/room.h5"], run) == ["data/room.h5"]


#: the synchronous learners' options beyond the shared ones, and their updates per rollout
SYNCHRONOUS = {
    "a2c": ({}, 1),  # one update per rollout of 2 x 4 episodes
    "ppo": ({"workers": 1, "envs_per_worker": 8, "t_max": 8, "ppo_epochs": 2, "ppo_minibatches": 2,  # 2 x 2 updates
             "optimizer": "adam", "lr": 1e-3, "loss_reduction": "mean", "grad_clip": 0.5}, 2 * 2),
}


@pytest.mark.slow
@pytest.mark.parametrize("algo", sorted(SYNCHRONOUS))
def test_the_synchronous_learners_learn_the_tiny_grid_and_resume(tmp_path, corridor, algo):
    """--algo a2c and ppo: one process, the episodes as tensors; each learns the corridor's fixed
    target (judged on frozen evaluations) with its own number of updates a rollout, and resumes
    with the step column growing."""
    options, per_rollout = SYNCHRONOUS[algo]
    run = tmp_path / "run"
    config = small([corridor], algo=algo, steps=40000, targets=[[13]], stop_at_convergence=True, eval_every=2000,
                   eval_episodes=50, converge_on="evaluation", log_every=1000, **options)
    summary = train(config, run, progress=False, echo=lambda *_: None)
    assert summary["algo"] == algo and summary["device"] == "cpu" and summary["world_size"] == 1
    assert summary["converged"] is not None, summary
    rollout = config.workers * config.envs_per_worker * config.t_max
    assert summary["updates"] == summary["steps"] // rollout * per_rollout
    report = evaluate(run, episodes=200, seed=1)
    assert report["overall"]["success_pct"] >= 80.0, report
    # resumed with a larger budget: the step column keeps growing, the updates go on from the checkpoint
    longer = dataclasses.replace(config, steps=summary["steps"] + 2000, stop_at_convergence=False)
    more = train(longer, run, resume=True, progress=False, echo=lambda *_: None)
    assert more["steps"] >= summary["steps"] + 2000 and more["updates"] > summary["updates"]
    steps = [int(line.split(",")[0]) for line in (run / "metrics.csv").read_text().splitlines()[1:]]
    assert steps == sorted(steps)


def test_gae_with_lambda_one_is_the_n_step_return_and_with_zero_the_td_error():
    """gae(): λ = 1 gives the n-step returns' advantages (R − V), λ = 0 the one-step TD error,
    each cut where an episode terminated (no bootstrap) or was truncated (V(s_end))."""
    from merlin.learner import gae

    g = torch.Generator().manual_seed(4)
    rewards, values = torch.randn(6, 3, generator=g, dtype=torch.float64), torch.randn(6, 3, generator=g,
                                                                                      dtype=torch.float64)
    terminated = torch.zeros(6, 3, dtype=torch.bool)
    truncated = torch.zeros(6, 3, dtype=torch.bool)
    terminated[1, 0], terminated[4, 2], truncated[3, 1], truncated[2, 2] = True, True, True, True
    truncated_value = torch.where(truncated, torch.randn(6, 3, generator=g, dtype=torch.float64), 0.0)
    bootstrap = torch.randn(3, generator=g, dtype=torch.float64)
    one = gae(rewards, values, terminated, truncated, truncated_value, bootstrap, 0.9, 1.0)
    returns = n_step_returns(rewards, terminated, truncated, bootstrap, truncated_value, 0.9)
    torch.testing.assert_close(one + values, returns)
    zero = gae(rewards, values, terminated, truncated, truncated_value, bootstrap, 0.9, 0.0)
    nxt = torch.cat([values[1:], bootstrap[None]])
    after = torch.where(terminated, 0.0, torch.where(truncated, truncated_value, nxt))
    torch.testing.assert_close(zero, rewards + 0.9 * after - values)
    # by hand, one column: λ = 0.5, γ = 0.9, terminated at step 1
    half = gae(rewards, values, terminated, truncated, truncated_value, bootstrap, 0.9, 0.5)
    d = rewards[:, 0] + 0.9 * after[:, 0] - values[:, 0]
    assert half[1, 0] == pytest.approx(float(d[1])) and half[0, 0] == pytest.approx(float(d[0] + 0.45 * d[1]))


def test_the_ppo_loss_against_a_hand_computation():
    """ppo_loss on a tiny batch: the clipped surrogate, the value and entropy terms by hand,
    the room classifier's and action predictor's terms as actor_critic_loss's."""
    from dataclasses import replace

    from merlin.learner import actor_critic_loss, ppo_loss
    from merlin.models import action_loss, room_loss

    torch.manual_seed(0)
    config = TrainConfig(algo="ppo", image_size=40, feature_dim=32, hidden=16, aux_actions=0.5, imitation=0.0,
                         ppo_clip=0.2, loss_reduction="mean", entropy=0.01, value_weight=0.5, room_weight=0.7)
    model = build_model(config, 2)
    g = torch.Generator().manual_seed(5)
    current, target = torch.rand(4, 3, 40, 40, generator=g), torch.rand(4, 3, 40, 40, generator=g)
    actions, rooms = torch.tensor([0, 1, 2, 3]), torch.tensor([0, 1, 1, 0])
    optimal = torch.tensor([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 1], [1, 1, 0, 0]], dtype=torch.bool)
    returns, advantages = torch.tensor([1.0, -0.5, 2.0, 0.3]), torch.tensor([1.0, -1.0, 0.5, -2.0])
    with torch.no_grad():
        out = model(current, target)
    p = out["policy"].gather(1, actions[:, None]).squeeze(1)
    # old probabilities chosen so that the ratios are 1.5 (clipped for A > 0), 0.5 (clipped for A < 0), 1.1, 0.9
    ratios = torch.tensor([1.5, 0.5, 1.1, 0.9])
    old = (p / ratios).log()
    loss, terms = ppo_loss(model, config, current, target, actions, rooms, returns, advantages, old, optimal)
    surrogate = torch.tensor([-min(1.5 * 1.0, 1.2 * 1.0), -min(0.5 * -1.0, 0.8 * -1.0), -1.1 * 0.5, -0.9 * -2.0])
    torch.testing.assert_close(terms["policy_loss"], surrogate, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(terms["value_loss"], 0.5 * (returns - out["value"]) ** 2)
    entropy = -(out["policy"] * out["policy"].log()).sum(1)
    rc = room_loss(out["room_logits"], rooms, "paper", reduce=False)
    act = action_loss(out["action_logits"], optimal)
    expected = (surrogate + 0.5 * terms["value_loss"] - 0.01 * entropy + 0.7 * rc + 0.5 * act).mean()
    torch.testing.assert_close(loss, expected, rtol=1e-4, atol=1e-5)
    # the auxiliary terms are actor_critic_loss's own
    _, a2c_terms = actor_critic_loss(model, replace(config, algo="a2c"), current, target, actions, rooms, returns,
                                     optimal)
    for name in ("rc_loss", "rc_correct", "action_loss"):
        torch.testing.assert_close(terms[name], a2c_terms[name])
    # the first two samples are clipped (ratio 1.5 with A > 0, 0.5 with A < 0): no policy gradient from them
    model.zero_grad()
    only_clipped = ppo_loss(model, replace(config, value_weight=0.0, entropy=0.0, room_weight=0.0, aux_actions=0.0),
                            current[:2], target[:2], actions[:2], rooms[:2], returns[:2], advantages[:2], old[:2],
                            optimal[:2])[0]
    only_clipped.backward()
    assert all(p.grad is None or p.grad.abs().sum() == 0 for p in model.parameters())


def test_the_imitation_term_is_minus_the_log_of_the_policys_next_best_probability():
    """imitation: + w·(−log Σ_{a optimal} π(a)) per sample, on either learner's loss; it moves the
    policy (experts, attention) and never the room classifier."""
    from dataclasses import replace

    from merlin.learner import actor_critic_loss

    torch.manual_seed(0)
    config = TrainConfig(image_size=40, feature_dim=32, hidden=16, imitation=0.0)  # the base: without the term
    model = build_model(config, 2)
    g = torch.Generator().manual_seed(6)
    current, target = torch.rand(3, 3, 40, 40, generator=g), torch.rand(3, 3, 40, 40, generator=g)
    rest = (torch.tensor([0, 1, 2]), torch.tensor([0, 1, 1]), torch.randn(3, generator=g),
            torch.tensor([[1, 0, 0, 0], [0, 1, 1, 0], [0, 0, 0, 1]], dtype=torch.bool))
    base, _ = actor_critic_loss(model, config, current, target, *rest)
    loss, terms = actor_critic_loss(model, replace(config, imitation=0.5), current, target, *rest)
    with torch.no_grad():
        policy = model(current, target)["policy"]
    by_hand = -(policy * rest[3]).sum(1).log()
    torch.testing.assert_close(terms["imitation_loss"], by_hand, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(loss - base, 0.5 * by_hand.sum(), rtol=1e-4, atol=1e-5)
    _gradients(model, loss)  # every parameter gets a gradient buffer
    terms = actor_critic_loss(model, replace(config, imitation=0.5), current, target, *rest)[1]
    grads = _gradients(model, 0.5 * terms["imitation_loss"].sum())
    assert all(grads[n].abs().sum() == 0 for n in grads if n.startswith("room_classifier"))
    assert any(grads[n].abs().sum() > 0 for n in grads if n.startswith("expert_policy"))


def test_ppo_needs_equal_minibatches(corridor):
    with pytest.raises(GridnavError, match="ppo_minibatches 3 does not divide"):
        small([corridor], algo="ppo", t_max=5, workers=1, envs_per_worker=4, ppo_minibatches=3).check()


def test_a3c_refuses_a_gpu_and_a2c_names_a_missing_one(tmp_path, corridor):
    with pytest.raises(GridnavError, match="A3C's hogwild worker processes"):
        train(small([corridor], steps=100), tmp_path / "a", progress=False, echo=lambda *_: None, device="cuda")
    if not torch.cuda.is_available():
        with pytest.raises(GridnavError, match="no CUDA device"):
            train(small([corridor], algo="a2c", steps=100), tmp_path / "b", progress=False, echo=lambda *_: None,
                  device="cuda")
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


@pytest.mark.slow  # trains twice
def test_a_resumed_run_evaluates_on_the_same_multiples_of_eval_every(tmp_path, corridor):
    """Frozen evaluations fall at the multiples of eval_every whether or not the run was resumed
    (a run resumed off that grid, e.g. after stopping at convergence, would otherwise evaluate at
    steps no other run shares): runs are compared at equal env steps."""
    import csv

    run = tmp_path / "run"
    config = small([corridor], steps=2500, targets=[[13]], eval_every=1000, eval_episodes=4, workers=1,
                   log_every=250, checkpoint_every=250, algo="a2c")  # the trainer's schedule, either engine
    train(config, run, progress=False, echo=lambda *_: None)
    stopped = load_checkpoint(run)["step"]
    assert stopped % 1000 > 0  # resumed off the grid
    train(dataclasses.replace(config, steps=5000), run, resume=True, progress=False, echo=lambda *_: None)
    steps = sorted({int(r["step"]) for r in csv.DictReader((run / "evaluations.csv").read_text().splitlines())})
    assert [s // 1000 for s in steps] == list(range(1, len(steps) + 1)) and steps[-1] >= 4000, steps
    assert all(s % 1000 < 200 for s in steps), steps  # at the first report past each multiple (20 steps a rollout)


def test_the_distance_curriculum_grows_from_one_action_to_the_whole_room(tmp_path):
    """curriculum_steps: the limits by hand; both engines' episodes start within them; the
    training episodes count for convergence only once it is over."""
    from gridnav.env import GridNavEnv, load_environments
    from merlin.a3c import Episodes
    from merlin.learner import curriculum_limits, farthest_distances
    from merlin.sync import Synchronous
    from merlin.trainer import _Tracker

    config = TrainConfig(curriculum_steps=1000)
    assert curriculum_limits(config, 0, [20, 7]) == [1, 1]
    assert curriculum_limits(config, 500, [20, 7]) == [10, 4]  # ceil(0.5 * 7)
    assert curriculum_limits(config, 999, [20, 7]) == [20, 7]
    assert curriculum_limits(config, 1000, [20, 7]) is None and curriculum_limits(TrainConfig(), 0, [20]) is None
    path = tmp_path / "room.h5"
    write_grid(path, make_grid(views=1, size=40, seed=0, name="room"))
    environments = load_environments([path], image_size=40)
    farthest = farthest_distances(environments)
    assert farthest == [int(environments[0].shortest_path.max())] and farthest[0] > 3
    slots = [GridNavEnv(environments=environments, max_steps=5) for _ in range(64)]
    episodes = Episodes(slots, [0], np.random.default_rng(0), limits=lambda: [2])
    assert {i["shortest_path"] for i in episodes.infos} == {1, 2}
    small_run = dict(workers=1, envs_per_worker=64, image_size=40, feature_dim=16, hidden=16)
    config = TrainConfig(data=[str(path)], curriculum_steps=1000, algo="a2c", **small_run)
    model = build_model(config, 1)
    learner = Synchronous(config, environments, model, build_optimizer(config, model), 0, 0, torch.device("cpu"))
    assert learner.vec.max_distance == [1] and set(learner.info["shortest_path"].tolist()) == {1}
    resumed = Synchronous(config, environments, model, build_optimizer(config, model), 500, 0, torch.device("cpu"))
    assert resumed.vec.max_distance == curriculum_limits(config, 500, farthest)
    tracker = _Tracker(["room"], window=3, threshold=0.5, from_step=1000)
    for step in (10, 20, 30, 1000, 1010):
        tracker.episode(0, {"success": 1, "length": 1, "step": step})
    assert tracker.converged is None  # 3 successes in the window, but 2 after the curriculum
    tracker.episode(0, {"success": 1, "length": 1, "step": 1020})
    assert tracker.converged["step"] == 1020
    restored = _Tracker(["room"], window=3, threshold=0.5, history=tracker.history(), from_step=1000)
    assert restored.counted == [3]


def test_the_gate_options_give_expert_i_to_room_i_as_they_say(tmp_path):
    """gate rc: the weights are RC's posterior, and the RL loss still never reaches RC (nor the
    unused attention); gate supervised: its loss is -log W[room], by hand, and reaches the
    attention and the extractor only; both need one expert per room."""
    from dataclasses import replace

    from merlin.learner import actor_critic_loss
    from merlin.models import Merlin

    g = torch.Generator().manual_seed(1)
    current, target = torch.rand(6, 3, 40, 40, generator=g), torch.rand(6, 3, 40, 40, generator=g)
    actions, rooms = torch.tensor([0, 1, 2, 3, 0, 1]), torch.tensor([0, 1, 2, 0, 1, 2])
    returns = torch.randn(6, generator=g)
    batch = (current, target, actions, rooms, returns)
    torch.manual_seed(0)
    model = Merlin(n_experts=3, n_rooms=3, image_size=40, feature_dim=32, hidden=16, gate="rc")
    out = model(current, target)
    torch.testing.assert_close(out["weights"], torch.softmax(out["room_logits"], -1))
    assert torch.equal(model(current, target, act_only=True)["weights"], out["weights"])
    config = TrainConfig(room_weight=0.0, aux_actions=0.0, imitation=0.0, gate="rc")
    rl = _gradients(model, actor_critic_loss(model, config, *batch)[0])
    assert all(rl[n].abs().sum() == 0 for n in rl if n.startswith(("room_classifier", "attention")))
    assert any(rl[n].abs().sum() > 0 for n in rl if n.startswith("experts"))
    torch.manual_seed(0)
    model = Merlin(n_experts=3, n_rooms=3, image_size=40, feature_dim=32, hidden=16, gate="supervised")
    config = TrainConfig(room_weight=0.0, aux_actions=0.0, imitation=0.0, gate="supervised", gate_weight=0.5)
    loss, terms = actor_critic_loss(model, config, *batch)
    weights = model(current, target)["weights"]
    torch.testing.assert_close(terms["gate_loss"], -weights.log()[torch.arange(6), rooms], rtol=1e-5, atol=1e-6)
    without, _ = actor_critic_loss(model, replace(config, gate_weight=0.0), *batch)
    torch.testing.assert_close(loss - without, 0.5 * terms["gate_loss"].sum(), rtol=1e-4, atol=1e-5)
    out = model(current, target)
    gate = _gradients(model, -out["gate_log_weights"][torch.arange(6), rooms].sum())
    assert all(gate[n].abs().sum() == 0 for n in gate if n.startswith(("experts", "expert_", "room_classifier")))
    assert any(gate[n].abs().sum() > 0 for n in gate if n.startswith("attention"))
    assert any(gate[n].abs().sum() > 0 for n in gate if n.startswith("extractor"))
    with pytest.raises(ValueError, match="one expert per room"):
        Merlin(n_experts=2, n_rooms=3, image_size=40, feature_dim=32, hidden=16, gate="rc")
    two = [str(tmp_path / "a.h5"), str(tmp_path / "b.h5")]
    for path in two:
        write_grid(path, make_grid(views=1, size=40))
    for bad in (dict(gate="rc", experts=1), dict(gate="supervised", model="zhu2017")):
        with pytest.raises(GridnavError, match="one expert per environment"):
            TrainConfig(data=two, **bad).check()
    TrainConfig(data=two, gate="rc", experts=2).check()


def test_the_pretraining_options_reach_the_pretraining_and_its_record(tmp_path, two_corridors):
    """pretrain_rooms, pretrain_schedule and pretrain_share are the trainer's options (config
    file and CLI) and pretrain.json says which the run used."""
    run = tmp_path / "run"
    config = small(two_corridors, algo="a2c", workers=1, envs_per_worker=2, steps=4, pretrain_samples=512,
                   pretrain_rooms="pairs", pretrain_schedule="cosine", pretrain_share=4)
    summary = train(config, run, progress=False, echo=lambda *_: None)
    assert summary["pretrain"]["rooms"] == "pairs" and summary["pretrain"]["schedule"] == "cosine"
    assert summary["pretrain"]["share"] == 4 and 2 <= summary["pretrain"]["updates"] <= 3  # a batch may fall short
    for bad in ({"pretrain_rooms": "kitchen"}, {"pretrain_schedule": "linear"}, {"pretrain_share": 0}):
        with pytest.raises(GridnavError, match=next(iter(bad))):
            dataclasses.replace(config, **bad)


def test_steps_0_is_the_pretraining_alone_and_init_from_starts_a_run_from_its_weights(tmp_path, two_corridors):
    """--steps 0 with pretrain_samples: a run of the imitation pretraining alone (checkpoint at
    step 0, its summary, evaluable); init_from: a new run whose first weights are that run's,
    its optimiser, steps and history fresh, recorded in init_from.json and the summary, kept
    when the run is resumed."""
    from merlin.trainer import _Start

    source = tmp_path / "pretrained"
    config = small(two_corridors, algo="a2c", workers=1, envs_per_worker=2, steps=0, pretrain_samples=1024)
    lines = []
    summary = train(config, source, progress=False, echo=lines.append)
    assert summary["steps"] == 0 and summary["updates"] == 0 and summary["pretrain"]["updates"] == 4
    assert summary["training_seconds"] == summary["pretrain"]["seconds"] > 0 and summary["init_from"] is None
    assert load_checkpoint(source)["step"] == 0 and not (source / "metrics.csv").exists()
    assert "imitation pretraining alone" in lines[-1]
    assert evaluate(source, episodes=8, seed=1)["overall"]["episodes"] == 8
    with pytest.raises(GridnavError, match="already has 0 of its 0 steps"):
        train(config, source, resume=True, progress=False, echo=lambda *_: None)
    weights = load_checkpoint(source)["model"]

    started = dataclasses.replace(config, steps=8, pretrain_samples=0, init_from=str(source), seed=3)
    first = _Start(started, tmp_path / "unused", None, "cpu").model.state_dict()
    assert all(torch.equal(first[k], weights[k]) for k in weights)
    fresh = _Start(dataclasses.replace(started, init_from=None), tmp_path / "unused", None, "cpu").model.state_dict()
    assert not all(torch.equal(fresh[k], weights[k]) for k in weights)
    run = tmp_path / "run"
    done = train(started, run, progress=False, echo=lambda *_: None)
    assert done["steps"] >= 8 and done["pretrain"] is None
    assert done["init_from"] == {"path": str(source), "step": 0, "training_seconds": summary["training_seconds"]}
    assert json.loads((run / "init_from.json").read_text()) == done["init_from"]
    more = train(dataclasses.replace(started, steps=16), run, resume=True, progress=False, echo=lambda *_: None)
    assert more["init_from"] == done["init_from"] and more["steps"] >= 16
    as_file = dataclasses.replace(started, init_from=str(source / "checkpoint.pt"))  # the file names it too
    loaded = _Start(as_file, tmp_path / "unused", None, "cpu").model.state_dict()
    assert all(torch.equal(loaded[k], weights[k]) for k in weights)


def test_an_evaluation_gives_the_caller_back_its_thread_count(two_corridors):
    """evaluate_policy runs on one thread and restores the caller's count (it had left a
    training process on one thread: the pretraining after it ran at about half its pairs/s)."""
    from merlin.evaluate import evaluate_policy

    config = small(two_corridors)
    model = build_model(config, 2)
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        evaluate_policy(model, config.data, image_size=40, max_steps=4, episodes=2)
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(threads)


def test_init_from_and_steps_0_refuse_what_cannot_work(tmp_path, two_corridors, corridor):
    """Weights of another shape or another number of environments, a missing source, --steps 0
    without pretraining: one line each, from the command line without a traceback, and no run
    folder left behind."""
    source = tmp_path / "pretrained"
    train(small(two_corridors, algo="a2c", workers=1, envs_per_worker=2, steps=0, pretrain_samples=256), source,
          progress=False, echo=lambda *_: None)
    for files, bad, named in ((two_corridors, dict(hidden=32), "hidden"),
                              ([corridor], {}, "number of environments")):
        config = small(files, algo="a2c", workers=1, envs_per_worker=2, steps=8, init_from=str(source), **bad)
        with pytest.raises(GridnavError, match=f"checkpoint.pt: --init-from needs weights of the same shape.*{named}"):
            train(config, tmp_path / "refused", progress=False, echo=lambda *_: None)
        assert not (tmp_path / "refused").exists()
    with pytest.raises(GridnavError, match="no such run folder or checkpoint"):
        small(two_corridors, init_from=str(tmp_path / "nowhere")).check()
    result = CliRunner().invoke(main, ["train", "--data", *map(str, two_corridors), "--out", str(tmp_path / "r"),
                                       "--steps", "0", "--pretrain-samples", "0", "--no-progress"])
    assert result.exit_code != 0 and "steps 0 trains nothing" in result.output, result.output
    assert "Traceback" not in result.output and not (tmp_path / "r").exists()
    options = tmp_path / "small.json"  # the source's model options, which the command line does not have
    options.write_text(json.dumps({"image_size": 40, "feature_dim": 64, "hidden": 64, "shaping": 0.0,
                                   "aux_actions": 0.0, "max_steps": 30}))
    relative = Path(os.path.relpath(source))
    result = CliRunner().invoke(main, ["train", "--config", str(options), "--data", *map(str, two_corridors), "--out",
                                       str(tmp_path / "r"), "--init-from", str(relative), "--steps", "8"])
    assert result.exit_code != 0 and "would pretrain them again" in result.output, result.output  # the default
    assert "--pretrain-samples 0" in result.output and not (tmp_path / "r").exists()
    options.write_text(json.dumps(json.loads(options.read_text()) | {"pretrain_samples": 0}))
    result = CliRunner().invoke(main, ["train", "--config", str(options), "--data", *map(str, two_corridors), "--out",
                                       str(tmp_path / "r"), "--init-from", str(relative), "--steps", "8", "--algo",
                                       "a2c", "--workers", "1", "--envs-per-worker", "2", "--no-progress"])
    assert result.exit_code == 0, result.output
    assert json.loads((tmp_path / "r" / "config.json").read_text())["init_from"] == str(source.resolve())
    result = CliRunner().invoke(main, ["train", "--resume", str(tmp_path / "r"), "--init-from", str(tmp_path / "r"),
                                       "--steps", "16", "--no-progress"])
    assert result.exit_code != 0 and "a resumed run goes on from its own checkpoint" in result.output, result.output


@pytest.mark.slow
def test_imitation_pretraining_teaches_the_policy_before_any_env_step_and_is_not_repeated(tmp_path, two_corridors):
    """pretrain_samples: the policy learns the shortest paths' next actions before the first
    env step (a run of 16 env steps then finds its targets), its seconds count in the run's
    training time, it is recorded and checkpointed, and a resumed run does not do it again."""
    run = tmp_path / "run"
    config = small(two_corridors, algo="a2c", workers=1, envs_per_worker=4, steps=16, pretrain_samples=80_000,
                   lr=1e-9)  # the RL steps change nothing that matters
    lines = []
    summary = train(config, run, progress=False, echo=lines.append)
    assert summary["pretrain"]["samples"] >= 80_000 and summary["pretrain"]["updates"] == -(-80_000 // 256)
    assert json.loads((run / "pretrain.json").read_text()) == summary["pretrain"]
    assert summary["training_seconds"] >= summary["pretrain"]["seconds"] > 0
    assert any(line.startswith("pretraining: ") for line in lines)
    pretrained = evaluate(run, episodes=100, seed=1)
    assert pretrained["overall"]["success_pct"] >= 95, markdown_table(pretrained)  # 100 when written
    untrained = tmp_path / "untrained"
    train(dataclasses.replace(config, pretrain_samples=0), untrained, progress=False, echo=lambda *_: None)
    assert evaluate(untrained, episodes=100, seed=1)["overall"]["success_pct"] < 80  # 56 when written
    lines.clear()
    more = train(dataclasses.replace(config, steps=32), run, resume=True, progress=False, echo=lines.append)
    assert not any(line.startswith("pretraining: ") for line in lines) and more["pretrain"] == summary["pretrain"]
    assert more["training_seconds"] >= summary["training_seconds"]

"""Data-parallel training with torch.distributed (gloo on the loopback interface, 2 CPU processes)."""

import json
import os
import socket
import subprocess
import sys

import numpy as np
import pytest
import torch
from conftest import make_grid

from gridnav.data.dataset import write_grid
from merlin.config import TrainConfig
from merlin.learner import actor_critic_loss, ppo_loss
from merlin.models import build_model


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _config(reduction: str) -> TrainConfig:
    """"sum", "mean": A2C's loss so reduced; "ppo": PPO's minibatch loss (a mean)."""
    ppo = reduction == "ppo"
    return TrainConfig(data=["x.h5", "y.h5"], image_size=40, feature_dim=32, hidden=16, aux_actions=0.5,
                       loss_reduction="mean" if ppo else reduction, algo="ppo" if ppo else "a2c")


def _batch(n: int = 12):
    g = torch.Generator().manual_seed(1)
    return (torch.rand(n, 3, 40, 40, generator=g), torch.rand(n, 3, 40, 40, generator=g),
            torch.randint(0, 4, (n,), generator=g), torch.randint(0, 2, (n,), generator=g),
            torch.randn(n, generator=g), torch.rand(n, 4, generator=g) > 0.5)


def _ppo_loss(model, config, batch, size=1):
    """PPO's minibatch loss on ``batch``, its advantages normalised over every rank's samples."""
    from merlin.sync import normalise_advantages

    current, target, actions, rooms, returns, optimal = batch
    advantages = normalise_advantages(returns.sin(), size)  # any advantages; the same on both sides
    old = torch.full((len(actions),), -1.3)
    return ppo_loss(model, config, current, target, actions, rooms, returns, advantages, old, optimal)


def _rank(rank, size, port, reduction, out):
    import torch.distributed as dist

    from merlin.sync import all_reduce_gradients

    dist.init_process_group("gloo", init_method=f"tcp://127.0.0.1:{port}", rank=rank, world_size=size)
    torch.manual_seed(0)
    config = _config(reduction)
    model = build_model(config, 2)
    half = len(_batch()[0]) // size
    mine = [part[rank * half:(rank + 1) * half] for part in _batch()]
    if config.algo == "ppo":
        loss, _ = _ppo_loss(model, config, mine, size)
    else:
        loss, _ = actor_critic_loss(model, config, *mine)
    loss.backward()
    all_reduce_gradients(model, config.loss_reduction, size)
    if rank == 0:
        torch.save({name: p.grad for name, p in model.named_parameters() if p.grad is not None}, out)
    dist.destroy_process_group()


@pytest.mark.slow  # spawns two torch.distributed ranks
@pytest.mark.parametrize("reduction", ["sum", "mean", "ppo"])
def test_the_applied_gradient_is_the_single_process_gradient_on_the_union_of_the_batches(tmp_path, reduction):
    out = tmp_path / "grads.pt"
    torch.multiprocessing.start_processes(_rank, args=(2, free_port(), reduction, str(out)), nprocs=2,
                                          start_method="spawn")
    torch.manual_seed(0)
    config = _config(reduction)
    model = build_model(config, 2)
    if reduction == "ppo":
        loss, _ = _ppo_loss(model, config, _batch())
    else:
        loss, _ = actor_critic_loss(model, config, *_batch())
    loss.backward()
    reduced = torch.load(out)
    assert len(reduced) > 10
    for name, p in model.named_parameters():
        if p.grad is not None:
            torch.testing.assert_close(reduced[name], p.grad, rtol=1e-4, atol=1e-6, msg=name)


def _torchrun(*args, cwd):
    env = dict(os.environ, OMP_NUM_THREADS="1")
    return subprocess.run([sys.executable, "-m", "torch.distributed.run", "--nproc-per-node", "2", "--master-port",
                           str(free_port()), "-m", "gridnav", *map(str, args)], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


@pytest.mark.slow
def test_torchrun_trains_on_two_processes_writes_once_and_resumes(tmp_path):
    path = tmp_path / "room.h5"
    write_grid(path, make_grid(np.ones((3, 2), bool), views=1, size=40, name="room"))
    common = ["--data", path, "--algo", "a2c", "--image-size", "40", "--envs-per-worker", "2", "--log-every", "400",
              "--pretrain-samples", "0", "--no-progress"]
    done = _torchrun("train", *common, "--steps", "800", "--out", tmp_path / "run", cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["world_size"] == 2 and summary["algo"] == "a2c" and summary["steps"] == 800
    assert summary["updates"] == 800 // (2 * 2 * 5)  # the union of both ranks' episodes, one update each rollout
    written = sorted(p.name for p in (tmp_path / "run").iterdir())  # by rank 0 alone
    assert written == [".lock", "checkpoint.pt", "config.json", "metrics.csv", "summary.json"]
    more = _torchrun("train", "--resume", tmp_path / "run", "--steps", "1600", "--no-progress", cwd=tmp_path)
    assert more.returncode == 0, more.stderr[-2000:]
    resumed = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert resumed["steps"] == 1600 and resumed["updates"] == 2 * summary["updates"]
    steps = [int(line.split(",")[0]) for line in (tmp_path / "run" / "metrics.csv").read_text().splitlines()[1:]]
    assert steps == sorted(steps)
    refused = _torchrun("train", "--data", path, "--out", tmp_path / "a3c", "--steps", "100", cwd=tmp_path)
    assert refused.returncode == 1 and "pass --algo a2c" in refused.stderr

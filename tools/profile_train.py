"""Where a learner's time goes, phase by phase, against the FLOP bound of its cores.

    python tools/profile_train.py [--engine a3c|a2c] [--updates 400] [--config configs/random-targets.toml]

``--engine a3c`` (the default): one worker of ``--config`` (by default the random-target
recipe: MERLIN at 48x48, t_max 5, 16 episodes in lockstep) runs in this process on one torch
thread, as each worker process does, on the paper's four rooms (rendered as
``tools/bench_train.py`` renders them, and kept), with the trainer's own functions:
:func:`merlin.a3c.collect`, ``Rollout.batch``,
:func:`merlin.learner.actor_critic_loss` and :func:`merlin.learner.apply_update`. Each phase
is timed by wrapping what it calls, after ``--warmup`` updates:

- acting: the forward passes that choose actions (policy and value only), the targets'
  encoding (once a rollout and for each new episode), the environments' steps and resets, the next-best actions of the
  auxiliary loss, and the rest of the rollout (copies of the views into the buffers);
- learning: the batch (uint8 views to float tensors, returns), the loss's forward pass over
  the current views and each episode's target once, the backward pass, the gradient clip, the optimiser step;
- bookkeeping: the per-environment loss sums.

What one process cannot show is left out: the second worker's competition for the memory and
the caches, hogwild's shared weights, the queue to the main process. ``tools/bench_train.py``
measures the whole trainer; this says what a worker does with its time.

``--engine a2c``: the synchronous learner (:class:`merlin.sync.Synchronous`) at
``--episodes`` (default 128, ``workers x envs_per_worker`` of the trainer) on all the
machine's torch threads, as ``--algo a2c`` runs: its rollout (``_collect``: the forward
passes, the vector environment's steps, the targets' encoding), the returns, the loss, the
backward pass, the clip and the optimiser step, against the all-core matmul rate.
"""

import argparse
import itertools
import time
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


class Timers:
    """Seconds per named phase; :meth:`wrap` times a callable's every call under a name."""

    def __init__(self):
        self.seconds = defaultdict(float)
        self.on = False

    def wrap(self, name, function):
        def timed(*args, **kwargs):
            start = time.perf_counter()
            try:
                return function(*args, **kwargs)
            finally:
                if self.on:
                    self.seconds[name] += time.perf_counter() - start
        return timed


def _wrap_model(model, timers, phase):
    """Time the model's forward passes and target encodings, told apart by the phase they are in."""
    forward = model.forward
    model.forward = lambda *a, **k: timers.wrap(
        "act: forward passes" if phase["name"] == "act" else "learn: loss forward", forward)(*a, **k)
    encode = timers.wrap("act: target encoding", model.encode_target)
    plain_encode = model.encode_target  # within the loss's forward pass (timed as a whole there)
    model.encode_target = lambda *a, **k: (encode if phase["name"] == "act" else plain_encode)(*a, **k)


def profile_a3c(config, environments, model, optimizer, timers, phase, args):
    """One A3C worker's updates, in this process (see the module docstring); returns the whole
    phases' seconds and the env steps of one update."""
    import numpy as np
    import torch

    import merlin.a3c as a3c
    import merlin.learner as learner
    from gridnav.env import GridNavEnv

    GridNavEnv.step = timers.wrap("act: environment steps", GridNavEnv.step)
    a3c.Episodes.start = timers.wrap("act: episode resets", a3c.Episodes.start)
    a3c.optimal_actions = timers.wrap("act: next-best actions (aux loss)", a3c.optimal_actions)
    slots = [GridNavEnv(environments=environments, max_steps=config.max_steps, rewards=config.rewards())
             for _ in range(config.envs_per_worker)]
    episodes = a3c.Episodes(slots, a3c.worker_environments(0, 1, len(environments)), np.random.default_rng(0))
    rollout = a3c.Rollout(config.t_max, len(slots), episodes.observations[0]["current"].shape)
    sums = learner.LossSums(len(environments))
    step = 0

    def update(mark):
        nonlocal step
        a3c.collect(model, episodes, rollout, environments, config.aux_actions > 0)
        mark("learn")
        batch = rollout.batch(config.gamma)
        mark()
        loss, terms = learner.actor_critic_loss(model, config, *batch)
        mark()
        step += rollout.actions.size
        learner.apply_update(model, optimizer, config, loss, step)
        mark()
        sums.add(torch.from_numpy(rollout.rooms), terms)
        if sums.due:
            sums.reports(config.lr)

    whole = _timed(update, timers, phase, args)
    return whole, rollout.actions.size


def profile_a2c(config, environments, model, optimizer, timers, phase, args):
    """The synchronous learner's updates, as :meth:`merlin.sync.Synchronous.reports` makes them."""
    import torch

    import merlin.learner as learner
    from merlin.sync import Synchronous

    engine = Synchronous(config, environments, model, optimizer, 0, 0, torch.device("cpu"))
    engine.vec.step = timers.wrap("act: environment steps (vector env)", engine.vec.step)
    engine.vec.optimal_actions = timers.wrap("act: next-best actions (aux loss)", engine.vec.optimal_actions)
    sums = learner.LossSums(len(environments))
    step = 0

    def update(mark):
        nonlocal step
        _, bootstrap = engine._collect()
        mark("learn")
        batch = engine.batch(bootstrap)
        mark()
        loss, terms = learner.actor_critic_loss(model, config, *batch)
        mark()
        step += engine.actions.numel()
        learner.apply_update(model, optimizer, config, loss, step)
        mark()
        sums.add(engine.rooms, terms)
        if sums.due:
            sums.reports(config.lr)

    whole = _timed(update, timers, phase, args)
    return whole, engine.actions.numel()


PHASES = ("collect", "batch", "loss", "update", "bookkeeping")


def _timed(update, timers, phase, args) -> dict:
    """Run ``update(mark)`` ``warmup + updates`` times; ``mark([phase])`` ends one of
    :data:`PHASES` (and names the model's phase from there). Returns the seconds per phase
    after the warm-up."""
    whole = defaultdict(float)
    marks = []

    def mark(name=None):
        marks.append(time.perf_counter())
        if name:
            phase["name"] = name

    for number in range(args.warmup + args.updates):
        timers.on = number >= args.warmup
        marks.clear()
        mark("act")
        update(mark)
        marks.append(time.perf_counter())
        if timers.on:
            for name, (a, b) in zip(PHASES, itertools.pairwise(marks), strict=True):
                whole[name] += b - a
    return whole


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--engine", choices=["a3c", "a2c"], default="a3c")
    parser.add_argument("--episodes", type=int, default=128, help="a2c: episodes a rollout")
    parser.add_argument("--updates", type=int, default=400)
    parser.add_argument("--warmup", type=int, default=40)
    parser.add_argument("--config", type=Path, default=ROOT / "configs" / "random-targets.toml")
    parser.add_argument("--data", type=Path, default=ROOT / "runs" / "bench_train_data")
    args = parser.parse_args()

    import torch
    from bench_train import flops_per_step, four_rooms, matmul_rate

    import merlin.learner as learner
    from gridnav.env import load_environments
    from merlin.config import config_with_options
    from merlin.models import build_model

    options = {"data": four_rooms(args.data, echo=lambda *_: None)}
    if args.engine == "a2c":
        options |= {"algo": "a2c", "workers": 1, "envs_per_worker": args.episodes}
    config = config_with_options(args.config, options)
    if args.engine == "a3c":
        torch.set_num_threads(1)  # as a worker process
    threads = torch.get_num_threads()
    torch.manual_seed(0)
    environments = load_environments(config.data, config.image_size, config.targets)
    model = build_model(config, len(environments))
    optimizer = learner.build_optimizer(config, model)
    timers = Timers()
    phase = {"name": "act"}
    _wrap_model(model, timers, phase)
    torch.nn.utils.clip_grad_norm_ = timers.wrap("learn: gradient clip", torch.nn.utils.clip_grad_norm_)
    optimizer.step = timers.wrap("learn: optimiser step", optimizer.step)
    profile = profile_a3c if args.engine == "a3c" else profile_a2c
    whole, per_update = profile(config, environments, model, optimizer, timers, phase, args)

    seconds = timers.seconds
    act_named = sum(v for k, v in seconds.items() if k.startswith("act:"))
    rows = {name: seconds[name] for name in sorted(seconds) if name.startswith("act:")}
    rows["act: the rest (view copies into the rollout, bookkeeping)"] = whole["collect"] - act_named
    rows["learn: the batch (views to float tensors, returns)"] = whole["batch"]
    rows["learn: loss forward"] = whole["loss"]
    clip, optimiser = seconds["learn: gradient clip"], seconds["learn: optimiser step"]
    rows["learn: backward (and zeroing the gradients)"] = whole["update"] - clip - optimiser
    rows["learn: gradient clip"], rows["learn: optimiser step"] = clip, optimiser
    rows["bookkeeping: loss sums"] = whole["bookkeeping"]
    total = sum(whole.values())
    env_steps = args.updates * per_update
    flops = flops_per_step(config, len(environments))
    peak = matmul_rate(seconds=2.0)  # on this process's threads
    torch.set_num_threads(threads)
    who = (f"one A3C worker of {args.config.name}" if args.engine == "a3c"
           else f"the synchronous learner (A2C) of {args.config.name}")
    print(f"{who}: {config.model} at {config.image_size}x{config.image_size}, t_max {config.t_max} x "
          f"{per_update // config.t_max} episodes a rollout, aux {config.aux_actions:g}; {args.updates} updates "
          f"({env_steps} env steps) after {args.warmup} of warm-up, {threads} torch thread{'s' if threads > 1 else ''}")
    print(f"  {'phase':<60}{'ms/update':>10}{'share':>8}")
    for name, value in rows.items():
        print(f"  {name:<60}{1000 * value / args.updates:>10.2f}{value / total:>8.1%}")
    print(f"  {'all':<60}{1000 * total / args.updates:>10.2f}{1:>8.0%}")
    rate = env_steps / total
    bound = peak / flops
    print(f"  {rate:.0f} env steps/s; {flops / 1e6:.1f} MFLOP an env step and a large matmul at "
          f"{peak / 1e9:.0f} GFLOP/s on {threads} thread{'s' if threads > 1 else ''} bound it at {bound:.0f}: "
          f"{rate / bound:.0%} of the bound")


if __name__ == "__main__":
    main()

"""Env steps/s and optimiser updates/s of training, per configuration, beside the compute bound.

    python tools/bench_train.py [--steps 8000] [--set lockstep|ablation|algo|recipe|all] [--device cpu|cuda|auto]
                                [--against REV]

The kitchen, living room, bathroom and tiny bathroom (the paper's four simulated rooms) are
rendered once at 64x64 with 5 views per state into ``--data`` (kept for the next run).
Each configuration trains for ``--steps`` steps from scratch; the rates printed are
measured after start-up (worker processes spawned and the environments loaded), from the
trainer's summary.

``lockstep``: MERLIN and zhu2017 with the paper's method (``configs/paper.toml``) at 64x64
with 1 and 2 workers, 1 and 16 episodes in lockstep per worker. ``ablation``: every row of
``gridnav experiment ablation`` on the paper's method and the random-target recipe
(``configs/random-targets.toml``: the trainer's defaults less the imitation pretraining, which
makes no env step, and the imitation term) at 48x48 with the default 2 workers
x 16 episodes. Beside each rate: the FLOPs one env step costs (a forward
pass to act, a forward and backward pass over the current and target views to learn,
counted by ``torch.utils.flop_counter``), the bound that puts on env steps/s given the
large-matmul rate measured on this machine at the start (on all its cores), and the share
of that bound reached.

``recipe``: the random-target recipe with A3C (its own 2 workers x 16 episodes; CPU only), with
the synchronous learner at B = 32 and 128, and with PPO (128 episodes x t_max 16, 4 epochs of
4 minibatches): the rows a throughput change is measured on.

``--against REV`` runs every configuration a second time with the trainer of git revision
REV (checked out into a temporary worktree and imported from there, in a subprocess) and
prints its row first, so that a change is measured beside the figure before it, in one run,
on the same data and machine.

``algo``: MERLIN (the paper's method) at 48x48 with A3C (2 workers x 16 episodes) beside the synchronous learner
(``--algo a2c``) at B = 32, 128 and 512 episodes a rollout (B/2 per worker slot, i.e.
``workers 2 x envs_per_worker B/2``) on ``--device``; on a GPU (``--device cuda``) the A3C row
is left out (its workers run on the CPU) and B goes up to 2048.
"""

import argparse
import contextlib
import tempfile
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENES = ("kitchen", "living_room", "bathroom", "tiny_bathroom")


def matmul_rate(size: int = 2048, seconds: float = 3.0, device: str = "cpu") -> float:
    """FLOP/s of a large float32 matmul on all cores, or on the GPU (the device's practical peak)."""
    import torch

    def sync():
        if device.startswith("cuda"):
            torch.cuda.synchronize(device)

    if device.startswith("cuda"):
        size *= 4  # a GPU needs a larger product to be busy
    a, b = torch.randn(size, size, device=device), torch.randn(size, size, device=device)
    a @ b
    sync()
    count, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        a @ b
        count += 1
    sync()
    return 2 * size**3 * count / (time.perf_counter() - start)


def flops_per_step(config, n_envs: int) -> float:
    """FLOPs of one env step: acting (one forward) plus learning (forward and backward of one
    sample; ``ppo_epochs`` of them with PPO)."""
    import torch
    from torch.utils.flop_counter import FlopCounterMode

    from merlin.learner import actor_critic_loss
    from merlin.models import build_model

    model = build_model(config, n_envs)
    s, b = config.image_size, 16
    current, target = torch.rand(b, 3, s, s), torch.rand(b, 3, s, s)
    rooms = torch.arange(b) % n_envs
    with FlopCounterMode(display=False) as act:
        with torch.no_grad():
            model(current, env_index=rooms, target_code=model.encode_target(target[:1]))
    optimal = torch.zeros(b, 4, dtype=torch.bool)
    optimal[:, 0] = True
    with FlopCounterMode(display=False) as learn:
        loss, _ = actor_critic_loss(model, config, current, target, torch.zeros(b, dtype=torch.long), rooms,
                                    torch.zeros(b), optimal)
        loss.backward()
    passes = config.ppo_epochs if config.algo == "ppo" else 1  # PPO learns from each sample ppo_epochs times
    return (act.get_total_flops() + passes * learn.get_total_flops()) / b


def configurations(which: str, files, device: str = "cpu"):
    from merlin.ablation import row_configs
    from merlin.config import config_from_dict, read_config_file

    # the paper's method (configs/paper.toml), with which these rows were first measured
    paper = config_from_dict(read_config_file(ROOT / "configs/paper.toml") | {"data": files}, "configs/paper.toml")
    if which in ("lockstep", "all"):
        for lockstep in (1, 16):
            for model in ("merlin", "zhu2017"):
                for workers in (1, 2):
                    yield (f"{model}, {workers} worker{'s' if workers > 1 else ''}, {lockstep} in lockstep, 64x64",
                           replace(paper, model=model, workers=workers, envs_per_worker=lockstep, image_size=64))
    if which in ("ablation", "all"):
        base = replace(paper, image_size=48)
        for label, config in row_configs(base, len(files)):
            yield f"{label}, 48x48", config
        recipe = config_from_dict(read_config_file(ROOT / "configs/random-targets.toml") | {"data": files},
                                  "configs/random-targets.toml")
        yield f"random-target recipe (MERLIN), {recipe.image_size}x{recipe.image_size}", recipe
    if which == "recipe":
        recipe = config_from_dict(read_config_file(ROOT / "configs/random-targets.toml") | {"data": files},
                                  "configs/random-targets.toml")
        if device == "cpu":
            yield "random-target recipe, A3C 2 x 16", replace(recipe, algo="a3c", workers=2, envs_per_worker=16)
        for b in (32, 128):
            yield f"random-target recipe, A2C B = {b}", replace(recipe, algo="a2c", workers=2, envs_per_worker=b // 2)
        yield ("random-target recipe, PPO B = 128 x 16, 4 x 4", replace(
            recipe, algo="ppo", workers=2, envs_per_worker=64, t_max=16, ppo_epochs=4, ppo_minibatches=4,
            optimizer="adam", lr=3e-4, loss_reduction="mean", grad_clip=0.5))
    if which in ("algo", "all"):
        base = replace(paper, image_size=48)
        if device == "cpu":
            yield "MERLIN, A3C, 2 workers x 16 in lockstep, 48x48", base
        sizes = (32, 128, 512) if device == "cpu" else (64, 256, 1024, 2048)
        for b in sizes:
            yield f"MERLIN, A2C, B = {b}, 48x48, {device}", replace(base, algo="a2c", envs_per_worker=b // 2)


def four_rooms(folder: Path, echo=print) -> list[str]:
    """The paper's four rooms rendered at 64x64 with 5 views per state into ``folder`` (reused
    while up to date): the benchmarks' training data."""
    from gridnav.sim.bundled import rendered
    from gridnav.sim.render_scene import RenderConfig

    folder.mkdir(parents=True, exist_ok=True)
    files = []
    for name in SCENES:
        path = folder / f"{name}.h5"
        rendered(RenderConfig(scene=str(ROOT / "scenes" / f"{name}.xml"), output=str(path), width=64, height=64,
                              samples=5, workers=2), progress=False, echo=echo)
        files.append(str(path))
    return files


#: what the subprocess of ``--against`` runs: one configuration's training, its rates as JSON
_AT_REVISION = """
import json, sys, tempfile
from pathlib import Path
from merlin.config import TrainConfig
from merlin.trainer import train
config = TrainConfig(**json.loads(sys.argv[1]))
with tempfile.TemporaryDirectory() as run:
    summary = train(config, Path(run) / "run", progress=False, echo=lambda *_: None, device=sys.argv[2])
print(json.dumps({k: summary[k] for k in ("steps_per_s_after_startup", "updates", "steps")}))
"""


def at_revision(worktree: Path, config, device: str) -> dict:
    """The summary rates of ``config`` trained by the code in ``worktree`` (a subprocess whose
    imports, and its spawned workers', come from there: PYTHONPATH precedes the editable install)."""
    import json
    import os
    import subprocess
    import sys
    from dataclasses import asdict, fields

    from merlin.config import TrainConfig

    old = subprocess.run([sys.executable, "-c", "import json, dataclasses; from merlin.config import TrainConfig; "
                          "print(json.dumps([f.name for f in dataclasses.fields(TrainConfig)]))"],
                         cwd=worktree, env=os.environ | {"PYTHONPATH": str(worktree)}, capture_output=True,
                         text=True, check=True)
    known = set(json.loads(old.stdout))
    values = {k: v for k, v in asdict(config).items() if k in known}
    dropped = {f.name for f in fields(TrainConfig)} - known
    if any(getattr(config, name) != getattr(TrainConfig, name, None) for name in dropped):
        raise SystemExit(f"--against: that revision has no option(s) {', '.join(sorted(dropped))} this row sets")
    done = subprocess.run([sys.executable, "-c", _AT_REVISION, json.dumps(values), device], cwd=worktree,
                          env=os.environ | {"PYTHONPATH": str(worktree)}, capture_output=True, text=True)
    if done.returncode:
        raise SystemExit(f"--against: training at that revision failed:\n{done.stderr[-2000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=8000)
    parser.add_argument("--set", choices=["lockstep", "ablation", "algo", "recipe", "all"], default="all")
    parser.add_argument("--against", metavar="REV", help="also run every row with the trainer of git revision REV")
    parser.add_argument("--device", default="cpu", help="for the A2C rows: cpu, cuda or auto")
    parser.add_argument("--data", type=Path, default=ROOT / "runs/bench_train_data")
    args = parser.parse_args()
    files = four_rooms(args.data)
    import torch

    from gridnav.env import resolve_device

    device = str(resolve_device(args.device))
    peak = matmul_rate(device=device)
    print(f"training on {', '.join(SCENES)} (64x64 renders, 5 views per state), {args.steps} steps each; "
          f"large matmul here: {peak / 1e9:.0f} GFLOP/s on {device}")
    if device.startswith("cuda"):
        print(f"device: {torch.cuda.get_device_name(device)}; a 1,000,000-step run takes 1e6 / (env steps/s) s")
    print(f"  {'configuration':<58} {'env steps/s':>11} {'updates/s':>9} {'MFLOP/step':>10} {'bound':>7} {'share':>6}")
    with contextlib.ExitStack() as stack:
        worktree = stack.enter_context(revision_worktree(args.against)) if args.against else None
        for label, config in configurations(args.set, files, "cpu" if device == "cpu" else "cuda"):
            config = replace(config, steps=args.steps, log_every=10**9)
            flops = flops_per_step(config, len(files))
            bound = peak / flops
            on = device if config.algo == "a2c" else "cpu"
            rows = [(f"{label} @ {args.against}", at_revision, worktree)] if worktree else []
            rows.append((label, _train_here, None))
            for name, run, where in rows:
                summary = run(config, on) if where is None else run(where, config, on)
                rate = summary["steps_per_s_after_startup"]
                updates = rate * summary["updates"] / max(1, summary["steps"])
                print(f"  {name:<58} {rate:11.0f} {updates:9.1f} {flops / 1e6:10.1f} {bound:7.0f} {rate / bound:6.0%}",
                      flush=True)


def _train_here(config, device: str) -> dict:
    from merlin.trainer import train

    with tempfile.TemporaryDirectory() as run:
        return train(config, Path(run) / "run", progress=False, echo=lambda *_: None, device=device)


@contextlib.contextmanager
def revision_worktree(revision: str):
    """A detached git worktree of ``revision`` in a temporary folder, removed afterwards."""
    import subprocess

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "tree"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", str(path), revision], check=True)
        try:
            yield path
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(path)], check=False)


if __name__ == "__main__":
    main()

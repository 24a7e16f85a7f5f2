"""``gridnav demo``: the main job on bundled defaults: render → train MERLIN → evaluate.

1. The paper's four simulated rooms (kitchen, living room, bathroom, tiny bathroom) are
   rendered at their defaults into ``data/`` (64x64, 5 views per state; skipped when the
   files are up to date, see :mod:`gridnav.sim.bundled`).
2. MERLIN is trained on the four on the paper's task, a random start and a random reachable
   target every episode, with the trainer's defaults (imitation pretraining on 1,000,000
   pairs, then multi-process A3C with shaping, the next-best-action loss and the imitation
   term, on 48x48 inputs: not the paper's method, which ``configs/paper.toml`` is) into
   ``OUT/merlin`` (replaced when the demo runs again). ``targets="central"`` trains toward
   one fixed target per room instead, the room's most central state
   (:func:`gridnav.data.grid.central_state`).
3. The run is evaluated on the four rooms and the result table printed and saved as
   ``OUT/merlin/evaluation.md`` and ``.json``; a preview of the kitchen is drawn.

The default budget (1,000,000 pretraining pairs, 720,000 env steps, 1,000 evaluation
episodes) took about 17 minutes on 2 CPU cores (see the README); ``--quick`` (100,000 pairs,
50,000 steps, 3 views per state, 200 episodes) about two, too little to learn the rooms.
"""

import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

from gridnav.sim.bundled import PAPER_SCENES

from .config import PRETRAIN_DEFAULT


@dataclass
class DemoConfig:
    """Options of ``gridnav demo`` (one source of defaults)."""

    out: Path = Path("runs/demo")
    data: Path = Path("data")
    scenes: list = field(default_factory=lambda: list(PAPER_SCENES))
    size: int = 64
    samples: int = 5
    steps: int = 720_000
    pretrain_samples: int = PRETRAIN_DEFAULT   # the trainer's
    workers: int = 2
    episodes: int = 1000
    image_size: int = 48
    targets: str = "random"        # random: any state, every episode (the paper's task) | central: one per room
    seed: int = 0

    #: What ``--quick`` changes: a smoke test of about two minutes.
    QUICK: ClassVar[dict] = {"steps": 50_000, "pretrain_samples": 100_000, "samples": 3, "episodes": 200}

    @classmethod
    def quick(cls, **changes):
        return cls(**{**cls.QUICK, **changes})


def run_demo(config: DemoConfig, echo=print) -> dict:
    """Render, train, evaluate; returns the evaluation report."""
    # here, not at the top: the command line reads DemoConfig's defaults for its help, which
    # must not wait for numpy, h5py and torch
    from gridnav.data.dataset import GridFile
    from gridnav.data.grid import central_state
    from gridnav.data.preview import write_preview
    from gridnav.errors import GridnavError
    from gridnav.sim.bundled import render_bundled

    from .config import TrainConfig
    from .evaluate import evaluate, markdown_table, write_report
    from .trainer import train

    if config.targets not in ("central", "random"):
        raise GridnavError(f"targets must be central or random, got {config.targets!r}")
    began = time.perf_counter()
    files = render_bundled(config.data, config.scenes, size=config.size, samples=config.samples,
                           workers=config.workers, seed=config.seed, echo=echo)
    rendered = time.perf_counter()
    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    write_preview(files[0], out / f"{files[0].stem}_preview.png")
    run = out / "merlin"
    if run.exists():
        shutil.rmtree(run)  # the demo's own run folder: a fresh run each time
    targets = None
    if config.targets == "central":
        targets = []
        for f in files:
            with GridFile(f) as grid:
                targets.append([central_state(grid.distances())])
        echo("targets: " + ", ".join(f"{f.stem} {t[0]}" for f, t in zip(files, targets)))
    # the trainer's defaults, with which the README's demo figures were measured
    train(TrainConfig(data=[str(f) for f in files], model="merlin", steps=config.steps, workers=config.workers,
                      image_size=config.image_size, seed=config.seed, targets=targets,
                      pretrain_samples=config.pretrain_samples, log_every=max(2000, config.steps // 20)), run,
          echo=echo)
    trained = time.perf_counter()
    report = evaluate(run, episodes=config.episodes, seed=config.seed)
    write_report(report, run / "evaluation")
    echo(markdown_table(report))
    echo(f"wrote {run / 'evaluation.md'}, {run / 'evaluation.json'} and {out / (files[0].stem + '_preview.png')}")
    done = time.perf_counter()
    echo(f"the main job took {_duration(done - began)}: renders {_duration(rendered - began)} (skipped when up to "
         f"date), training {_duration(trained - rendered)}, evaluation {_duration(done - trained)}")
    return report


def _duration(seconds: float) -> str:
    """'12 min 58 s', '23 s'."""
    minutes, rest = divmod(round(seconds), 60)
    return f"{minutes} min {rest} s" if minutes else f"{rest} s"

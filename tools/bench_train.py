"""Environment steps/s of training MERLIN and zhu2017 on four bundled scenes, 1 and 2 workers.

    python tools/bench_train.py [--steps 8000] [--envs-per-worker 1 16]

The kitchen, living room, bathroom and tiny bathroom (the paper's four simulated rooms) are
rendered once at 64x64 with 5 views per state into ``--data`` (kept for the next run).
Each configuration trains for ``--steps`` steps from scratch at the default input size and
network widths; the rate printed is measured after start-up (worker processes spawned and
the environments loaded), from the trainer's summary.
"""

import argparse
import json
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENES = ("kitchen", "living_room", "bathroom", "tiny_bathroom")


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=8000)
    parser.add_argument("--envs-per-worker", type=int, nargs="+", default=[1, 16])
    parser.add_argument("--data", type=Path, default=ROOT / "runs/bench_train_data")
    args = parser.parse_args()
    from gridnav.render_scene import RenderConfig, render_scene
    from merlin.config import TrainConfig
    from merlin.trainer import train

    args.data.mkdir(parents=True, exist_ok=True)
    files = []
    for name in SCENES:
        path = args.data / f"{name}.h5"
        if not path.exists():
            render_scene(RenderConfig(scene=str(ROOT / "scenes" / f"{name}.xml"), output=str(path), width=64,
                                      height=64, samples=5, workers=2), progress=False)
        files.append(str(path))
    print(f"training on {', '.join(SCENES)} (64x64, 5 views per state), {args.steps} steps each, "
          f"default input size and widths")
    for lockstep in args.envs_per_worker:
        for model in ("merlin", "zhu2017"):
            for workers in (1, 2):
                with tempfile.TemporaryDirectory() as run:
                    config = TrainConfig(data=files, model=model, steps=args.steps, workers=workers,
                                         envs_per_worker=lockstep, log_every=10**9)
                    summary = train(config, Path(run) / "run", progress=False, echo=lambda *_: None)
                print(f"  {model:<8} {workers} worker{'s' if workers > 1 else ' '}, {lockstep:2d} episodes in lockstep "
                      f"per worker  {summary['steps_per_s_after_startup']:7.0f} env steps/s")


if __name__ == "__main__":
    main()

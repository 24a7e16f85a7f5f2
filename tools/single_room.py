"""The single-room setting of issue 26's "defaults that learn": the tiny bathroom's fixed
central target, 400,000 env steps, with the paper's method and one change at a time.

    python tools/single_room.py [--out results/single-room] [--rows ROW,...] [--steps 400000]

The data is the tiny bathroom as ``tools/bench_train.py`` renders it (64x64, 5 views per
state); the target its most central state (:func:`gridnav.data.grid.central_state`, as
``gridnav demo``'s). Rows (:data:`ROWS`), each ``configs/paper.toml`` with one change: none
(the trainer's defaults when the issue was filed: the paper's method at a constant learning
rate), the learning rate decayed linearly to 0 over the budget (the default before the
constant one), ``configs/random-targets.toml``'s options (the trainer's defaults until
imitation pretraining joined them), and the trainer's defaults now (:data:`NOW`: those options,
imitation pretraining on 1,000,000 pairs and the imitation term 1; and with 250,000 pairs);
the ``-random`` rows give a random target every episode instead (the paper's task). Every
row evaluates its frozen weights every 50,000 steps (200 episodes) and stops when they
succeed in 99% (``--converge-on evaluation --stop-at-convergence``). A finished run is reused,
one cut short resumed. Writes ``OUT/runs/ROW/`` and ``OUT/single_room.md`` / ``.json``.
"""

import argparse
import json
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: The trainer's defaults now, as options over configs/paper.toml (a test keeps them in step).
NOW = {"image_size": 48, "shaping": 0.1, "aux_actions": 1.0, "imitation": 1.0, "pretrain_samples": 1_000_000}
#: The paper's task, a random target every episode; no stop (the criterion is the fixed-target rows').
RANDOM = {"targets": None, "stop_at_convergence": False}

#: label -> (description, options over configs/paper.toml)
ROWS = {
    "defaults": ("configs/paper.toml, the trainer's defaults until they became the recipe (the paper's method, "
                 "64x64, constant lr 7e-4)", {}),
    "linear-lr": ("the same, the learning rate decayed linearly to 0 over the budget", {"lr_schedule": "linear"}),
    "recipe": ("configs/random-targets.toml, the trainer's defaults until imitation pretraining joined them (48x48, "
               "shaping 0.1, next-best-action loss 1)", {"image_size": 48, "shaping": 0.1, "aux_actions": 1.0}),
    "recipe-random": ("configs/random-targets.toml on the paper's task: a random target every episode (no stop: "
                      "the criterion is the fixed-target rows')",
                      {"image_size": 48, "shaping": 0.1, "aux_actions": 1.0, "targets": None,
                       "stop_at_convergence": False}),
    "paper-random": ("configs/paper.toml on the paper's task: a random target every episode",
                     {"targets": None, "stop_at_convergence": False}),
    "pretrain-imitation": ("the trainer's defaults now: the recipe + imitation pretraining on 1,000,000 pairs "
                           "+ imitation 1", NOW),
    "pretrain-imitation-random": ("the trainer's defaults now on the paper's task: a random target every episode "
                                  "(no stop)", NOW | RANDOM),
    "pretrain-250k": ("the trainer's defaults with a quarter of the pretraining, 250,000 pairs (a four-room run's "
                      "share per room)", NOW | {"pretrain_samples": 250_000}),
    "pretrain-250k-random": ("the same on the paper's task: a random target every episode (no stop)",
                             NOW | {"pretrain_samples": 250_000} | RANDOM),
}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "single-room")
    parser.add_argument("--rows", default=",".join(ROWS))
    parser.add_argument("--steps", type=int, default=400_000)
    parser.add_argument("--data", type=Path, default=ROOT / "runs" / "bench_train_data")
    args = parser.parse_args()
    from bench_train import four_rooms
    from learner_screen import evaluations

    from gridnav.data.dataset import GridFile
    from gridnav.data.grid import central_state
    from merlin.config import config_with_options
    from merlin.trainer import train

    path = next(f for f in four_rooms(args.data, echo=lambda *_: None) if f.endswith("tiny_bathroom.h5"))
    paper = config_with_options(ROOT / "configs" / "paper.toml", {"data": [path]})
    with GridFile(path) as grid:
        target = central_state(grid.distances())
    for key in args.rows.split(","):
        description, options = ROWS[key]
        run = args.out / "runs" / key
        config = replace(paper, **({"targets": [[target]], "stop_at_convergence": True} | options), steps=args.steps,
                         eval_every=50_000, eval_episodes=200, converge_on="evaluation", log_every=10_000)
        summary = run / "summary.json"
        done = summary.exists() and (json.loads(summary.read_text())["steps"] >= args.steps
                                     or json.loads(summary.read_text())["converged"] is not None)
        if not done:
            print(f"{key}: training {run} ({description})", flush=True)
            train(config, run, resume=(run / "checkpoint.pt").exists(), progress=False,
                  echo=lambda *a: print(*a, flush=True))
    table = {}
    for key, (description, _) in ROWS.items():
        run = args.out / "runs" / key
        if run.is_dir():
            summary = json.loads((run / "summary.json").read_text())
            table[key] = {"description": description, "converged": summary["converged"],
                          "evaluations": evaluations(run)}
    (args.out / "single_room.json").write_text(json.dumps({"target": target, "rows": table}, indent=1) + "\n")
    lines = ["# The tiny bathroom's central target: the paper's method and one change at a time", "",
             f"Written by `python tools/single_room.py`; target state {target}; frozen evaluations of 200 "
             "episodes (sampled actions) every 50,000 env steps; a run stops when one succeeds in 99%.", ""]
    for key, row in table.items():
        converged = row["converged"]
        when = f"at {converged['step']:,} env steps" if converged else "no"
        lines += [f"## {key}: {row['description']}", "", f"Converged (frozen ≥ 99%): {when}",
                  "", "| env steps | updates | seconds | success % | SPL |", "|---|---|---|---|---|"]
        lines += [f"| {e['step']:,} | {e['updates']:,} | {e['seconds']:.0f} | {e['success_pct']:.1f} | {e['spl']:.3f} |"
                  for e in row["evaluations"]]
        lines.append("")
    (args.out / "single_room.md").write_text("\n".join(lines))
    print((args.out / "single_room.md").read_text())


if __name__ == "__main__":
    main()

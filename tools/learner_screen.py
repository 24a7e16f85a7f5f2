"""A screen of learners on the paper's task (random targets, four rooms): frozen success
against wall time, env steps and optimiser updates, one seed each.

    python tools/learner_screen.py [--out results/learners] [--rows a3c,a2c,ppo,a3c-imitation,a3c-curriculum] [--seed 0]

Every row is ``configs/random-targets.toml`` (MERLIN at 48x48, shaping 0.1, the next-best
action loss, constant learning rate) on the kitchen, living room, bathroom and tiny
bathroom as ``tools/bench_train.py`` renders them (64x64, 5 views per state), with one
learner each (:data:`ROWS`), a budget of env steps chosen to take a similar wall time here,
and a frozen evaluation every ``--eval-every`` steps (200 episodes, sampled actions; the
trainer's ``evaluations.csv``, which records the wall seconds and updates beside the step).
The metric, fixed before the runs: frozen success over the four rooms, and the smallest room's,
at each evaluation. A row's run is reused when finished and resumed from its checkpoint
when not. Writes ``OUT/runs/ROW_seedS/`` and ``OUT/screen.md`` / ``screen.json`` (every
evaluation of every row that has a run of the seed, whichever invocation trained it).

One seed is a screen, not a result: it says which learner to spend seeds on.
"""

import argparse
import csv
import json
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: label -> (description, options over configs/random-targets.toml, env steps)
ROWS = {
    "a3c": ("A3C, 2 workers x 16 episodes, t_max 5 (the recipe as it is)", {}, 450_000),
    "a2c": ("A2C, 128 episodes a rollout, t_max 5", {"algo": "a2c", "workers": 2, "envs_per_worker": 64}, 750_000),
    "ppo": ("PPO, 128 episodes x t_max 16, 4 epochs x 4 minibatches, Adam 3e-4, mean loss, clip 0.5",
            {"algo": "ppo", "workers": 2, "envs_per_worker": 64, "t_max": 16, "ppo_epochs": 4, "ppo_minibatches": 4,
             "optimizer": "adam", "lr": 3e-4, "loss_reduction": "mean", "grad_clip": 0.5}, 300_000),
    "a3c-imitation": ("A3C as the recipe, + imitation 1 (the policy's own next-best-action loss)",
                      {"imitation": 1.0}, 450_000),
    "a3c-curriculum": ("A3C as the recipe, + a start-target distance curriculum over the first 150,000 env steps",
                       {"curriculum_steps": 150_000}, 450_000),
}


def evaluations(run: Path) -> list[dict]:
    """Per evaluation: step, updates, seconds, overall success (episode-weighted) and the smallest room's."""
    path = run / "evaluations.csv"
    if not path.exists():
        return []
    by_step = {}
    for row in csv.DictReader(path.read_text().splitlines()):
        by_step.setdefault(int(row["step"]), []).append(row)
    out = []
    for step, rows in sorted(by_step.items()):
        episodes = sum(int(r["episodes"]) for r in rows)
        success = sum(float(r["success_pct"]) * int(r["episodes"]) for r in rows) / max(1, episodes)
        out.append({"step": step, "updates": int(rows[0]["updates"]), "seconds": float(rows[0]["seconds"]),
                    "success_pct": round(success, 1), "min_room_pct": min(float(r["success_pct"]) for r in rows),
                    "spl": round(sum(float(r["spl"]) * int(r["episodes"]) for r in rows) / max(1, episodes), 3)})
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "learners")
    parser.add_argument("--rows", default=",".join(ROWS))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--eval-every", type=int, default=50_000)
    parser.add_argument("--data", type=Path, default=ROOT / "runs" / "bench_train_data")
    args = parser.parse_args()
    from bench_train import four_rooms

    from merlin.config import config_with_options
    from merlin.trainer import train

    files = four_rooms(args.data, echo=lambda *_: None)
    base = config_with_options(ROOT / "configs" / "random-targets.toml", {"data": files})
    for key in args.rows.split(","):
        description, options, steps = ROWS[key]
        run = args.out / "runs" / f"{key}_seed{args.seed}"
        config = replace(base, **options, steps=steps, seed=args.seed, eval_every=args.eval_every,
                         eval_episodes=200, log_every=10_000, checkpoint_every=50_000)
        config.check()
        summary = run / "summary.json"
        done = summary.exists() and json.loads(summary.read_text())["steps"] >= steps
        if not done:
            print(f"{key}: training {run} ({description}, {steps} env steps)", flush=True)
            train(config, run, resume=(run / "checkpoint.pt").exists(), progress=False,
                  echo=lambda *a: print(*a, flush=True))
    # every row with a run of this seed, asked for now or before
    runs = {key: args.out / "runs" / f"{key}_seed{args.seed}" for key in ROWS}
    table = {key: {"description": description, "steps": steps, "evaluations": evaluations(runs[key])}
             for key, (description, _, steps) in ROWS.items() if runs[key].is_dir()}
    (args.out / "screen.json").write_text(json.dumps(table, indent=1) + "\n")
    lines = ["# Learners on the paper's task, four rooms: a one-seed screen", "",
             "Written by `python tools/learner_screen.py`; frozen evaluations of 200 episodes (sampled actions) "
             "during training; seconds are the run's training seconds at the evaluation.", ""]
    for key, row in table.items():
        lines += [f"## {key}: {row['description']}", "",
                  "| env steps | updates | seconds | success % | smallest room % | SPL |", "|---|---|---|---|---|---|"]
        lines += [f"| {e['step']:,} | {e['updates']:,} | {e['seconds']:.0f} | {e['success_pct']:.1f} | "
                  f"{e['min_room_pct']:.1f} | {e['spl']:.3f} |" for e in row["evaluations"]]
        lines.append("")
    (args.out / "screen.md").write_text("\n".join(lines))
    print((args.out / "screen.md").read_text())


if __name__ == "__main__":
    main()

"""A screen of learners on the paper's task (random targets, four rooms): frozen success
against wall time, env steps and optimiser updates, one seed each.

    python tools/learner_screen.py [--out results/learners] [--rows a3c,a2c,...] [--seeds 0[,1,2]]
                                   [--final-episodes 1000]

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

A row can start from a base (:data:`BASES`): a run of the imitation pretraining alone
(``steps = 0``), trained once per seed into ``OUT/bases/NAME_seedS/`` and reused, whose
weights the row's run starts from (``init_from``), so that rows that differ only after the
pretraining share it and are paired on it. Such a row's seconds count from the base's start
(its training seconds added, in the final table too), and its curve begins at step 0 with
the base's own evaluation (200 episodes, as the trainer's frozen evaluation of step 0 would
draw them), which the
final table's curve AUC leaves out, so that every row's AUC is over the same steps.

One seed is a screen, not a result: it says which learner to spend seeds on. With
``--seeds 0,1,2 --final-episodes 1000`` a row becomes a result: every run's last weights
evaluated on 1,000 episodes (``OUT/final.md`` / ``final.json``: mean ± 95% interval over the
seeds, per room, and whether each run met the goal, >= 95% overall and >= 90% in every room).
"""

import argparse
import csv
import json
import sys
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
    "a3c-pretrain": ("A3C as the recipe, after imitation pretraining on 1,000,000 (start view, target view) pairs",
                     {"pretrain_samples": 1_000_000}, 720_000),
    "recipe-15min": ("A3C, the recipe (then the trainer's defaults), for about 15 minutes here: 720,000 env steps",
                     {}, 720_000),
    "from-1m": ("A3C as the recipe, from the weights of 1,000,000 pairs of imitation alone (base pretrain-1m)",
                {"from": "pretrain-1m"}, 250_000),
    "from-1m-imitation": ("A3C as the recipe + imitation 1, from the weights of base pretrain-1m",
                          {"from": "pretrain-1m", "imitation": 1.0}, 250_000),
    "from-1m-lr7e-5": ("A3C as the recipe at a tenth of its learning rate (7e-5), from the weights of base "
                       "pretrain-1m", {"from": "pretrain-1m", "lr": 7e-5}, 250_000),
    "a3c-pretrain-imitation": ("A3C as the recipe + imitation 1, after imitation pretraining on 1,000,000 pairs "
                               "(base pretrain-1m); frozen convergence: every room >= 95% on an evaluation",
                               {"from": "pretrain-1m", "imitation": 1.0, "converge_on": "evaluation",
                                "converged_at": 0.95}, 720_000),
    "from-2m-share8-imitation-finish": ("a3c-pretrain-imitation-finish from base pretrain-share8-2m (2,000,000 pairs, "
                                        "each view in 8 pairs) instead of pretrain-1m",
                                        {"from": "pretrain-share8-2m", "imitation": 1.0, "converge_on": "evaluation",
                                         "converged_at": 0.8, "finish_steps": 720_000}, 720_000),
    "from-1m-imitation3-finish": ("a3c-pretrain-imitation-finish with imitation 3 instead of 1",
                                  {"from": "pretrain-1m", "imitation": 3.0, "converge_on": "evaluation",
                                   "converged_at": 0.8, "finish_steps": 720_000}, 720_000),
    "a3c-pretrain-imitation-finish": ("a3c-pretrain-imitation with a finishing phase: the learning rate a tenth "
                                      "from the first frozen evaluation with every room >= 80% to the end",
                                      {"from": "pretrain-1m", "imitation": 1.0, "converge_on": "evaluation",
                                       "converged_at": 0.8, "finish_steps": 720_000}, 720_000),
}

#: name -> (description, options over configs/random-targets.toml): a run of the imitation
#: pretraining alone (``steps = 0``), trained once per seed into ``OUT/bases/NAME_seedS`` and
#: reused; a row whose options name it (``"from"``) starts from its weights (``init_from``), so
#: that rows differing after the pretraining share it. A row's seconds then include the base's.
BASES = {
    "pretrain-1m": ("imitation pretraining alone, 1,000,000 pairs (a3c-pretrain's: Adam 1e-3, batches of 256)",
                    {"pretrain_samples": 1_000_000}),
    "pretrain-share8-2m": ("imitation pretraining alone, 2,000,000 pairs, each drawn view in 8 pairs "
                           "(pretrain_share 8: about as many minutes as pretrain-1m's here)",
                           {"pretrain_samples": 2_000_000, "pretrain_share": 8}),
}


def evaluations(run: Path) -> list[dict]:
    """Per evaluation: step, updates, seconds, overall success (episode-weighted) and the smallest
    room's. A run started from a base (``init_from``) has its seconds counted from the base's
    start (the base's training seconds added) and, at step 0, the base's own evaluation
    (:func:`base_evaluation`) where it was made (the base is looked for in ``OUT/bases/``
    beside ``OUT/runs/``, so a copy of the folder elsewhere finds it)."""
    path = run / "evaluations.csv"
    source = json.loads((run / "init_from.json").read_text()) if (run / "init_from.json").exists() else None
    offset = (source or {}).get("training_seconds") or 0.0
    out = []
    base = source and run.parent.parent / "bases" / Path(source["path"]).name / BASE_EVALUATION
    if base and base.exists():
        out.append(json.loads(base.read_text()))
    if not path.exists():
        return out
    by_step = {}
    for row in csv.DictReader(path.read_text().splitlines()):
        by_step.setdefault(int(row["step"]), []).append(row)
    for step, rows in sorted(by_step.items()):
        out.append(point(step, int(rows[0]["updates"]), float(rows[0]["seconds"]) + offset,
                         [(int(r["episodes"]), float(r["success_pct"]), float(r["spl"])) for r in rows]))
    return out


def point(step: int, updates: int, seconds: float, rooms) -> dict:
    """One evaluation's line from its rooms' (episodes, success %, SPL)."""
    episodes = sum(n for n, _, _ in rooms)
    return {"step": step, "updates": updates, "seconds": seconds,
            "success_pct": round(sum(n * s for n, s, _ in rooms) / max(1, episodes), 1),
            "min_room_pct": min(s for _, s, _ in rooms),
            "spl": round(sum(n * p for n, _, p in rooms) / max(1, episodes), 3)}


#: A base's own frozen evaluation (its step 0), in its folder.
BASE_EVALUATION = "screen-evaluation.json"


def base_evaluation(base: Path, seed: int, files, episodes: int = 200) -> dict:
    """The base's weights evaluated as the trainer's frozen evaluations are at step 0 (``episodes``
    sampled episodes, the seed the trainer gives step 0), kept in the base's folder."""
    from gridnav.outputs import atomic_output
    from merlin.runs import evaluate_or_reuse

    report = evaluate_or_reuse(base, files, episodes=episodes, seed=(seed * 1_000_003) % 2**31)
    summary = json.loads((base / "summary.json").read_text())
    line = point(0, 0, summary["training_seconds"],
                 [(e["episodes"], e["success_pct"], e["spl"]) for e in report["environments"]])
    with atomic_output(base / BASE_EVALUATION) as tmp:
        tmp.write_text(json.dumps(line) + "\n")
    return line


def run_folder(out: Path, key: str, seed: int) -> Path:
    return out / "runs" / f"{key}_seed{seed}"


def train_base(out: Path, name: str, seed: int, recipe, files, train) -> Path:
    """The base ``name``'s run of ``seed`` (:data:`BASES`), trained unless it is there, and its
    step-0 evaluation; its folder."""
    folder = out / "bases" / f"{name}_seed{seed}"
    if not (folder / "summary.json").exists():
        description, options = BASES[name]
        print(f"base {name}: training {folder} ({description})", flush=True)
        train(replace(recipe, **options, steps=0, seed=seed), folder, progress=False,
              echo=lambda *a: print(*a, flush=True))
    if not (folder / BASE_EVALUATION).exists():
        base_evaluation(folder, seed, files)
    return folder


def final_table(out: Path, keys, seeds, episodes: int, files) -> dict:
    """Every finished run of ``keys`` x ``seeds`` evaluated on ``episodes`` frozen episodes
    (sampled actions, the run's seed; kept in the run folder and reused), per row the mean ±
    95% interval over its seeds, and whether each run met the goal's criterion."""
    from merlin.report import mean_ci
    from merlin.runs import evaluate_or_reuse
    from merlin.stats import area_under_curve

    rows = {}
    for key in keys:
        runs = []
        for seed in seeds:
            run = run_folder(out, key, seed)
            if not (run / "summary.json").exists():
                continue
            summary = json.loads((run / "summary.json").read_text())
            report = evaluate_or_reuse(run, files, episodes=episodes, seed=seed)
            curve = [e for e in evaluations(run) if e["step"] > 0]  # a base's step 0 left out: every row's same steps
            rooms = {e["env"]: e["success_pct"] for e in report["environments"]}
            runs.append({"seed": seed, "steps": summary["steps"], "updates": summary["updates"],
                         "training_seconds": (summary.get("training_seconds") or summary["seconds"])
                         + ((summary.get("init_from") or {}).get("training_seconds") or 0.0),  # a base's too
                         "success_pct": report["overall"]["success_pct"], "spl": report["overall"]["spl"],
                         "rooms": rooms, "met_goal": report["overall"]["success_pct"] >= GOAL[0]
                         and min(rooms.values()) >= GOAL[1],
                         "curve_auc_pct": area_under_curve([e["step"] for e in curve],
                                                           [e["success_pct"] for e in curve])})
        if runs:
            names = list(runs[0]["rooms"])
            rows[key] = {"description": ROWS[key][0], "runs": runs,
                         **{k: mean_ci(r[k] for r in runs) for k in ("success_pct", "spl", "steps", "updates",
                                                                     "training_seconds", "curve_auc_pct")},
                         "rooms": {n: mean_ci(r["rooms"][n] for r in runs) for n in names}}
    return rows


#: The goal's criterion (issue 26): frozen success overall and in every room, %.
GOAL = (95.0, 90.0)


def write_final(out: Path, rows: dict, episodes: int, name: str = "final"):
    from merlin.report import mean_ci_text

    lines = ["# Learners on the paper's task, four rooms: frozen success at the end of each run", "",
             f"Written by `python tools/learner_screen.py --rows {','.join(rows)} --seeds "
             f"{','.join(sorted({str(r['seed']) for row in rows.values() for r in row['runs']}))} --final-episodes "
             f"{episodes}" + ("" if name == "final" else f" --final-name {name}") + "`: each finished run's last "
             f"weights evaluated on {episodes} episodes (sampled actions, the run's seed), mean ± 95% interval over "
             f"the seeds (Student's t). The goal (issue 26): >= {GOAL[0]:g}% overall and >= {GOAL[1]:g}% in every "
             "room; curve AUC: the mean of the run's frozen-evaluation curve (200 episodes each) over its steps.", ""]
    names = list(next(iter(rows.values()))["rooms"]) if rows else []
    header = ["row", "seeds", "success %", "SPL", *(f"{n} %" for n in names), "env steps", "updates",
              "training minutes", "curve AUC %", "met the goal"]
    lines += ["| " + " | ".join(header) + " |", "|" + " --- |" * len(header)]
    for key, row in rows.items():
        minutes = {k: v and v / 60 for k, v in row["training_seconds"].items()} | {"n": row["training_seconds"]["n"]}
        cells = [key, ", ".join(str(r["seed"]) for r in row["runs"]), mean_ci_text(row["success_pct"]),
                 mean_ci_text(row["spl"], 3), *(mean_ci_text(row["rooms"][n]) for n in names),
                 mean_ci_text(row["steps"], 0), mean_ci_text(row["updates"], 0), mean_ci_text(minutes),
                 mean_ci_text(row["curve_auc_pct"]), f"{sum(r['met_goal'] for r in row['runs'])}/{len(row['runs'])}"]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "Each run:", "", "| row | seed | success % | SPL | " + " | ".join(f"{n} %" for n in names)
              + " | env steps | updates | training minutes |", "|" + " --- |" * (7 + len(names))]
    for key, row in rows.items():
        for r in row["runs"]:
            lines.append(f"| {key} | {r['seed']} | {r['success_pct']:.1f} | {r['spl']:.3f} | "
                         + " | ".join(f"{r['rooms'][n]:.1f}" for n in names)
                         + f" | {r['steps']:,} | {r['updates']:,} | {r['training_seconds'] / 60:.1f} |")
    (out / f"{name}.md").write_text("\n".join(lines) + "\n")
    (out / f"{name}.json").write_text(json.dumps({"episodes": episodes, "goal": GOAL, "rows": rows}, indent=1) + "\n")
    print((out / f"{name}.md").read_text())


#: The metrics the final tables' tests compare, fixed before the runs: (key, name, digits).
FINAL_METRICS = (("success_pct", "frozen success % (1,000 episodes)", 1), ("spl", "SPL", 3),
                 ("curve_auc_pct", "frozen-curve AUC %", 1))


def write_final_tests(out: Path, name: str, rows: dict, against: str, command: str):
    """Each row of ``rows`` tested against ``against`` (FILE.json:ROW, a final table's row,
    written before: its runs need not be evaluated again) on :data:`FINAL_METRICS`."""
    from merlin.stats import tests_table

    path, _, key = against.rpartition(":")
    reference = json.loads(Path(path).read_text())["rows"][key]
    label = f"{key} ({Path(path).name})"
    groups = {label: reference["runs"]} | {k: row["runs"] for k, row in rows.items()}
    tests, text = tests_table(groups, label, FINAL_METRICS)
    source = Path(path).resolve()
    shown = source.relative_to(ROOT) if source.is_relative_to(ROOT) else source
    head = (f"Written by `{command}`: the rows' final evaluations against {key}'s in {shown}, as that file "
            "holds them.\n\n")
    (out / f"{name}-tests.md").write_text(head + (text or "Nothing to test (fewer than two runs a side).\n"))
    (out / f"{name}-tests.json").write_text(json.dumps({"against": against, "tests": tests}, indent=1) + "\n")
    print((out / f"{name}-tests.md").read_text())


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "learners")
    parser.add_argument("--rows", default=",".join(ROWS))
    parser.add_argument("--seeds", default="0", help="comma-separated seeds, each row trained with each")
    parser.add_argument("--eval-every", type=int, default=50_000)
    parser.add_argument("--final-episodes", type=int, default=0,
                        help="then evaluate every finished run of the rows and seeds on this many episodes "
                             "(OUT/final.md, final.json); 0: not")
    parser.add_argument("--against", metavar="FILE.json:ROW",
                        help="with --final-episodes: test the rows against that row of a final table written before "
                             "(OUT/NAME-tests.md, .json)")
    parser.add_argument("--final-name", default="final",
                        help="the final table's file name, OUT/NAME.md and .json (its rows are this invocation's)")
    parser.add_argument("--data", type=Path, default=ROOT / "runs" / "bench_train_data")
    args = parser.parse_args()
    from bench_train import four_rooms

    from merlin.config import config_with_options
    from merlin.trainer import train

    keys, seeds = args.rows.split(","), [int(s) for s in args.seeds.split(",")]
    unknown = sorted(set(keys) - set(ROWS))
    if unknown:
        parser.error(f"unknown row(s) {', '.join(unknown)} (known: {', '.join(ROWS)})")
    files = four_rooms(args.data, echo=lambda *_: None)
    base = config_with_options(ROOT / "configs" / "random-targets.toml", {"data": files})
    for seed in seeds:
        for key in keys:
            description, options, steps = ROWS[key]
            options = dict(options)
            if "from" in options:
                options["init_from"] = str(train_base(args.out, options.pop("from"), seed, base, files, train))
            run = run_folder(args.out, key, seed)
            config = replace(base, **options, steps=steps, seed=seed, eval_every=args.eval_every,
                             eval_episodes=200, log_every=10_000, checkpoint_every=50_000)
            config.check()
            summary = run / "summary.json"
            done = summary.exists() and json.loads(summary.read_text())["steps"] >= steps
            if not done:
                print(f"{key}: training {run} ({description}, {steps} env steps)", flush=True)
                train(config, run, resume=(run / "checkpoint.pt").exists(), progress=False,
                      echo=lambda *a: print(*a, flush=True))
    # every run of every row, asked for now or before
    table = {}
    for key, (description, _, steps) in ROWS.items():
        for run in sorted((args.out / "runs").glob(f"{key}_seed*")):
            seed = run.name.rsplit("_seed", 1)[1]
            if seed.isdigit():
                table[f"{key}_seed{seed}"] = {"row": key, "seed": int(seed), "description": description,
                                              "steps": steps, "evaluations": evaluations(run)}
    (args.out / "screen.json").write_text(json.dumps(table, indent=1) + "\n")
    lines = ["# Learners on the paper's task, four rooms: a one-seed screen", "",
             "Written by `python tools/learner_screen.py`; frozen evaluations of 200 episodes (sampled actions) "
             "during training; seconds are the run's training seconds at the evaluation.", ""]
    for row in table.values():
        lines += [f"## {row['row']}, seed {row['seed']}: {row['description']}", "",
                  "| env steps | updates | seconds | success % | smallest room % | SPL |", "|---|---|---|---|---|---|"]
        lines += [f"| {e['step']:,} | {e['updates']:,} | {e['seconds']:.0f} | {e['success_pct']:.1f} | "
                  f"{e['min_room_pct']:.1f} | {e['spl']:.3f} |" for e in row["evaluations"]]
        lines.append("")
    (args.out / "screen.md").write_text("\n".join(lines))
    print((args.out / "screen.md").read_text())
    if args.final_episodes:
        rows = final_table(args.out, keys, seeds, args.final_episodes, files)
        write_final(args.out, rows, args.final_episodes, args.final_name)
        if args.against:
            write_final_tests(args.out, args.final_name, rows, args.against,
                              "python tools/learner_screen.py " + " ".join(sys.argv[1:]))


if __name__ == "__main__":
    main()

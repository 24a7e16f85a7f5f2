"""How fast MERLIN's network can learn the paper's task when it is given the answers: a bound
on what any learner of it can do on these cores.

    python tools/imitation_bound.py [--out results/learners/imitation] [--seeds 0,1,2]
                                    [--samples 2600000] [--batch 256] [--lr 1e-3] [--set hidden=256 ...]
                                    [--rooms uniform|pairs] [--schedule constant|cosine] [--share K]
                                    [--minutes M] [--until-goal] [--localise W]

The network of ``configs/random-targets.toml`` (MERLIN at 48x48, one expert per room, the
next-best-action head) on the four rooms as ``tools/bench_train.py`` renders them, trained
by supervised learning alone: each batch draws ``--batch`` (room, start, target) triples
uniformly (a room, a target among its states, a start that can reach it), the start's view
at random among its valid views and the target's view 0, as an episode shows them; the loss
is −log of the probability the policy gives the shortest paths' next actions
(:func:`merlin.models.action_loss`, every next-best action counts), the batch mean, Adam at
``--lr``: the trainer's ``pretrain_samples`` (:mod:`merlin.pretrain`), run alone. No
environment is stepped, no reward, value or room loss: the policy is told the answer for
every sample, which no reinforcement learner is. What it measures, fixed before the runs:
frozen success over the four rooms (sampled actions, the trainer's frozen evaluation, 200
episodes) every ``--eval-every`` samples against training seconds (evaluations not counted),
and the last weights on 1,000 episodes.

``--rooms pairs`` draws a pair's room in proportion to its reachable (start, target) pairs
instead of uniformly, ``--schedule cosine`` decays Adam's learning rate to 0 over
``--samples``, ``--share K`` pairs each drawn start view with K targets and each target with
K starts, so that the CNN sees about 2 x batch / K views an update (the trainer's
``pretrain_rooms``, ``pretrain_schedule`` and ``pretrain_share``).

``--localise W`` adds W times the cross-entropy of a linear head on the CNN's output naming
the state each view shows (the trainer's ``pretrain_localise``).

``--minutes M`` ends each seed's training after M minutes of training seconds (or at
``--samples``, whichever comes first): the bound at a wall-time budget, its pairs as many as
the machine managed. A cosine schedule still runs over ``--samples``. ``--until-goal`` ends
it where its frozen weights meet the goal: after each 200-episode evaluation that meets it,
1,000 episodes are evaluated and, if they meet it too, the seed stops there (its samples,
updates and training seconds recorded as ``goal``); so the wall time to the goal, measured
as the trainer's ``converge_on = "evaluation"`` judges (every room), on the final
evaluation's 1,000 episodes. Every seed's last weights are also evaluated with greedy
actions, and the final evaluation keeps each room's episode length and success by
start–target distance, to say what the failures are.

``--set OPTION=VALUE`` (repeatable) changes a training option of the network over the
recipe's (``hidden``, ``feature_dim``, ``image_size``, ``experts``, ...): the same bound for
another network, a fast screen of network changes before any reinforcement-learning run.

If this stays below the goal (>= 95% overall, >= 90% in every room) in the goal's time, a
reinforcement learner, told less than the answers and paying for acting too, is not
expected to reach it on the same network and cores: the limit is then how fast the network
fits the task here, and the levers are the network and its throughput (one optimiser and
batch are measured: a bound on this way of fitting it, not a proof over every way).

Writes ``OUT/seedS.json`` per seed (reused when finished with the same settings) and
``OUT/imitation.md``.
"""

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
GOAL = (95.0, 90.0)
ROOMS = {"uniform": "uniformly", "pairs": "with each room in proportion to its (start, target) pairs"}
SCHEDULES = {"constant": "constant learning rate", "cosine": "learning rate decayed to 0 by a cosine over the samples"}
#: Kept runs from before the evaluation's one thread was undone for training are not reused.
THREADS_RESTORED = True


def run_seed(files, seed: int, samples: int, batch: int, lr: float, eval_every: int, options=None,
             episodes=(200, 1000), echo=print, rooms: str = "uniform", schedule: str = "constant",
             share: int = 1, minutes: float | None = None, localise: float = 0.0, until_goal: bool = False) -> dict:
    import torch

    from gridnav.env import load_environments
    from merlin.config import config_with_options
    from merlin.evaluate import evaluate_policy
    from merlin.models import build_model, parameter_count
    from merlin.pretrain import imitation_optimizer, imitation_step, localiser, pair_sampler, schedule_lr

    torch.manual_seed(seed)
    config = config_with_options(ROOT / "configs" / "random-targets.toml",
                                 {"data": files, "seed": seed} | (options or {}))
    environments = load_environments(files, config.image_size)
    model = build_model(config, len(files))
    head = localiser(model, environments) if localise > 0 else None
    optimizer = imitation_optimizer(model, lr, head)
    draw = pair_sampler(environments, batch, np.random.default_rng(seed), rooms, share)

    def frozen(episodes, greedy=False, detail=False):
        model.eval()
        report = evaluate_policy(model, files, image_size=config.image_size, max_steps=config.max_steps,
                                 episodes=episodes, seed=seed, environments=environments, greedy=greedy)
        model.train()
        rooms = {e["env"]: round(e["success_pct"], 1) for e in report["environments"]}
        point = {"success_pct": round(report["overall"]["success_pct"], 1), "spl": round(report["overall"]["spl"], 3),
                 "rooms": rooms}
        if detail:  # what the failures are: each room's episode length and success by start-target distance
            point["lengths"] = {e["env"]: round(e["episode_length"], 1) for e in report["environments"]}
            point["by_distance"] = {e["env"]: [(b["distance"], b["episodes"], None if b["success_pct"] is None
                                                else round(b["success_pct"], 1)) for b in e["by_distance"]]
                                    for e in report["environments"]}
        return point

    curve, seconds, updates, seen, goal, final = [], 0.0, 0, 0, None, None
    budget = float("inf") if minutes is None else 60 * minutes
    while seen < samples and seconds < budget and goal is None:
        started = time.perf_counter()
        schedule_lr(optimizer, schedule, lr, seen, samples)
        loss, size = imitation_step(model, optimizer, draw, "cpu", localise, head)
        seconds += time.perf_counter() - started
        updates, seen = updates + 1, seen + size
        if seen // eval_every > (seen - size) // eval_every or seen >= samples or seconds >= budget:
            point = {"samples": seen, "updates": updates, "seconds": round(seconds, 1), "loss": round(loss, 4),
                     **frozen(episodes[0])}
            curve.append(point)
            echo(f"seed {seed}: {seen:,} samples, {updates:,} updates, {seconds:.0f} s: frozen {point['success_pct']}% "
                 f"(rooms {', '.join(f'{v:g}' for v in point['rooms'].values())}), loss {point['loss']}", flush=True)
            if until_goal and met_goal(point):  # confirmed on the final evaluation's episodes before stopping
                final = frozen(episodes[1], detail=True)
                echo(f"seed {seed}: on {episodes[1]:,} episodes {final['success_pct']}% "
                     f"(rooms {', '.join(f'{v:g}' for v in final['rooms'].values())})", flush=True)
                if met_goal(final):
                    goal = {"samples": seen, "updates": updates, "seconds": round(seconds, 1)}
                elif seen < samples and seconds < budget:
                    final = None  # not confirmed: training goes on
    return {"seed": seed, "samples": samples, "minutes": minutes, "seen": seen, "batch": batch, "lr": lr,
            "eval_every": eval_every,
            "threads": THREADS_RESTORED, "rooms": rooms, "schedule": schedule,
            "share": share, "localise": localise, "until_goal": until_goal, "goal": goal,
            "options": options or {}, "parameters": parameter_count(model), "curve": curve,
            "final": final or frozen(episodes[1], detail=True), "greedy": frozen(episodes[1], greedy=True),
            "seconds": round(seconds, 1), "updates": updates}


def met_goal(point) -> bool:
    """The goal of issue 26: overall frozen success >= 95%, every room >= 90%."""
    return point["success_pct"] >= GOAL[0] and min(point["rooms"].values()) >= GOAL[1]


def flops_per_sample(options, n_envs: int) -> float:
    """FLOPs of one training sample here: the policy's forward over both views and the backward
    (``torch.utils.flop_counter``)."""
    import torch
    from torch.utils.flop_counter import FlopCounterMode

    from merlin.config import config_with_options
    from merlin.models import action_loss, build_model

    config = config_with_options(ROOT / "configs" / "random-targets.toml", options or {})
    model, b, s = build_model(config, n_envs), 16, config.image_size
    optimal = torch.zeros(b, 4, dtype=torch.bool)
    optimal[:, 0] = True
    with FlopCounterMode(display=False) as counter:
        out = model(torch.rand(b, 3, s, s), torch.rand(b, 3, s, s), act_only=True)
        action_loss(out["policy"].clamp_min(1e-8).log(), optimal).mean().backward()
    return counter.get_total_flops() / b


def first_at(curve, level: float):
    return next((p for p in curve if p["success_pct"] >= level), None)


def count_text(values) -> str:
    """Counts over the seeds: the count, or 'mean ± 95% half-width' where they differ."""
    from merlin.report import mean_ci

    value = mean_ci(values)
    if value["ci95"] is None or len(set(values)) == 1:
        return f"{value['mean']:,.0f}"
    return f"{value['mean']:,.0f} ± {value['ci95']:,.0f}"


def write_table(out: Path, runs: list[dict]):
    from merlin.report import mean_ci, mean_ci_text

    names = list(runs[0]["final"]["rooms"])
    r0 = runs[0]
    lines = ["# The paper's task with the answers given: supervised imitation of the shortest paths", "",
             f"Written by `python tools/imitation_bound.py --seeds {','.join(str(r['seed']) for r in runs)} "
             f"--samples {r0['samples']} --batch {r0['batch']} --lr {r0['lr']:g}"
             + (f" --minutes {r0['minutes']:g}" if r0.get("minutes") else "")
             + "".join(f" --{k} {r0[k]:g}" if isinstance(r0[k], float) else f" --{k} {r0[k]}"
                       for k, plain in (("rooms", "uniform"), ("schedule", "constant"), ("share", 1), ("localise", 0.0))
                       if r0.get(k, plain) != plain)
             + (" --until-goal" if r0.get("until_goal") else "")
             + "".join(f" --set {k}={v}" for k, v in r0.get("options", {}).items())
             + "`: MERLIN's network "
             f"({r0['parameters']:,} parameters, configs/random-targets.toml) on the four rooms, trained only on the "
             "next-best-action loss of its policy over (start view, target view) pairs drawn "
             f"{ROOMS[r0.get('rooms', 'uniform')]}, "
             f"Adam ({SCHEDULES[r0.get('schedule', 'constant')]}); frozen "
             "evaluations (sampled actions) of 200 episodes during training, the last weights on 1,000. Seconds are "
             "training seconds (evaluations not counted) on this machine's two cores.", "",
             "| seeds | frozen success % (1,000 episodes) | SPL | " + " | ".join(f"{n} %" for n in names)
             + " | samples | updates | training minutes | met the goal |", "|" + " --- |" * (7 + len(names))]
    row = [", ".join(str(r["seed"]) for r in runs), mean_ci_text(mean_ci(r["final"]["success_pct"] for r in runs)),
           mean_ci_text(mean_ci(r["final"]["spl"] for r in runs), 3),
           *(mean_ci_text(mean_ci(r["final"]["rooms"][n] for r in runs)) for n in names),
           count_text([r.get("seen", r["samples"]) for r in runs]), count_text([r["updates"] for r in runs]),
           mean_ci_text(mean_ci(r["seconds"] / 60 for r in runs)),
           f"{sum(met_goal(r['final']) for r in runs)} of {len(runs)}"]
    lines += ["| " + " | ".join(row) + " |", "", "Frozen success (200 episodes) during training, by seed:", "",
              "| samples | " + " | ".join(f"seed {r['seed']}: minutes, success %" for r in runs) + " |",
              "|" + " --- |" * (1 + len(runs))]
    for i in range(max(len(r["curve"]) for r in runs)):  # with --minutes the seeds' last points differ
        label = next(r["curve"][i]["samples"] for r in runs if i < len(r["curve"]))
        cells = []
        for r in runs:
            p = r["curve"][i] if i < len(r["curve"]) else None
            cells.append("" if p is None else f"{p['seconds'] / 60:.1f}, {p['success_pct']:.1f}"
                         + (f" (at {p['samples']:,})" if abs(p["samples"] - label) > 0.01 * label else ""))
        lines.append(f"| {label:,} | " + " | ".join(cells) + " |")
    from bench_train import matmul_rate

    flops, peak = flops_per_sample(r0.get("options"), len(names)), matmul_rate()
    rates = [r.get("seen", r["samples"]) / max(r["seconds"], 0.1) for r in runs]  # seconds are rounded to 0.1
    lines.append(f"\nThroughput: {min(rates):,.0f}–{max(rates):,.0f} samples/s over the seeds, at "
                 f"{flops / 1e6:.1f} MFLOP a sample (forward over both views and backward): "
                 f"{min(rates) * flops / 1e9:.0f}–{max(rates) * flops / 1e9:.0f} GFLOP/s, "
                 f"{min(rates) * flops / peak:.0%}–{max(rates) * flops / peak:.0%} of the large-matmul rate "
                 f"measured when this table was written ({peak / 1e9:.0f} GFLOP/s)."
                 + ("" if r0.get("share", 1) == 1 else
                    f" With --share {r0['share']} the CNN runs on about 2/{r0['share']} views a sample, not 2, so "
                    "these GFLOP/s count FLOPs that were not spent: the samples/s are the measure."))
    for level in (50.0, 80.0, 90.0, 95.0):
        reached = [first_at(r["curve"], level) for r in runs]
        text = ", ".join("not reached" if p is None else f"{p['samples']:,} samples ({p['seconds'] / 60:.1f} min)"
                         for p in reached)
        lines.append(f"\nFirst evaluation at >= {level:g}%: {text}.")
    if r0.get("until_goal"):
        text = ", ".join(f"seed {r['seed']}: " + ("not within the budget" if r["goal"] is None else
                         f"{r['goal']['samples']:,} samples, {r['goal']['updates']:,} updates, "
                         f"{r['goal']['seconds'] / 60:.1f} min") for r in runs)
        lines.append(f"\nMet the goal (>= {GOAL[0]:g}% on 1,000 episodes, every room >= {GOAL[1]:g}%; checked on "
                     f"1,000 episodes after each evaluation of 200 that met it; training stops there): {text}.")
    if all("greedy" in r for r in runs):
        lines += ["", "The same last weights with greedy actions (the most probable action each step; 1,000 "
                  "episodes), beside sampled:", "",
                  "| seed | sampled % | greedy % | " + " | ".join(f"{n} greedy %" for n in names) + " |",
                  "|" + " --- |" * (3 + len(names))]
        lines += [f"| {r['seed']} | {r['final']['success_pct']:.1f} | {r['greedy']['success_pct']:.1f} | "
                  + " | ".join(f"{r['greedy']['rooms'][n]:.1f}" for n in names) + " |" for r in runs]
    if all("by_distance" in r["final"] for r in runs):
        lines += ["", "Sampled success % (episodes) of the last weights by start–target shortest path, per room and "
                  "seed; mean episode length in the header:", "",
                  "| distance | " + " | ".join(f"seed {r['seed']} {n} ({r['final']['lengths'][n]:.0f} steps)"
                                              for r in runs for n in names) + " |",
                  "|" + " --- |" * (1 + len(runs) * len(names))]
        for k, (label, *_) in enumerate(runs[0]["final"]["by_distance"][names[0]]):
            cells = [r["final"]["by_distance"][n][k] for r in runs for n in names]
            lines.append(f"| {label} | " + " | ".join("–" if c[1] == 0 else f"{c[2]:.1f} ({c[1]})" for c in cells)
                         + " |")
    (out / "imitation.md").write_text("\n".join(lines) + "\n")
    print((out / "imitation.md").read_text())


def set_options(parser, items) -> dict:
    """``--set OPTION=VALUE`` items as options: numbers and true/false as JSON reads them, the
    rest as text."""
    options = {}
    for item in items:
        key, _, value = item.partition("=")
        if not value:
            parser.error(f"--set {item}: expected OPTION=VALUE")
        try:
            options[key] = json.loads(value)
        except json.JSONDecodeError:
            options[key] = value
    return options


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "learners" / "imitation")
    parser.add_argument("--seeds", default="0,1,2")
    parser.add_argument("--samples", type=int, default=2_600_000)
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--lr", type=float, default=1e-3)
    parser.add_argument("--eval-every", type=int, default=200_000)
    parser.add_argument("--rooms", choices=tuple(ROOMS), default="uniform",
                        help="a pair's room: uniformly, or in proportion to its (start, target) pairs")
    parser.add_argument("--localise", type=float, default=0.0,
                        help="weight of a loss naming each view's state from the CNN's output (0: none)")
    parser.add_argument("--minutes", type=float, help="end each seed after this many minutes of training")
    parser.add_argument("--until-goal", action="store_true",
                        help="stop a seed once its frozen weights meet the goal (>= 95%% on 1,000 episodes, "
                             "every room >= 90%%), checked after each evaluation that meets it on 200")
    parser.add_argument("--share", type=int, default=1,
                        help="pairs per drawn view: each start view with K targets, each target with K starts")
    parser.add_argument("--schedule", choices=tuple(SCHEDULES), default="constant",
                        help="Adam's learning rate: constant, or decayed to 0 by a cosine over --samples")
    parser.add_argument("--set", action="append", default=[], metavar="OPTION=VALUE",
                        help="a training option of the network over the recipe's, e.g. hidden=256 (repeatable)")
    parser.add_argument("--data", type=Path, default=ROOT / "runs" / "bench_train_data")
    args = parser.parse_args()
    if args.share < 1:
        parser.error(f"--share {args.share}: expected 1 or more pairs per view")
    options = set_options(parser, args.set)
    from bench_train import four_rooms

    files = four_rooms(args.data, echo=lambda *_: None)
    args.out.mkdir(parents=True, exist_ok=True)
    runs = []
    for seed in (int(s) for s in args.seeds.split(",")):
        path = args.out / f"seed{seed}.json"
        settings = {"samples": args.samples, "batch": args.batch, "lr": args.lr, "eval_every": args.eval_every,
                    "options": options, "threads": THREADS_RESTORED, "rooms": args.rooms, "schedule": args.schedule,
                    "share": args.share, "minutes": args.minutes, "localise": args.localise,
                    "until_goal": args.until_goal}
        kept = json.loads(path.read_text()) if path.exists() else None
        # what runs written before these options did
        plain = {"rooms": "uniform", "schedule": "constant", "share": 1, "minutes": None, "localise": 0.0,
                 "until_goal": False}
        if kept is None or any(kept.get(k, plain.get(k, {})) != v for k, v in settings.items()):
            kept = run_seed(files, seed, args.samples, args.batch, args.lr, args.eval_every, options,
                            rooms=args.rooms, schedule=args.schedule, share=args.share, minutes=args.minutes,
                            localise=args.localise, until_goal=args.until_goal)
            tmp = path.with_suffix(".partial")
            tmp.write_text(json.dumps(kept, indent=1) + "\n")
            tmp.replace(path)
        runs.append(kept)
    write_table(args.out, runs)


if __name__ == "__main__":
    main()

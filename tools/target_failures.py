"""Where a run's failed episodes go: success by how alike the target's view is to another
state's, and where the failures end.

    python tools/target_failures.py RUN [RUN ...] [--episodes 8000] [--seed 0]
                                    [--out results/learners/target-failures.md]
    python tools/target_failures.py --rewrite [--out ...]   # the Markdown again from the JSON

Each run's last weights are evaluated as ``gridnav evaluate`` does (sampled actions, its
training files, episodes split equally over the rooms, ``--seed``), with every episode's
start, target and last state kept. Per room, the episodes are grouped by the target's
aliasing — the mean squared pixel difference (0–1, at the run's input size) between the
target's view 0 and the nearest other state's view 0, in the classes of
``tools/view_aliasing.py``: 0 (the same pixels), below 1e-4, below 1e-3, the rest — and
each group's success and share of the room's failures are given, and the three classes below
1e-3 together ("look-alike targets") beside the rest. For the failed episodes
(truncated at ``max_steps``), where they ended: at a state whose view 0 is within 1e-3 of
the target's (a look-alike of the target), within 2 actions of the target, or elsewhere.

A description of one set of weights, not an ablation: it says which targets the failures
fall on, not why. Writes ``--out`` (Markdown) and the same figures as JSON beside it.
"""

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))

from view_aliasing import THRESHOLDS, target_distances  # noqa: E402  (tools/ is on the path from here)

#: The target classes, by the distance to the nearest other state's view 0: (name, below).
CLASSES = (("identical", 0.0), ("below 1e-4", THRESHOLDS[0]), ("below 1e-3", THRESHOLDS[1]), ("the rest", np.inf))
#: A failed episode ended "at a look-alike" when its last state's view 0 is this close to the target's.
LOOK_ALIKE = THRESHOLDS[1]
#: ... or "near the target" when its last state is at most this many actions from the target.
NEAR = 2


def target_class(nearest: float) -> str:
    """The name of the :data:`CLASSES` entry of a target whose nearest other view 0 is ``nearest`` away."""
    if nearest == 0:
        return CLASSES[0][0]
    return next(name for name, below in CLASSES[1:] if nearest < below)


def room_failures(environment, episodes) -> dict:
    """The figures of the module's docstring for one room's ``episodes``
    (rows of ``[start, target, last, success, steps, shortest]``)."""
    d = target_distances(environment)
    nearest = d.min(1)
    rows = np.array(episodes, dtype=np.int64)
    target, last, success = rows[:, 1], rows[:, 2], rows[:, 3].astype(bool)
    classes = np.array([target_class(nearest[t]) for t in target])
    failures = int((~success).sum())
    groups = []
    for name, _ in CLASSES:
        member = classes == name
        groups.append({"class": name, "targets": int(sum(target_class(x) == name for x in nearest)),
                       "episodes": int(member.sum()),
                       "success_pct": 100 * float(success[member].mean()) if member.any() else None,
                       "failures": int((member & ~success).sum())})
    failed = ~success
    look_alike = d[last[failed], target[failed]] < LOOK_ALIKE
    graph = environment.shortest_path[last[failed], target[failed]]
    near = ~look_alike & (graph >= 0) & (graph <= NEAR)
    return {"room": environment.name, "episodes": len(rows), "success_pct": 100 * float(success.mean()),
            "failures": failures, "classes": groups,
            "ended": {"at a look-alike of the target": int(look_alike.sum()),
                      f"within {NEAR} actions of the target": int(near.sum()),
                      "elsewhere": int(failures - look_alike.sum() - near.sum())}}


def run_failures(run: Path, episodes: int, seed: int) -> dict:
    """Evaluate ``run``'s last weights with every episode kept; per room, :func:`room_failures`."""
    from gridnav.env import load_environments
    from merlin.evaluate import evaluate_policy, load_run

    config, model, step = load_run(run)
    environments = load_environments(config.data, config.image_size, targets=config.targets)
    report = evaluate_policy(model, config.data, image_size=config.image_size, max_steps=config.max_steps,
                             rewards=config.rewards(shaped=False), episodes=episodes, seed=seed,
                             environments=environments, per_episode=True)
    return {"run": str(run), "steps": step, "seed": seed, "episodes": episodes,
            "success_pct": report["overall"]["success_pct"],
            "rooms": [room_failures(e, r["each_episode"]) for e, r in zip(environments, report["environments"])]}


def look_alike(room: dict) -> dict:
    """The classes below 1e-3 together: targets, episodes, success % (None without episodes), failures."""
    groups = room["classes"][:3]
    episodes, failures = sum(g["episodes"] for g in groups), sum(g["failures"] for g in groups)
    return {"targets": sum(g["targets"] for g in groups), "episodes": episodes, "failures": failures,
            "success_pct": 100 * (episodes - failures) / episodes if episodes else None}


def markdown(runs: list[dict], command: str) -> str:
    def rate(value):
        return "–" if value is None else f"{value:.1f}"

    lines = ["# Where the failed episodes go", "", f"Written by `{command}` (sampled actions; each run's "
             "last weights, its training files, episodes split equally over the rooms). Target classes: the "
             "mean squared pixel difference (0–1) from the target's view 0 to the nearest other state's view 0; "
             "look-alike targets: the three classes below 1e-3 together.",
             "", "| run | room | episodes | success % | look-alike targets: targets, episodes, success % | the rest: "
             "targets, episodes, success % | failures | on look-alike targets | "
             + " | ".join(f"{name}: targets, episodes, success %" for name, _ in CLASSES[:3])
             + " | ended at a look-alike | ended near the target | elsewhere |",
             "|" + " --- |" * 14]
    for r in runs:
        for room in r["rooms"]:
            alike, rest = look_alike(room), room["classes"][3]
            share = (f"{alike['failures']} ({100 * alike['failures'] / room['failures']:.0f}%)"
                     if room["failures"] else "0")
            cells = [f"{g['targets']}, {g['episodes']}, {rate(g['success_pct'])}" for g in room["classes"][:3]]
            lines.append(f"| {Path(r['run']).name} | {room['room']} | {room['episodes']} | {room['success_pct']:.1f} | "
                         f"{alike['targets']}, {alike['episodes']}, {rate(alike['success_pct'])} | "
                         f"{rest['targets']}, {rest['episodes']}, {rate(rest['success_pct'])} | {room['failures']} | "
                         f"{share} | " + " | ".join(cells) + " | " + " | ".join(map(str, room["ended"].values()))
                         + " |")
    return "\n".join(lines) + "\n"


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="*", type=Path)
    parser.add_argument("--rewrite", action="store_true", help="write the Markdown again from --out's JSON")
    parser.add_argument("--episodes", type=int, default=8000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "learners" / "target-failures.md")
    args = parser.parse_args()
    from gridnav.outputs import atomic_output

    if args.rewrite:
        kept = json.loads(args.out.with_suffix(".json").read_text())
        runs, command = kept["runs"], kept["command"]
    elif not args.runs:
        parser.error("name the runs to evaluate, or --rewrite")
    else:
        runs = [run_failures(run, args.episodes, args.seed) for run in args.runs]
        command = "python tools/target_failures.py " + " ".join(
            str(r.resolve().relative_to(ROOT)) if r.resolve().is_relative_to(ROOT) else str(r)
            for r in args.runs) + f" --episodes {args.episodes} --seed {args.seed}"
        with atomic_output(args.out.with_suffix(".json")) as tmp:
            tmp.write_text(json.dumps({"command": command, "runs": runs}, indent=1) + "\n")
    text = markdown(runs, command)
    with atomic_output(args.out) as tmp:
        tmp.write_text(text)
    print(text)


if __name__ == "__main__":
    main()

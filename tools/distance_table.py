"""Success by start–target distance, rows of an experiment side by side, as Markdown.

    python tools/distance_table.py results/random-targets-4rooms/ablation.json --env kitchen

Reads the report that ``gridnav experiment ablation`` (``ablation.json``) or ``gridnav
experiment table`` (``table.json``) wrote, and prints for each row (its label) the success %
of the final evaluation in each bin of the start–target shortest path
(``merlin.evaluate.DISTANCE_BINS``), mean ± 95% CI over the row's runs (Student's t,
``merlin.ablation.mean_ci``). ``--env``: one environment by name, or ``overall`` (the
default: the episodes of every environment pooled); ``--greedy``: the greedy evaluation (an
ablation's; a table has only sampled actions). A run is evaluated with its own seed, so the
runs of one seed share their starts and targets (a bin's episode count is the same across
the rows) and the runs of other seeds do not: the header gives a bin's count, or its
range over the runs where the seeds differ. ``--out FILE``: also write the table there,
headed by the command.
"""

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _report(run: dict, greedy: bool) -> dict | None:
    """A run's final evaluation: an ablation keeps ``sampled`` and ``greedy``, a table ``evaluation``."""
    if greedy:
        return run.get("greedy")
    return run.get("sampled") or run.get("evaluation")


def _bins(report: dict, env: str) -> list | None:
    if env == "overall":
        return report["overall"].get("by_distance")
    for environment in report["environments"]:
        if environment["env"] == env:
            return environment.get("by_distance")
    names = ", ".join(e["env"] for e in report["environments"])
    sys.exit(f"no environment {env!r} in the report; it has {names} (or overall)")


def main(argv=None):
    from merlin.ablation import mean_ci
    from merlin.evaluate import DISTANCE_BINS, markdown

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("report", type=Path, help="ablation.json or table.json")
    parser.add_argument("--env", default="overall", help="an environment's name, or overall (pooled)")
    parser.add_argument("--greedy", action="store_true", help="the greedy evaluation instead of sampled actions")
    parser.add_argument("--out", type=Path, help="also write the table to this file")
    args = parser.parse_args(argv)
    try:
        runs = json.loads(args.report.read_text())["runs"]
    except (OSError, ValueError, KeyError) as error:
        sys.exit(f"{args.report}: not an experiment report with runs ({error}); "
                 f"pass the ablation.json or table.json that gridnav experiment wrote")
    rows = {}
    for run in runs:
        report = _report(run, args.greedy)
        if report is None or run.get("run") is None:  # the random walk has no run; a table has no greedy
            continue
        bins = _bins(report, args.env)
        if bins is None:
            sys.exit(f"{args.report}: {run['label']} seed {run['seed']} was evaluated before the distance breakdown; "
                     f"run the same gridnav experiment command again (it makes such kept evaluations again)")
        rows.setdefault(run["label"], []).append(bins)
    if not rows:
        sys.exit(f"{args.report}: no run with a{' greedy' if args.greedy else ''} evaluation")
    first = next(iter(rows.values()))[0]
    policy = "greedy" if args.greedy else "sampled"

    def count(k):
        counts = sorted({bins[k]["episodes"] for per_run in rows.values() for bins in per_run})
        return f"{counts[0]} ep." if len(counts) == 1 else f"{counts[0]}–{counts[-1]} ep. by seed"

    header = [f"reach goal % by shortest path, {args.env}, {policy}"] + [
        f"{b['distance']} ({count(k)})" for k, b in enumerate(first)]
    lines = []
    for label, per_run in rows.items():
        cells = [f"{label} ({len(per_run)} run{'s' * (len(per_run) != 1)})"]
        for k in range(len(DISTANCE_BINS)):
            stat = mean_ci([bins[k]["success_pct"] for bins in per_run if bins[k]["episodes"]])
            if stat is None:
                cells.append("–")
            else:
                cells.append(f"{stat['mean']:.1f}" + ("" if stat["ci95"] is None else f" ± {stat['ci95']:.1f}"))
        lines.append(dict(zip(header, cells)))
    text = markdown(header, lines)
    if args.out:
        command = " ".join(["python tools/distance_table.py", str(args.report)]
                           + (["--env", args.env] if args.env != "overall" else []) + (["--greedy"] * args.greedy))
        args.out.write_text(f"Written by `{command}`.\n\n{text}")
    print(text, end="")


if __name__ == "__main__":
    main()

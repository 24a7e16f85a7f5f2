"""Training-episode success against frozen success of resumed runs (probes), as Markdown.

    python tools/probe_table.py RUN... [--skip 50000]

For each run folder (a run resumed from a copy of another, as the probes in results/README.md
are): each room's rolling success over its training episodes, averaged over the metrics rows
logged at least ``--skip`` env steps after the step it was resumed from (so the rolling window
holds only the probe's own episodes), beside the frozen weights' success in the run's
``evaluation.json`` (``gridnav evaluate RUN``), and the gap between the two.
"""

import argparse
import csv
import json
from pathlib import Path


def probe(run: Path, skip: int) -> dict:
    summary = json.loads((run / "summary.json").read_text())
    start = (summary.get("resumed_from_step") or 0) + skip
    training: dict[str, list[float]] = {}
    with open(run / "metrics.csv", newline="") as stream:
        for row in csv.DictReader(stream):
            if int(row["step"]) >= start:
                training.setdefault(row["env_name"], []).append(100 * float(row["rolling_success"]))
    if not training:
        raise SystemExit(f"{run}: no metrics rows {skip} steps after the step it was resumed from")
    frozen = {e["env"]: e["success_pct"] for e in json.loads((run / "evaluation.json").read_text())["environments"]}
    rooms = {name: (sum(v) / len(v), frozen[name]) for name, v in training.items()}
    overall = (sum(t for t, _ in rooms.values()) / len(rooms), sum(f for _, f in rooms.values()) / len(rooms))
    return {"rooms": rooms, "overall": overall, "rows": min(len(v) for v in training.values())}


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--skip", type=int, default=50000, help="env steps after the resume left out")
    args = parser.parse_args()
    results = [(run, probe(run, args.skip)) for run in args.runs]
    rooms = list(results[0][1]["rooms"])
    print("| run | " + " | ".join(f"{r}: training | {r}: frozen | {r}: gap" for r in rooms)
          + " | all rooms: training | all rooms: frozen |")
    print("| --- |" + " --- |" * (3 * len(rooms) + 2))
    for run, result in results:
        cells = [f"{t:.1f}% | {f:.1f}% | {t - f:.1f}" for t, f in (result["rooms"][r] for r in rooms)]
        print(f"| {run.name} | " + " | ".join(cells)
              + f" | {result['overall'][0]:.1f}% | {result['overall'][1]:.1f}% |")


if __name__ == "__main__":
    main()

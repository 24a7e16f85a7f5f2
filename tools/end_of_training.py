"""How every run of an ablation report ended its training, read from each run's own
``config.json`` and ``summary.json`` (:func:`merlin.ablation.end_of_training`): the budget,
learner, schedule and finishing phase of every run, and whether they are the same for all.
Written as ``end.md`` and ``end.json`` beside the report.

    python tools/end_of_training.py results/random-targets-4rooms/ablation.json [...]

``gridnav experiment ablation`` writes the same section into ``ablation.md`` itself; this
makes it for reports written before it did. Run from anywhere: the reports' run folders
are relative to the project root.
"""

import argparse
import json
import os
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("reports", nargs="+", type=Path)
    args = parser.parse_args()
    from merlin.ablation import end_of_training

    reports = [path.resolve() for path in args.reports]
    os.chdir(ROOT)
    for path in reports:
        report = json.loads(path.read_text())
        if not (report.get("runs") and "sampled" in report["runs"][0]):
            parser.error(f"{path}: not an ablation.json (written by gridnav experiment ablation)")
        end, text = end_of_training(report["runs"])
        source = path.relative_to(ROOT) if path.is_relative_to(ROOT) else path
        (path.parent / "end.md").write_text(f"Written by `python tools/end_of_training.py {source}`.\n\n{text}")
        (path.parent / "end.json").write_text(json.dumps({"report": str(source)} | end, indent=1) + "\n")
        print(f"{path.parent / 'end.md'}:\n{text}")


if __name__ == "__main__":
    main()

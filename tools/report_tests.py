"""The tests of ``gridnav experiment`` (``merlin.stats``) on reports already written: for each
``table.json``, ``ablation.json`` or ``noise.json`` given, every model against MERLIN (the
first row of an ablation or noise figure) on the primary metrics, from the report's own runs
and their committed ``evaluations.csv``; written as ``tests.md`` and ``tests.json`` beside the
report.

    python tools/report_tests.py results/random-targets-4rooms/ablation.json [...]
    python tools/report_tests.py --reference "Joint Expert" results/ablation-2rooms/ablation.json

``--reference LABEL`` tests every row of an ablation against that row instead (written as
``tests-vs-LABEL.md`` / ``.json``).

Run from anywhere: the reports' run folders are relative to the project root. Reports written
since the tests were added carry the same section already; this makes it for the older ones.
"""

import argparse
import json
import os
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("reports", nargs="+", type=Path)
    parser.add_argument("--reference", help="an ablation's row to test the others against (default: the first)")
    args = parser.parse_args()
    from merlin.ablation import ablation_tests
    from merlin.experiment import table_tests
    from merlin.noise import noise_tests

    reports = [path.resolve() for path in args.reports]
    os.chdir(ROOT)
    for path in reports:
        report = json.loads(path.read_text())
        if "per_run" in (report.get("rows") or [{}])[0]:  # a noise.json
            tests, text = noise_tests(report["rows"])
        else:
            runs = report["runs"]
            if args.reference and not (runs and "sampled" in runs[0]):
                parser.error(f"{path}: --reference is for an ablation.json")
            if args.reference and args.reference not in {r["label"] for r in runs}:
                parser.error(f"{path}: no row {args.reference!r}")
            tests, text = ablation_tests(runs, args.reference) if runs and "sampled" in runs[0] else table_tests(runs)
        source = path.relative_to(ROOT) if path.is_relative_to(ROOT) else path
        option = f'--reference "{args.reference}" ' if args.reference else ""
        stem = "tests" + (f"-vs-{re.sub('[^a-z0-9]+', '-', args.reference.lower()).strip('-')}"
                          if args.reference else "")
        note = (f"Written by `python tools/report_tests.py {option}{source}` from that report's runs (their final "
                "evaluations and evaluations.csv).\n\n")
        (path.parent / f"{stem}.md").write_text(note + (text or "No two models with two runs or more.\n"))
        (path.parent / f"{stem}.json").write_text(json.dumps({"report": str(source), "tests": tests}, indent=1) + "\n")
        print(f"{path.parent / f'{stem}.md'}:\n{text}")


if __name__ == "__main__":
    main()

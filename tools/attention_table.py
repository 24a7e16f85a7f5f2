"""MERLIN's attention per room, from committed evaluation reports, as Markdown.

    python tools/attention_table.py [--out FILE.md] results/random-targets-4rooms/ablation.json \\
        "LABEL=RUN/evaluations/KEY.json" ...

An argument is an experiment report (``ablation.json`` or ``table.json``: every run whose
final, sampled evaluation has the attention, i.e. MERLIN's, one row per run and room) or
``LABEL=FILE``, one evaluation that ``gridnav`` kept in a run folder (``RUN/evaluations/``:
its key says on which files and options). A cell is an expert's mean attention weight over
every step of the room's evaluation episodes and, in brackets, the share of those steps it
weighs most (its first choice), as ``gridnav evaluate`` reports them. Beside each row, the
largest first-choice share, which is near 100% only where one expert is the room's.
"""

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def rows_of(argument: str) -> list[tuple[str, dict]]:
    """(row label, environment report) of every room of every evaluation the argument names."""
    label, _, path = argument.rpartition("=")
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError) as error:
        sys.exit(f"{path}: not a JSON report ({error})")
    if "runs" in data:  # an experiment report: its runs' sampled evaluations
        reports = [(f"{r['label']}, seed {r['seed']}", r.get("sampled") or r.get("evaluation")) for r in data["runs"]]
    elif "report" in data:  # a kept evaluation
        reports = [(label or Path(path).parent.parent.name, data["report"])]
    else:
        sys.exit(f"{path}: neither an experiment report (runs) nor a kept evaluation (report)")
    rows = [(f"{name}, {e['env']}", e) for name, report in reports if report
            for e in report["environments"] if e.get("attention")]
    if not rows:
        sys.exit(f"{path}: no evaluation with MERLIN's attention (made before gridnav reported it, or no MERLIN run)")
    return rows


def main(argv=None):
    from merlin.evaluate import markdown

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("reports", nargs="+", help="REPORT.json or LABEL=RUN/evaluations/KEY.json")
    parser.add_argument("--out", type=Path, help="also write the table to this file, headed by the command")
    args = parser.parse_args(argv)
    rows = [row for argument in args.reports for row in rows_of(argument)]
    experts = max(len(e["attention"]["mean_weight"]) for _, e in rows)
    header = ["mean weight (first choice)"] + [f"expert {k + 1}" for k in range(experts)] + ["largest first choice"]
    lines = []
    for name, e in rows:
        weight, first = e["attention"]["mean_weight"], e["attention"]["first_choice_pct"]
        cells = [f"{w:.2f} ({f:.0f}%)" for w, f in zip(weight, first)] + ["–"] * (experts - len(weight))
        lines.append(dict(zip(header, [name, *cells, f"{max(first):.0f}%"])))
    text = markdown(header, lines)
    if args.out:
        quoted = " ".join(f'"{a}"' if " " in a else a for a in args.reports)
        args.out.write_text(f"Written by `python tools/attention_table.py {quoted}`.\n\n{text}")
    print(text, end="")


if __name__ == "__main__":
    main()

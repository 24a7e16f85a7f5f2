"""Frozen-weights success at equal env steps, groups of runs side by side, as Markdown.

    python tools/frozen_table.py [--out FILE.md] "MERLIN=results/random-targets-4rooms/runs/merlin_seed*" ...

Each argument is a label and a glob of run folders trained with ``--eval-every`` (each with
``evaluations.csv``, as ``gridnav train`` writes it). A run's frozen evaluations fall at the
multiples of its ``eval_every`` (column k: the evaluation nearest k·eval_every; runs resumed
by older versions of the trainer evaluated off that grid); a cell
is the success averaged over the evaluated environments, mean ± 95% CI over the group's runs
that reached that column (Student's t, ``merlin.ablation.mean_ci``), with the number of runs
when some had stopped before it (a run stopped at convergence has no later evaluations).
Training-episode success is not in it: on random targets it overstates what the weights do.

Below the table, the tests: at each column, the first group against each other one
(``merlin.stats.compare``: the difference of the means with Welch's p, and the exact
permutation test's p; "sep." where Welch's p < 0.05). The columns reuse the same runs, so
they are not independent tests. ``--out`` writes the lot to a file, headed by the command.
"""

import glob
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def frozen_success(run: Path) -> dict[int, float]:
    """{column k: mean success % over the environments} of the run's frozen evaluations."""
    from merlin.report import frozen_curve

    every = json.loads((run / "config.json").read_text()).get("eval_every") or 0
    steps, success = frozen_curve(run) if every else ([], [])
    return {round(step / every): 100 * value for step, value in zip(steps, success)}


def _cell(values, runs: int) -> str:
    from merlin.ablation import mean_ci, mean_ci_text

    text = mean_ci_text(mean_ci(values))
    return text if len(values) in (0, runs) else f"{text} ({len(values)}/{runs})"


def _test_cell(a, b) -> str:
    from merlin.stats import compare

    result = compare(a, b)
    if result["welch"] is None or result["welch"]["p"] is None:  # one run, or no spread: untested
        return "–"
    w, perm = result["welch"], result["permutation"]
    mark = " sep." if result["verdict"].startswith("separated") else ""
    return f"{w['difference']:+.1f}, p {w['p']:.3f} / {perm['p']:.2f}{mark}"


def main(arguments):
    from merlin.evaluate import markdown

    out = None
    if arguments[:1] == ["--out"] and len(arguments) > 1:
        out, arguments = Path(arguments[1]), arguments[2:]
    if not arguments or any("=" not in a for a in arguments):
        sys.exit(__doc__)
    command = "python tools/frozen_table.py " + " ".join(f'"{a}"' for a in arguments)
    groups, every = [], set()
    for argument in arguments:
        label, pattern = argument.split("=", 1)
        runs = [Path(d) for d in sorted(glob.glob(pattern)) if (Path(d) / "config.json").is_file()]
        evaluated = [(run, curve) for run in runs if (curve := frozen_success(run))]  # not yet: left out
        if not evaluated:
            sys.exit(f"{pattern}: no run folder with frozen evaluations (trained with --eval-every)")
        every |= {json.loads((run / "config.json").read_text())["eval_every"] for run, _ in evaluated}
        curves = [curve for _, curve in evaluated]
        groups.append((label, curves))
    if len(every) != 1:
        sys.exit(f"the runs evaluate at different intervals ({sorted(every)} env steps): columns would not match")
    (every,) = every
    columns = sorted({k for _, curves in groups for curve in curves for k in curve})
    header = ["frozen success %, mean over rooms"] + [f"{k * every:,} steps" for k in columns]
    rows = [[f"{label} ({len(curves)} run{'s' * (len(curves) != 1)})"]
            + [_cell([c[k] for c in curves if k in c], len(curves)) for k in columns] for label, curves in groups]
    text = markdown(header, [dict(zip(header, row)) for row in rows])
    (first, reference), others = groups[0], groups[1:]
    if others:
        test_header = [f"{first} − ...: Δ, Welch p / permutation p"] + header[1:]
        test_rows = [[label] + [_test_cell([c[k] for c in reference if k in c], [c[k] for c in curves if k in c])
                                for k in columns] for label, curves in others]
        text += ("\nTests at each column, two-sided (Welch's t; the exact permutation test over the runs, whose "
                 "smallest p is 0.1 with three runs a side); \"sep.\": Welch's p < 0.05. The columns reuse the same "
                 "runs: not independent tests.\n\n"
                 + markdown(test_header, [dict(zip(test_header, r)) for r in test_rows]))
    if out:
        out.write_text(f"Written by `{command}`.\n\n{text}")
    print(text, end="")

if __name__ == "__main__":
    main(sys.argv[1:])

"""Convergence of groups of training runs, mean ± 95% CI over each group's seeds, as Markdown.

    python tools/runs_table.py "LABEL=results/updates/runs/constant_seed*" ...

Each argument is a label and a glob of run folders (each with ``summary.json``, as ``gridnav
train`` writes it). Per group: runs and how many converged; over those, env steps,
optimiser updates and wall time to convergence (the run's time scaled to its convergence
step); the training rate of all of them. Student's t interval (``merlin.ablation.mean_ci``).
"""

import glob
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _text(stat, digits=0) -> str:
    if stat is None:
        return "–"
    text = f"{stat['mean']:,.{digits}f}"
    return text if stat["ci95"] is None else f"{text} ± {stat['ci95']:,.{digits}f}"


def main(arguments):
    from merlin.ablation import mean_ci

    if not arguments or any("=" not in a for a in arguments):
        sys.exit(__doc__)
    print("| setting | runs | converged | env steps to convergence | updates to convergence "
          "| wall time to convergence (s) | env steps/s | each run's convergence step |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for argument in arguments:
        label, pattern = argument.split("=", 1)
        runs = [json.loads((Path(d) / "summary.json").read_text()) for d in sorted(glob.glob(pattern))
                if (Path(d) / "summary.json").is_file()]
        if not runs:
            sys.exit(f"{pattern}: no run folder with a summary.json")
        converged = [r for r in runs if r["converged"]]
        steps = mean_ci([r["converged"]["step"] for r in converged])
        updates = mean_ci([r["converged"].get("updates") for r in converged])
        seconds = mean_ci([r["seconds"] * r["converged"]["step"] / max(1, r["steps"]) for r in converged])
        each = ", ".join(f"{r['converged']['step']:,}" if r["converged"] else "not converged" for r in runs)
        print(f"| {label} | {len(runs)} | {len(converged)}/{len(runs)} | {_text(steps)} | {_text(updates)} "
              f"| {_text(seconds)} | {_text(mean_ci([r['steps_per_s'] for r in runs]))} | {each} |")


if __name__ == "__main__":
    main(sys.argv[1:])

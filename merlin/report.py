"""The experiments' reports, the parts that need no torch (numpy; matplotlib for the plots):
figures over seeds (the mean and its 95% confidence interval, Student's t, and their text),
Markdown tables, the table files every experiment writes (``.md``, ``.csv``, ``.json``
together), and learning curves read from run folders (``metrics.csv``, ``evaluations.csv``).
"""

import csv
import json
import math
from pathlib import Path

import numpy as np

from gridnav.outputs import atomic_output, atomic_outputs

# two-sided 95% quantiles of Student's t for 1..30 degrees of freedom
_T95 = (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145, 2.131,
        2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042)


def mean_ci(values) -> dict | None:
    """Mean and the half-width of its 95% confidence interval (Student's t; None for one value)."""
    values = [float(v) for v in values if v is not None]
    if not values:
        return None
    n = len(values)
    half = None
    if n > 1:
        t = _T95[n - 2] if n - 1 <= len(_T95) else 1.960
        half = t * float(np.std(values, ddof=1)) / math.sqrt(n)
    return {"mean": float(np.mean(values)), "ci95": half, "n": n}


def mean_ci_text(value, digits=1) -> str:
    """A :func:`mean_ci` figure as text: 'mean ± half-width', the mean alone for one value, '–' for none."""
    if value is None:
        return "–"
    if value["ci95"] is None:
        return f"{value['mean']:.{digits}f}"
    return f"{value['mean']:.{digits}f} ± {value['ci95']:.{digits}f}"


EVALUATIONS = "evaluations.csv"


EVALUATION_COLUMNS = ("step", "updates", "seconds", "env", "env_name", "episodes", "success_pct", "spl",
                      "episode_length")


def markdown(header: list, rows: list) -> str:
    """A Markdown table of ``rows`` (dicts keyed by ``header``)."""
    lines = ["| " + " | ".join(header) + " |", "|" + " --- |" * len(header)]
    return "\n".join(lines + ["| " + " | ".join(row[h] for h in header) + " |" for row in rows]) + "\n"


def write_tables(stem: Path, note: str, header: list, rows: list, payload: dict, more: str = ""):
    """STEM.md (the note, a Markdown table and ``more``), STEM.csv and STEM.json, published together."""
    paths = [stem.with_suffix(suffix) for suffix in (".md", ".csv", ".json")]
    with atomic_outputs(paths) as (md, csv_tmp, json_tmp):
        md.write_text(note + "\n\n" + markdown(header, rows) + (more and "\n" + more))
        with open(csv_tmp, "w", newline="") as stream:
            writer = csv.DictWriter(stream, fieldnames=header)
            writer.writeheader()
            writer.writerows(rows)
        json_tmp.write_text(json.dumps(payload, indent=2))


def write_curves(path: Path, results):
    """Rolling success (mean over a model's training environments) against env steps; beside it,
    where runs made frozen evaluations during training (``--eval-every``), the frozen weights'
    success (mean over the evaluated environments): on random targets the two differ."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    labels = list(dict.fromkeys(r["label"] for r in results if r["run"]))
    colours = label_colours(labels)
    frozen = {id(r): frozen_curve(Path(r["run"])) for r in results if r["run"]}
    panels = [("rolling success (last 100 training episodes)", None, lambda r: _curve(Path(r["run"]) / "metrics.csv"))]
    if any(curve[0] for curve in frozen.values()):
        panels.append(("frozen weights' success (RUN/evaluations.csv)", ".", lambda r: frozen[id(r)]))
    figure, all_axes = plt.subplots(1, len(panels), figsize=(7 * len(panels), 4.2), squeeze=False)
    for axes, (ylabel, marker, curve) in zip(all_axes[0], panels):
        for label in labels:
            for k, r in enumerate(x for x in results if x["label"] == label):
                steps, success = curve(r)
                axes.plot(steps, success, label=label if k == 0 else None, marker=marker, color=colours[label],
                          alpha=0.9 if k == 0 else 0.5)
        axes.set_xlabel("env steps")
        axes.set_ylabel(ylabel)
        axes.set_ylim(0, 1.02)
        axes.grid(alpha=0.3)
        axes.legend(fontsize=8)
    figure.tight_layout()
    with atomic_output(path) as tmp:
        figure.savefig(tmp, format="png", dpi=120)
    plt.close(figure)


def _curve(metrics: Path):
    """(steps, rolling success averaged over the environments) of a run's metrics.csv."""
    return _mean_by_step(metrics, "rolling_success")


def frozen_curve(run: Path):
    """(steps, mean success as a fraction) of the run's frozen evaluations; empty without any."""
    return _mean_by_step(run / EVALUATIONS, "success_pct", 0.01) if (run / EVALUATIONS).is_file() else ([], [])


def frozen_curve_area(run) -> float | None:
    """The area under a run's frozen-evaluation curve as its mean success % over the steps
    evaluated (:func:`merlin.stats.area_under_curve`); None without two evaluations."""
    from .stats import area_under_curve

    steps, success = frozen_curve(Path(run)) if run else ([], [])
    area = area_under_curve(steps, success)
    return None if area is None else 100 * area


def _mean_by_step(path: Path, column: str, scale: float = 1.0):
    """(sorted steps, the mean of ``column`` times ``scale`` over each step's rows) of a CSV file."""
    by_step = {}
    with open(path, newline="") as stream:
        for row in csv.DictReader(stream):
            by_step.setdefault(int(row["step"]), []).append(float(row[column]) * scale)
    steps = sorted(by_step)
    return steps, [float(np.mean(by_step[s])) for s in steps]


#: colours of the rows other than MERLIN, the Joint Expert and the Expert_i, in order of appearance
_OTHERS = ("tab:green", "tab:orange", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan", "black")


def label_colours(labels) -> dict:
    """MERLIN red, the Joint Expert blue, the Expert_i in distinct greys, every other label its
    own colour (matplotlib's cycle would start again at MERLIN's and the Joint Expert's)."""
    colours, others = {}, iter(_OTHERS * (1 + len(labels) // len(_OTHERS)))
    for label in labels:
        if label == "MERLIN":
            colours[label] = "tab:red"
        elif label == "Joint Expert":
            colours[label] = "tab:blue"
        elif label.startswith("Expert_") and label[7:].isdigit():
            colours[label] = str(0.25 + 0.5 * ((int(label[7:]) - 1) % 4) / 3)
        else:
            colours[label] = next(others)
    return colours

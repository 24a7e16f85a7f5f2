"""Figures over seeds, as every report of the experiments gives them: the mean and its 95%
confidence interval (Student's t), and their text. Needs numpy only (no torch)."""

import math

import numpy as np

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

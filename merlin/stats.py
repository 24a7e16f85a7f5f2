"""Two-sided tests between two models' runs, for the experiments' reports (numpy and scipy;
no torch).

A model's figure over seeds is a handful of numbers, one per run. Two models are compared
on a figure with:

- **Welch's t-test** (unequal variances), two-sided, with the difference of the means and
  its 95% confidence interval (Welch–Satterthwaite degrees of freedom): the primary test;
- **an exact permutation test** over the runs: every relabelling of the pooled runs into
  groups of the two sizes, the p-value the share whose absolute difference of means is at
  least the one observed (two-sided, the observed labelling counted). It assumes no
  distribution, but its smallest possible p-value is 2 / C(m + n, m) (0.1 with 3 runs a
  side, 0.0079 with 5), so with 3 seeds it cannot reach 5%;
- where the runs are **paired by seed** (the same seeds, the same evaluation episodes), the
  paired t-test and the exact sign-flip test on the per-seed differences as well.

:func:`verdict` turns a comparison into the words the write-up uses: "separated" only where
Welch's p is below the level (and "confirmed" where the permutation test's is too),
otherwise "not separated" — never an ordering of means or an overlap of intervals.
"""

import itertools
import warnings

import numpy as np
from scipy import stats

#: The level of every test in the reports (two-sided).
ALPHA = 0.05


def welch(a, b) -> dict | None:
    """Welch's two-sided t-test of mean(a) − mean(b): the difference, its 95% interval, t,
    the degrees of freedom and p; None unless each side has two runs or more."""
    a, b = _values(a), _values(b)
    if len(a) < 2 or len(b) < 2:
        return None
    difference = float(a.mean() - b.mean())
    if _alike(a) and _alike(b):  # every run alike on both sides (to rounding): no spread to test against
        return {"difference": difference, "ci95": None, "t": None, "df": None, "p": None}
    with warnings.catch_warnings():  # one side's runs all alike: scipy warns of its (exactly zero) variance
        warnings.simplefilter("ignore", RuntimeWarning)
        test = stats.ttest_ind(a, b, equal_var=False)
        interval = test.confidence_interval(1 - ALPHA)
    return {"difference": difference, "ci95": [float(interval.low), float(interval.high)],
            "t": float(test.statistic), "df": float(test.df), "p": float(test.pvalue)}


def permutation(a, b) -> dict | None:
    """The exact two-sided permutation test of mean(a) − mean(b) over every split of the
    pooled runs (see the module docstring): p and the smallest p the sizes allow."""
    a, b = _values(a), _values(b)
    if not len(a) or not len(b):
        return None
    pooled, m = np.concatenate([a, b]), len(a)
    observed = abs(a.mean() - b.mean())
    total = pooled.sum()
    splits = list(itertools.combinations(range(len(pooled)), m))
    if len(splits) > 200_000:
        raise ValueError(f"{len(pooled)} runs: {len(splits)} splits is too many for an exact test")
    extreme = 0
    for chosen in splits:
        first = pooled[list(chosen)].sum()
        difference = first / m - (total - first) / len(b)
        extreme += abs(difference) >= observed - 1e-12 * max(1.0, observed)
    return {"p": extreme / len(splits), "splits": len(splits), "smallest_p": 2 / len(splits)}


def paired(a, b) -> dict | None:
    """Runs paired by seed (``a[i]`` and ``b[i]`` the same seed): the mean per-seed difference
    and its 95% interval, the paired t-test's p and the exact sign-flip test's p."""
    a, b = _values(a), _values(b)
    if len(a) != len(b) or len(a) < 2:
        return None
    d = a - b
    mean = float(d.mean())
    flips = np.array(list(itertools.product((1, -1), repeat=len(d))))
    sign_p = float(np.mean(np.abs((flips * d).mean(axis=1)) >= abs(mean) - 1e-12 * max(1.0, abs(mean))))
    if _alike(d):
        return {"difference": mean, "ci95": None, "p": None, "sign_flip_p": sign_p}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        test = stats.ttest_rel(a, b)
        interval = test.confidence_interval(1 - ALPHA)
    return {"difference": mean, "ci95": [float(interval.low), float(interval.high)], "p": float(test.pvalue),
            "sign_flip_p": sign_p}


def compare(a, b, seeds_a=None, seeds_b=None) -> dict:
    """Every test of :func:`welch`, :func:`permutation` and, where both sides have the same
    seeds (``seeds_a``, ``seeds_b``), :func:`paired` (in seed order), with :func:`verdict`."""
    result = {"n": [len(_values(a)), len(_values(b))], "welch": welch(a, b), "permutation": permutation(a, b),
              "paired": None}
    if seeds_a is not None and seeds_b is not None and sorted(seeds_a) == sorted(seeds_b) \
            and len(set(seeds_a)) == len(seeds_a):
        order_a = np.argsort(seeds_a)
        order_b = np.argsort(seeds_b)
        result["paired"] = paired(_values(a)[order_a], _values(b)[order_b])
    result["verdict"] = verdict(result)
    return result


def verdict(comparison: dict, alpha: float = ALPHA) -> str:
    """'separated' (Welch's p < alpha), '... and confirmed by the permutation test' where
    its p is below alpha too, 'not separated', or 'not tested' (fewer than two runs a side, or
    no spread within either side: the t-test is undefined there, not significant)."""
    w, perm = comparison.get("welch"), comparison.get("permutation")
    if w is None or w["p"] is None:
        return "not tested"
    if w["p"] >= alpha:
        return "not separated"
    return "separated, confirmed by the permutation test" if perm and perm["p"] < alpha else "separated"


def comparison_text(comparison: dict, digits: int = 1) -> str:
    """One line: the difference and its interval, each test's p, the verdict."""
    w, perm, pair = comparison["welch"], comparison["permutation"], comparison["paired"]
    if w is None:
        return "not tested (fewer than two runs a side)"
    if w["p"] is None:
        return (f"Δ {w['difference']:+.{digits}f}, no spread within either side (Welch's t is undefined), "
                f"permutation p = {_p(perm['p'])} (smallest possible {_p(perm['smallest_p'])}): not tested")
    low, high = w["ci95"]
    text = (f"Δ {w['difference']:+.{digits}f} [{low:+.{digits}f}, {high:+.{digits}f}], Welch p = {_p(w['p'])}, "
            f"permutation p = {_p(perm['p'])} (smallest possible {_p(perm['smallest_p'])})")
    if pair and pair["p"] is None:
        text += f", the paired differences all alike, sign-flip p = {_p(pair['sign_flip_p'])}"
    elif pair:
        text += f", paired p = {_p(pair['p'])}, sign-flip p = {_p(pair['sign_flip_p'])}"
    return f"{text}: {comparison['verdict']}"


def area_under_curve(steps, values) -> float | None:
    """The mean of a curve over its steps (trapezoids, divided by the span): the area under
    a frozen-evaluation curve on the scale of the figure; None with fewer than two points."""
    steps, values = np.asarray(steps, float), np.asarray(values, float)
    order = np.argsort(steps)
    steps, values = steps[order], values[order]
    if len(steps) < 2 or steps[-1] <= steps[0]:
        return None
    return float(np.sum((values[1:] + values[:-1]) / 2 * np.diff(steps)) / (steps[-1] - steps[0]))


def _alike(x: np.ndarray) -> bool:
    """Whether the values are equal up to floating-point rounding (a t-test has no spread to use)."""
    return bool(np.ptp(x) <= 1e-9 * max(1.0, float(np.abs(x).max())))


def _values(x) -> np.ndarray:
    return np.asarray([float(v) for v in x], float)


def _p(p: float) -> str:
    return f"{p:.3f}" if p >= 0.001 else f"{p:.1e}"


def tests_table(groups: dict, reference: str, metrics) -> tuple[list[dict], str]:
    """Every group against ``reference`` on each metric: ``groups`` maps a label to its runs
    (dicts with ``seed`` and each metric's value, None where a run lacks it); ``metrics``:
    (key, name, digits). Returns the comparisons (for a report's JSON) and a Markdown
    section; a metric that some run lacks is left out of that pair's tests, and so is a pair
    with a single run on a side."""
    rows, lines = [], []
    mine = groups.get(reference, [])
    for label, theirs in groups.items():
        if label == reference:
            continue
        for key, name, digits in metrics:
            a = [r[key] for r in mine]
            b = [r[key] for r in theirs]
            if not a or not b or any(v is None for v in a + b):
                continue
            result = compare(a, b, [r["seed"] for r in mine], [r["seed"] for r in theirs])
            if result["welch"] is None:  # one run a side or fewer: nothing to test
                continue
            rows.append({"reference": reference, "model": label, "metric": key, **result})
            lines.append(f"| {reference} − {label} | {name} | {comparison_text(result, digits)} |")
    if not lines:
        return rows, ""
    head = (f"Tests, fixed before the runs: each model against {reference} on each primary metric, two-sided at "
            f"{ALPHA:g}: Welch's t (the difference of the means and its 95% interval), the exact permutation test "
            "over the runs and, where the seeds pair the runs, the paired t and sign-flip tests (a model of one run "
            "is not tested). \"Separated\" only where Welch's p is below the level.\n\n"
            "| comparison | metric | result |\n| --- | --- | --- |\n")
    return rows, head + "\n".join(lines) + "\n"

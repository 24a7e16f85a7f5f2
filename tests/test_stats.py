"""merlin.stats: the reports' two-sided tests, against hand computations."""

import math

import pytest
from scipy import stats as scipy_stats

from merlin.stats import area_under_curve, compare, comparison_text, paired, permutation, verdict, welch


def test_welch_against_the_welch_satterthwaite_formulas():
    a, b = [93.0, 88.0, 98.0], [94.6, 92.3, 96.9]
    ma, mb = sum(a) / 3, sum(b) / 3
    va = sum((x - ma) ** 2 for x in a) / 2 / 3
    vb = sum((x - mb) ** 2 for x in b) / 2 / 3
    df = (va + vb) ** 2 / (va ** 2 / 2 + vb ** 2 / 2)
    t = (ma - mb) / math.sqrt(va + vb)
    half = scipy_stats.t.ppf(0.975, df) * math.sqrt(va + vb)
    w = welch(a, b)
    assert w["difference"] == pytest.approx(ma - mb) and w["df"] == pytest.approx(df) and w["t"] == pytest.approx(t)
    assert w["p"] == pytest.approx(2 * scipy_stats.t.sf(abs(t), df))
    assert w["ci95"] == pytest.approx([ma - mb - half, ma - mb + half])
    assert welch([1.0], [2.0, 3.0]) is None
    # no spread on either side (to rounding): the t-test is undefined, so no p-value, not "separated"
    for same in (([1.0, 1.0], [1.0, 1.0]), ([1.0, 1.0], [2.0, 2.0]), ([100.0, 100.0], [30.1, 30.1 + 1e-13])):
        assert welch(*same)["p"] is None and compare(*same)["verdict"] == "not tested"
    assert "no spread within either side" in comparison_text(compare([1.0, 1.0], [2.0, 2.0]))
    assert paired([3.0, 4.0], [2.0, 3.0])["p"] is None  # differences 1, 1


def test_the_exact_permutation_test_counts_every_split():
    # 3 v 3 with no overlap: of the 20 splits only the observed one and its mirror are as extreme
    result = permutation([1.0, 2.0, 3.0], [4.0, 5.0, 6.0])
    assert result == {"p": 0.1, "splits": 20, "smallest_p": 0.1}
    # 2 v 2: [0, 2] v [1, 3]: |difference| 1; splits {0,2}|{1,3}: 1, {0,1}|{2,3}: 2, {0,3}|{1,2}: 0, and mirrors
    assert permutation([0.0, 2.0], [1.0, 3.0])["p"] == pytest.approx(4 / 6)
    assert permutation([1.0] * 5, [2.0] * 5)["smallest_p"] == pytest.approx(2 / 252)


def test_paired_tests_and_the_sign_flip_count():
    a, b = [3.0, 5.0, 7.0], [2.0, 3.0, 4.0]  # differences 1, 2, 3
    result = paired(a, b)
    assert result["difference"] == pytest.approx(2.0)
    assert result["sign_flip_p"] == pytest.approx(2 / 8)  # only +++ and --- reach |mean| 2
    se = 1.0 / math.sqrt(3)
    assert result["p"] == pytest.approx(2 * scipy_stats.t.sf(2.0 / se, 2))
    assert paired([1.0, 2.0], [1.0]) is None


def test_compare_pairs_by_seed_and_says_separated_only_below_the_level():
    far = compare([10.0, 11.0, 12.0], [1.0, 2.0, 3.0], seeds_a=[2, 0, 1], seeds_b=[0, 1, 2])
    assert far["welch"]["p"] < 0.05 and far["verdict"] == "separated"  # the permutation test cannot reach 5% at 3 v 3
    assert far["paired"]["difference"] == pytest.approx(9.0)
    assert "Welch p = " in comparison_text(far) and comparison_text(far).endswith(": separated")
    five = compare([10.0, 11.0, 12.0, 13.0, 14.0], [1.0, 2.0, 3.0, 4.0, 5.0])
    assert five["verdict"] == "separated, confirmed by the permutation test" and five["paired"] is None
    near = compare([93.0, 88.0, 98.0], [94.6, 92.3, 96.9])
    assert near["verdict"] == "not separated"
    assert compare([1.0], [2.0])["verdict"] == "not tested"
    assert verdict({"welch": {"p": 0.049}, "permutation": {"p": 0.1}}) == "separated"


def test_area_under_a_curve_is_its_mean_over_the_steps():
    assert area_under_curve([0, 1, 3], [0.0, 10.0, 10.0]) == pytest.approx((5 + 20) / 3)
    assert area_under_curve([3, 0, 1], [10.0, 0.0, 10.0]) == pytest.approx((5 + 20) / 3)  # any order
    assert area_under_curve([5], [1.0]) is None


def test_the_noise_figure_tests_each_label_against_the_first_at_each_ratio():
    from merlin.noise import noise_tests

    def row(ratio, model, values):
        return {"ratio": ratio, "model": model, "per_run": [{"success_pct": v} for v in values]}

    rows = [row(0.0, "MERLIN", [90.0, 92.0, 94.0]), row(0.0, "Joint Expert", [60.0, 61.0, 62.0]),
            row(0.0, "one run", [50.0]), row(1.0, "MERLIN", [80.0, 85.0, 90.0]),
            row(1.0, "Joint Expert", [81.0, 86.0, 89.0]), row(1.0, "one run", [40.0])]
    tests, text = noise_tests(rows)
    assert [(t["ratio"], t["model"], t["verdict"]) for t in tests] == [(0.0, "Joint Expert", "separated"),
                                                                         (1.0, "Joint Expert", "not separated")]
    assert tests[0]["welch"]["difference"] == pytest.approx(31.0) and "− one run" not in text
    assert "| 1 | MERLIN − Joint Expert | Δ -0.3" in text
    assert noise_tests([row(0.0, "MERLIN", [1.0]), row(0.0, "other", [2.0])]) == ([], "")

"""Intervals and tests of experts.experiment.stats against textbook values and independent scipy computations."""

import math

import numpy as np
import pytest
from scipy import stats as sp

from experts.experiment.stats import (
    bootstrap_interval,
    cochran_armitage,
    holm,
    mcnemar_exact,
    pairwise_proportion_tests,
    sample_std,
    t_interval,
    wilson_interval,
)


def test_wilson_matches_newcombe_1998_and_scipy():
    # Newcombe (1998), Stat. Med. 17:857, Table I: 81/263 -> score interval 0.2553 to 0.3662.
    low, high = wilson_interval(81, 263)
    assert low == pytest.approx(0.2553, abs=5e-5) and high == pytest.approx(0.3662, abs=5e-5)
    for x, n, conf in ((0, 7, 0.9), (3, 40, 0.95), (199, 200, 0.99), (50, 50, 0.95)):
        ref = sp.binomtest(x, n).proportion_ci(confidence_level=conf, method="wilson")
        np.testing.assert_allclose(wilson_interval(x, n, conf), (ref.low, ref.high), atol=1e-12)


def test_wilson_edges_by_hand():
    z2 = sp.norm.ppf(0.975) ** 2
    assert wilson_interval(0, 10) == pytest.approx((0.0, z2 / (10 + z2)))
    assert wilson_interval(10, 10) == pytest.approx((10 / (10 + z2), 1.0))
    assert wilson_interval(0, 0) == (0.0, 1.0)
    for x in range(0, 21):
        low, high = wilson_interval(x, 20)
        assert 0 <= low <= x / 20 <= high <= 1


def test_wilson_rejects_bad_counts():
    with pytest.raises(ValueError, match="successes"):
        wilson_interval(5, 4)
    with pytest.raises(ValueError, match="n must"):
        wilson_interval(1, -1)
    with pytest.raises(ValueError, match="confidence"):
        wilson_interval(1, 4, 1.5)


def test_wilson_coverage_near_nominal():
    # Monte-Carlo coverage at n = 200, p = 0.7 (the paper's setting): close to 95 %.
    rng = np.random.default_rng(3)
    intervals = np.array([wilson_interval(int(x), 200) for x in rng.binomial(200, 0.7, 2000)])
    coverage = np.mean((intervals[:, 0] <= 0.7) & (intervals[:, 1] >= 0.7))
    assert 0.93 <= coverage <= 0.97


def test_t_interval_matches_scipy():
    x = np.array([3.1, 2.7, 4.4, 3.9, 3.0, 5.2])
    ref = sp.t.interval(0.95, x.size - 1, loc=x.mean(), scale=sp.sem(x))
    np.testing.assert_allclose(t_interval(x), ref)
    assert t_interval([2.0]) == (-math.inf, math.inf)
    with pytest.raises(ValueError, match="finite"):
        t_interval([1.0, np.nan])


def test_bootstrap_is_seeded_and_agrees_with_t_for_a_mean():
    x = np.random.default_rng(0).normal(2.0, 1.0, 400)
    first = bootstrap_interval(x, seed=1)
    assert first == bootstrap_interval(x, seed=1)
    assert first != bootstrap_interval(x, seed=2)
    np.testing.assert_allclose(first, t_interval(x), atol=0.02)


def test_bootstrap_of_the_std_brackets_a_known_sigma():
    x = np.random.default_rng(5).normal(0.0, 3.0, 500)
    low, high = bootstrap_interval(x, sample_std, seed=0)
    assert low < sample_std(x) < high and low < 3.0 < high
    # The chi-square interval (exact for normal data) is close to it.
    n, s2 = x.size, x.var(ddof=1)
    exact = np.sqrt((n - 1) * s2 / sp.chi2.ppf([0.975, 0.025], n - 1))
    np.testing.assert_allclose((low, high), exact, atol=0.1)


def test_cochran_armitage_agresti_infant_malformation():
    # Agresti, Categorical Data Analysis (2002), Table 3.7 / §3.4.5: scores (0, 0.5, 1.5, 4, 7),
    # M^2 = (N - 1) r^2 = 6.57, P = 0.01.
    present = [48, 38, 5, 1, 1]
    absent = [17066, 14464, 788, 126, 37]
    totals = [a + b for a, b in zip(present, absent, strict=True)]
    test = cochran_armitage(present, totals, [0, 0.5, 1.5, 4, 7])
    N = sum(totals)
    assert test.statistic**2 * (N - 1) / N == pytest.approx(6.57, abs=0.005)
    assert test.p_value == pytest.approx(0.0104, abs=0.0005) and test.statistic > 0


def test_cochran_armitage_equals_n_r_squared():
    rng = np.random.default_rng(7)
    scores = np.array([0.05, 0.1, 0.3, 0.5])
    totals = np.array([120, 80, 150, 60])
    successes = rng.binomial(totals, [0.8, 0.7, 0.65, 0.5])
    test = cochran_armitage(successes, totals, scores)
    s = np.repeat(scores, totals)
    y = np.concatenate([np.r_[np.ones(k), np.zeros(n - k)] for k, n in zip(successes, totals, strict=True)])
    r = np.corrcoef(s, y)[0, 1]
    assert test.statistic**2 == pytest.approx(totals.sum() * r * r, rel=1e-10)
    assert np.sign(test.statistic) == np.sign(r)
    assert test.slope == pytest.approx(np.polyfit(s, y, 1)[0], rel=1e-10)


def test_cochran_armitage_no_trend_and_errors():
    flat = cochran_armitage([50, 50, 50], [100, 100, 100], [1, 2, 3])
    assert flat.statistic == pytest.approx(0.0) and flat.p_value == pytest.approx(1.0)
    with pytest.raises(ValueError, match="both outcomes"):
        cochran_armitage([10, 10], [10, 10])
    with pytest.raises(ValueError, match="same length"):
        cochran_armitage([1, 2], [3, 4, 5])


def test_holm_by_hand():
    # sorted p: 0.005*4 = 0.02, 0.01*3 = 0.03, 0.03*2 = 0.06, 0.04*1 = 0.04 -> monotone 0.06
    np.testing.assert_allclose(holm([0.01, 0.04, 0.03, 0.005]), [0.03, 0.06, 0.06, 0.02])
    np.testing.assert_allclose(holm([0.5, 0.9]), [1.0, 1.0])
    with pytest.raises(ValueError):
        holm([1.2])


def test_pairwise_fisher_with_holm():
    tests = pairwise_proportion_tests([150, 146, 119], [200, 200, 200])
    assert [(t.first, t.second) for t in tests] == [(0, 1), (0, 2), (1, 2)]
    raw = [sp.fisher_exact([[150, 50], [146, 54]]).pvalue, sp.fisher_exact([[150, 50], [119, 81]]).pvalue,
           sp.fisher_exact([[146, 54], [119, 81]]).pvalue]  # fmt: skip
    np.testing.assert_allclose([t.p_value for t in tests], raw)
    np.testing.assert_allclose([t.p_adjusted for t in tests], holm(raw))
    assert tests[1].difference == pytest.approx(0.155) and tests[1].p_adjusted < 0.01 < tests[0].p_adjusted


def test_mcnemar_exact_by_hand():
    # 3 episodes only the first wins, 12 only the second, plus concordant ones that must not matter:
    # p = 2 * P(Bin(15, 1/2) <= 3) = 2 * (1 + 15 + 105 + 455) / 2**15.
    first = [1] * 3 + [0] * 12 + [1] * 40 + [0] * 45
    second = [0] * 3 + [1] * 12 + [1] * 40 + [0] * 45
    test = mcnemar_exact(first, second)
    assert (test.only_first, test.only_second) == (3, 12)
    assert test.p_value == pytest.approx(2 * 576 / 2**15, rel=1e-12)
    swapped = mcnemar_exact(second, first)
    assert (swapped.only_first, swapped.only_second, swapped.p_value) == (12, 3, test.p_value)
    assert mcnemar_exact([1, 0, 1], [1, 0, 1]).p_value == 1.0
    with pytest.raises(ValueError, match="same length"):
        mcnemar_exact([1, 0], [1])

"""Confidence intervals and tests for Monte-Carlo results: proportions, means, spreads and trends.

Everything here is a plain function of arrays or counts, shared by the paper reproduction and the imitation
evaluation. Randomised procedures (the bootstrap) take an explicit seed and draw only from
``np.random.default_rng(seed)``, so a report is reproducible bit for bit.

* :func:`wilson_interval` for a success rate (it behaves at 0 % and 100 %, unlike the normal "Wald"
  interval, and has close to nominal coverage already at a few dozen runs);
* :func:`t_interval` for a mean, :func:`bootstrap_interval` for any statistic (e.g. a standard deviation);
* :func:`cochran_armitage` for a trend of proportions across ordered groups (here: success rate against α);
* :func:`pairwise_proportion_tests` (Fisher's exact test on every pair) with :func:`holm` adjustment;
* :func:`mcnemar_exact` for two controllers run on the *same* episodes (paired outcomes).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats as _sp

from hrc_env.config import check_range


def _z(confidence: float) -> float:
    check_range("confidence", confidence, 0.0, 1.0)
    return float(_sp.norm.ppf(0.5 + confidence / 2.0))


def _check_counts(successes: int, n: int) -> None:
    if int(n) != n or n < 0:
        raise ValueError(f"n must be an integer in [0, inf), got {n!r}")
    if int(successes) != successes or not 0 <= successes <= n:
        raise ValueError(f"successes must be an integer in [0, n={n}], got {successes!r}")


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion.

    Args:
        successes: Number of successes ``x``.
        n: Number of trials (0 gives the uninformative ``(0, 1)``).
        confidence: Two-sided confidence level in (0, 1).

    Returns:
        ``(low, high)`` with ``0 ≤ low ≤ x/n ≤ high ≤ 1``.
    """
    _check_counts(successes, n)
    z = _z(confidence)
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    denominator = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denominator
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denominator
    # Clip rounding only: mathematically the bounds are within [0, 1] and bracket p.
    return max(0.0, min(p, centre - half)), min(1.0, max(p, centre + half))


def _values(values: Sequence[float] | np.ndarray) -> np.ndarray:
    array = np.asarray(values, dtype=float).reshape(-1)
    if array.size == 0:
        raise ValueError("values must hold at least one number")
    if not np.all(np.isfinite(array)):
        raise ValueError("values must be finite")
    return array


def t_interval(values: Sequence[float] | np.ndarray, confidence: float = 0.95) -> tuple[float, float]:
    """Student-t interval of the mean (``(-inf, inf)`` for a single value: no spread is known)."""
    x = _values(values)
    check_range("confidence", confidence, 0.0, 1.0)
    n = x.size
    mean = float(x.mean())
    if n == 1:
        return -math.inf, math.inf
    half = float(_sp.t.ppf(0.5 + confidence / 2.0, n - 1)) * float(x.std(ddof=1)) / math.sqrt(n)
    return mean - half, mean + half


def sample_std(values: np.ndarray, axis: int = -1) -> np.ndarray:
    """Sample standard deviation (``ddof = 1``; 0 for a single value), vectorised along ``axis``."""
    n = values.shape[axis]
    return np.asarray(values.std(axis=axis, ddof=1 if n > 1 else 0))


def bootstrap_interval(
    values: Sequence[float] | np.ndarray,
    statistic: Callable[..., np.ndarray] = np.mean,
    *,
    confidence: float = 0.95,
    resamples: int = 4000,
    seed: int = 0,
) -> tuple[float, float]:
    """Percentile bootstrap interval of ``statistic`` (seeded, vectorised).

    Args:
        values: The sample.
        statistic: A reduction called as ``statistic(array, axis=-1)`` (e.g. ``np.mean``, :func:`sample_std`).
        confidence: Two-sided confidence level in (0, 1).
        resamples: Number of bootstrap resamples (≥ 100).
        seed: Seed of ``np.random.default_rng``.

    Returns:
        ``(low, high)`` percentiles of the bootstrap distribution. The percentile interval can miss the
        point estimate for a strongly biased statistic on a tiny sample; callers that need a bracketing
        interval at any size should widen it to include the estimate (as :mod:`experts.reproduction.montecarlo` does).
    """
    x = _values(values)
    check_range("confidence", confidence, 0.0, 1.0)
    if int(resamples) != resamples or resamples < 100:
        raise ValueError(f"resamples must be an integer in [100, inf), got {resamples!r}")
    rng = np.random.default_rng(seed)
    draws = statistic(x[rng.integers(0, x.size, size=(int(resamples), x.size))], axis=-1)
    tail = 50.0 * (1.0 - confidence)
    low, high = np.percentile(draws, [tail, 100.0 - tail])
    return float(low), float(high)


@dataclass(frozen=True)
class TrendTest:
    """Result of :func:`cochran_armitage`.

    Attributes:
        statistic: The standardised trend statistic ``z`` (negative: proportion falls with the score).
        p_value: Two-sided p-value from the normal approximation.
        slope: Least-squares slope of the proportion against the score (per unit score).
    """

    statistic: float
    p_value: float
    slope: float


def cochran_armitage(
    successes: Sequence[int], totals: Sequence[int], scores: Sequence[float] | None = None
) -> TrendTest:
    """Cochran–Armitage test for a linear trend of proportions across ordered groups.

    With ``p̄ = Σx/N``, ``T = Σ s_i (x_i − n_i p̄)`` and ``Var T = p̄(1 − p̄)(Σ n_i s_i² − (Σ n_i s_i)²/N)``;
    ``z = T/√Var T`` is asymptotically standard normal under "no trend". ``z² = N·r²`` where ``r`` is the
    Pearson correlation of score and outcome over all trials (Agresti's ``M² = (N − 1)r²`` differs by the
    factor ``N/(N − 1)``).

    Args:
        successes: Successes per group.
        totals: Trials per group (same length, ≥ 2 groups).
        scores: Group scores (default ``0, 1, …``); for α-groups the α values themselves.

    Raises:
        ValueError: mismatched lengths, bad counts, constant scores, or all outcomes equal.
    """
    x = np.asarray(successes, dtype=float)
    n = np.asarray(totals, dtype=float)
    s = np.arange(x.size, dtype=float) if scores is None else np.asarray(scores, dtype=float)
    if x.ndim != 1 or x.shape != n.shape or x.shape != s.shape or x.size < 2:
        raise ValueError("successes, totals and scores must be 1-D of the same length >= 2")
    for xi, ni in zip(x, n, strict=True):
        _check_counts(int(xi), int(ni))
    N = n.sum()
    p = x.sum() / N
    spread = (n * s * s).sum() - (n * s).sum() ** 2 / N
    if spread <= 0 or p in (0.0, 1.0):
        raise ValueError("cochran_armitage needs at least two distinct scores and both outcomes present")
    T = (s * (x - n * p)).sum()
    z = T / math.sqrt(p * (1 - p) * spread)
    return TrendTest(statistic=float(z), p_value=float(2.0 * _sp.norm.sf(abs(z))), slope=float(T / spread))


def holm(p_values: Sequence[float]) -> np.ndarray:
    """Holm–Bonferroni step-down adjusted p-values (same order as given, capped at 1)."""
    p = np.asarray(p_values, dtype=float)
    if p.ndim != 1 or np.any((p < 0) | (p > 1)):
        raise ValueError("p_values must be a 1-D sequence of numbers in [0, 1]")
    m = p.size
    order = np.argsort(p, kind="stable")
    stepped = np.maximum.accumulate((m - np.arange(m)) * p[order])
    adjusted = np.empty(m)
    adjusted[order] = np.minimum(stepped, 1.0)
    return adjusted


@dataclass(frozen=True)
class PairwiseTest:
    """One pair of groups in :func:`pairwise_proportion_tests`.

    Attributes:
        first: Index of the first group.
        second: Index of the second group.
        difference: ``p_first − p_second``.
        p_value: Two-sided Fisher exact p-value.
        p_adjusted: Holm-adjusted p-value over all pairs.
    """

    first: int
    second: int
    difference: float
    p_value: float
    p_adjusted: float


@dataclass(frozen=True)
class PairedTest:
    """Two controllers' binary outcomes on the same episodes (:func:`mcnemar_exact`).

    Attributes:
        only_first: Episodes where only the first succeeds.
        only_second: Episodes where only the second succeeds.
        p_value: Two-sided exact McNemar p-value (1.0 without discordant episodes).
    """

    only_first: int
    only_second: int
    p_value: float


def mcnemar_exact(first: Sequence[bool] | np.ndarray, second: Sequence[bool] | np.ndarray) -> PairedTest:
    """Exact McNemar test of paired binary outcomes (McNemar 1947; the exact binomial form).

    Under the null hypothesis that both controllers succeed equally often, each episode where exactly one
    succeeds is equally likely to favour either, so the count ``b`` of episodes won by the first among the
    ``b + c`` discordant ones is Binomial(b + c, 1/2); the p-value is the two-sided binomial tail. Episodes
    where both succeed or both fail carry no information on the difference, which is why a paired test on
    the same seeds is far more sensitive than comparing two success rates (Fisher's test).

    Raises:
        ValueError: the sequences differ in length or are not 1-D.
    """
    a = np.asarray(first, dtype=bool)
    b = np.asarray(second, dtype=bool)
    if a.ndim != 1 or a.shape != b.shape:
        raise ValueError(f"first and second must be 1-D of the same length, got shapes {a.shape} and {b.shape}")
    only_first, only_second = int(np.sum(a & ~b)), int(np.sum(~a & b))
    n = only_first + only_second
    p = 1.0 if n == 0 else float(_sp.binomtest(only_first, n, 0.5).pvalue)
    return PairedTest(only_first, only_second, p)


def pairwise_proportion_tests(successes: Sequence[int], totals: Sequence[int]) -> list[PairwiseTest]:
    """Fisher's exact test on every pair of groups, Holm-adjusted for the number of pairs."""
    if len(successes) != len(totals) or len(successes) < 2:
        raise ValueError("successes and totals must have the same length >= 2")
    pairs = list(itertools.combinations(range(len(successes)), 2))
    raw, differences = [], []
    for i, j in pairs:
        for k in (i, j):
            _check_counts(successes[k], totals[k])
        table = [[successes[i], totals[i] - successes[i]], [successes[j], totals[j] - successes[j]]]
        raw.append(float(_sp.fisher_exact(table).pvalue))
        differences.append(successes[i] / max(totals[i], 1) - successes[j] / max(totals[j], 1))
    adjusted = holm(raw)
    return [
        PairwiseTest(i, j, d, p, float(a)) for (i, j), d, p, a in zip(pairs, differences, raw, adjusted, strict=True)
    ]

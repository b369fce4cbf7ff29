"""Intervals and tests that fit the data, for sweep summaries and their conclusions.

- Rates (0/1 outcomes: collision, success, deadlock) get the Wilson score interval (E. B. Wilson,
  "Probable inference, the law of succession, and statistical inference", JASA 1927), from
  ``scipy.stats.binomtest(k, n).proportion_ci(method="wilson")``. It stays inside [0, 1] and keeps
  its coverage near 0 and 1, where a Student-t interval on 0/1 outcomes gives impossible bounds
  and zero width when every run agrees.
- Continuous metrics (time to goal, path length, distances) get the Student-t interval of the mean,
  m ± t_{1-a/2, n-1} s / sqrt(n): with 30 runs per point the mean is close to normal for these
  bounded metrics (e.g. Montgomery & Runger, *Applied Statistics and Probability for Engineers*,
  §8.2).
- Counts per run (collisions per run: many zeros, a long tail) get a percentile bootstrap
  interval of the mean (``scipy.stats.bootstrap``, 9,999 resamples, a fixed seed so a table is
  reproducible), which stays inside the range of the data where a Student-t interval goes below 0.
- Tests of an effect along a swept level: Fisher's exact test between the two extreme levels (a
  2×2 table, two-sided) with the risk difference as the effect size; the Cochran–Armitage test for
  a linear trend in proportions over all levels (P. Armitage, "Tests for linear trends in
  proportions and frequencies", Biometrics 1955), the score test of the logistic-regression slope;
  and for continuous metrics the Mann–Whitney U test between the extreme levels, with the
  difference of means as the effect size.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats

ALPHA = 0.05  # significance level of the conclusions [-]


@dataclass(frozen=True)
class Estimate:
    n: int  # samples used (missing values left out)
    mean: float  # the rate or the mean; nan when n == 0
    low: float  # interval bounds; nan when undefined (n == 0, or n == 1 for a mean)
    high: float
    level: float = 0.95

    @property
    def width(self) -> float:
        return self.high - self.low


def _finite(values: Iterable[float | None]) -> list[float]:
    return [float(v) for v in values if v is not None and not math.isnan(float(v))]


def _check_level(level: float) -> None:
    if not 0.0 < level < 1.0:
        raise ValueError(f"confidence level must be in (0, 1), not {level}")


def _sample(values: Iterable[float | None], level: float) -> tuple[list[float], float, Estimate | None]:
    """The finite values, their mean, and the whole Estimate already when there are fewer than two."""
    _check_level(level)
    xs = _finite(values)
    if not xs:
        return xs, math.nan, Estimate(0, math.nan, math.nan, math.nan, level)
    mean = math.fsum(xs) / len(xs)
    return xs, mean, Estimate(1, mean, math.nan, math.nan, level) if len(xs) == 1 else None


def mean_ci(values: Iterable[float | None], level: float = 0.95) -> Estimate:
    """Mean and Student-t interval of the finite values (None and nan are left out)."""
    xs, mean, early = _sample(values, level)
    if early is not None:
        return early
    n = len(xs)
    s = math.sqrt(math.fsum((x - mean) ** 2 for x in xs) / (n - 1))
    half = float(stats.t.ppf(0.5 + level / 2.0, n - 1)) * s / math.sqrt(n)
    return Estimate(n, mean, mean - half, mean + half, level)


def bootstrap_mean_ci(values: Iterable[float | None], level: float = 0.95) -> Estimate:
    """Mean and percentile-bootstrap interval of the finite values (for counts per run)."""
    xs, mean, early = _sample(values, level)
    if early is not None:
        return early
    if min(xs) == max(xs):  # every run the same: nothing to resample
        return Estimate(len(xs), mean, mean, mean, level)
    res = stats.bootstrap(
        (xs,), np.mean, confidence_level=level, n_resamples=9999, method="percentile", random_state=0
    )
    ci = res.confidence_interval
    return Estimate(len(xs), mean, float(ci.low), float(ci.high), level)


def wilson(successes: int, n: int, level: float = 0.95) -> Estimate:
    """The rate k/n with its Wilson score interval (always inside [0, 1])."""
    _check_level(level)
    if not 0 <= successes <= n:
        raise ValueError(f"need 0 <= successes <= n, got {successes} of {n}")
    if n == 0:
        return Estimate(0, math.nan, math.nan, math.nan, level)
    ci = stats.binomtest(successes, n).proportion_ci(confidence_level=level, method="wilson")
    return Estimate(n, successes / n, max(0.0, float(ci.low)), min(1.0, float(ci.high)), level)


def rate_ci(values: Iterable[float | None], level: float = 0.95) -> Estimate:
    """Wilson interval of 0/1 outcomes (None and nan are left out; anything non-zero counts as 1)."""
    xs = _finite(values)
    return wilson(sum(1 for x in xs if x != 0), len(xs), level)


@dataclass(frozen=True)
class Test:
    """One test of an effect: its name, p-value and effect size (with what the size measures)."""

    name: str  # "fisher", "trend" (Cochran-Armitage), "mann-whitney"
    p: float  # two-sided p-value; nan when the test is undefined (no data, no variation)
    effect: float  # risk difference or difference of means, last level minus first [unit of metric]
    effect_name: str

    @property
    def significant(self) -> bool:
        return self.p < ALPHA


def fisher(k0: int, n0: int, k1: int, n1: int) -> Test:
    """Fisher's exact test of k0/n0 against k1/n1; effect = k1/n1 - k0/n0."""
    if n0 == 0 or n1 == 0:
        return Test("fisher", math.nan, math.nan, "risk difference")
    p = float(stats.fisher_exact([[k0, n0 - k0], [k1, n1 - k1]]).pvalue)
    return Test("fisher", p, k1 / n1 - k0 / n0, "risk difference")


def trend(levels: Sequence[float], successes: Sequence[int], totals: Sequence[int]) -> Test:
    """Cochran–Armitage test for a linear trend of the rate over numeric ``levels``; the effect is
    the fitted change of the rate per unit of level (least-squares slope, weighted by n)."""
    n = sum(totals)
    if len(levels) < 2 or n == 0:
        return Test("trend", math.nan, math.nan, "rate change per unit")
    k = sum(successes)
    pbar = k / n
    xbar = sum(x * m for x, m in zip(levels, totals, strict=True)) / n
    sxx = sum(m * (x - xbar) ** 2 for x, m in zip(levels, totals, strict=True))
    sxy = sum(x * (r - m * pbar) for x, r, m in zip(levels, successes, totals, strict=True))
    var = pbar * (1 - pbar) * sxx
    slope = sxy / sxx if sxx > 0 else math.nan
    if var <= 0:
        return Test("trend", math.nan, slope, "rate change per unit")
    z = sxy / math.sqrt(var)
    return Test("trend", float(2 * stats.norm.sf(abs(z))), slope, "rate change per unit")


def mann_whitney(first: Sequence[float], last: Sequence[float]) -> Test:
    """Mann–Whitney U between two samples; effect = mean(last) - mean(first)."""
    a, b = _finite(first), _finite(last)
    if not a or not b:
        return Test("mann-whitney", math.nan, math.nan, "difference of means")
    effect = math.fsum(b) / len(b) - math.fsum(a) / len(a)
    if len(set(a) | set(b)) < 2:
        return Test("mann-whitney", 1.0, effect, "difference of means")
    p = float(stats.mannwhitneyu(a, b, alternative="two-sided").pvalue)
    return Test("mann-whitney", p, effect, "difference of means")

"""Sample means with Student-t confidence intervals, for sweep summaries.

For n samples with mean m and sample standard deviation s (ddof = 1), the two-sided interval at
level 1 - a is m ± t_{1-a/2, n-1} · s / sqrt(n) (e.g. Montgomery & Runger, *Applied Statistics and
Probability for Engineers*, §8.2). Applied to 0/1 outcomes this is the usual normal-theory interval
for a rate; it is exact only for normal data and degenerate (zero width) when every run agrees.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

from scipy import stats


@dataclass(frozen=True)
class Estimate:
    n: int  # samples used (missing values left out)
    mean: float  # nan when n == 0
    half_width: float  # of the confidence interval; nan when n < 2
    level: float = 0.95

    @property
    def low(self) -> float:
        return self.mean - self.half_width

    @property
    def high(self) -> float:
        return self.mean + self.half_width


def mean_ci(values: Iterable[float | None], level: float = 0.95) -> Estimate:
    """Mean and Student-t interval of the finite values (None and nan are left out)."""
    if not 0.0 < level < 1.0:
        raise ValueError(f"confidence level must be in (0, 1), not {level}")
    xs = [float(v) for v in values if v is not None and not math.isnan(float(v))]
    n = len(xs)
    if n == 0:
        return Estimate(0, math.nan, math.nan, level)
    mean = math.fsum(xs) / n
    if n == 1:
        return Estimate(1, mean, math.nan, level)
    s = math.sqrt(math.fsum((x - mean) ** 2 for x in xs) / (n - 1))
    t = float(stats.t.ppf(0.5 + level / 2.0, n - 1))
    return Estimate(n, mean, t * s / math.sqrt(n), level)

"""Binomial statistics for success rates.

Success rates from 100-200 episodes carry several points of sampling noise, so every rate this package reports
comes with a 95% Wilson score interval (it behaves at 0% and 100%, where the normal approximation collapses to a
zero-width interval), and run-to-run differences are judged with a two-proportion z-test or by interval overlap."""

from __future__ import annotations

import math

Z95 = 1.959963984540054  # two-sided 95% standard-normal quantile


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval for `successes` out of `n`; (0, 1) when there are no episodes (no information)."""
    if n < 0 or successes < 0 or successes > n:
        raise ValueError(f"need 0 <= successes <= n, got successes={successes}, n={n}")
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    z2 = z * z
    denom = 1.0 + z2 / n
    centre = (p + z2 / (2 * n)) / denom
    half = z / denom * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def two_proportion_z(s1: int, n1: int, s2: int, n2: int) -> tuple[float, float]:
    """Pooled two-proportion z statistic and its two-sided p-value for rate2 - rate1.

    When both runs are all-success or all-failure the pooled variance is zero and the rates are equal, so the
    answer is z = 0, p = 1 rather than a division by zero."""
    if n1 <= 0 or n2 <= 0:
        raise ValueError(f"both samples need episodes, got n1={n1}, n2={n2}")
    pooled = (s1 + s2) / (n1 + n2)
    var = pooled * (1 - pooled) * (1 / n1 + 1 / n2)
    if var == 0.0:
        return 0.0, 1.0
    z = (s2 / n2 - s1 / n1) / math.sqrt(var)
    return z, math.erfc(abs(z) / math.sqrt(2))


def intervals_overlap(a: tuple[float, float], b: tuple[float, float]) -> bool:
    return a[0] <= b[1] and b[0] <= a[1]

"""The summary of a cell's runs (pure): mean, median, min, max, a 95 % interval of the mean, and the fraction of
runs with a collision with its Wilson interval.

No SciPy for two quantiles: Student's t at 97.5 % is tabulated to 30 degrees of freedom and expanded beyond
(Abramowitz & Stegun 26.7.5, within 1e-4 there), and the Wilson interval is closed-form.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

Z_975 = 1.959963984540054  # the standard normal's 97.5 % quantile
# Student's t, 97.5 % quantile, for 1..30 degrees of freedom.
_T_975 = (
    12.7062,
    4.3027,
    3.1824,
    2.7764,
    2.5706,
    2.4469,
    2.3646,
    2.3060,
    2.2622,
    2.2281,
    2.2010,
    2.1788,
    2.1604,
    2.1448,
    2.1314,
    2.1199,
    2.1098,
    2.1009,
    2.0930,
    2.0860,
    2.0796,
    2.0739,
    2.0687,
    2.0639,
    2.0595,
    2.0555,
    2.0518,
    2.0484,
    2.0452,
    2.0423,
)


def t_975(dof: int) -> float:
    """Student's t 97.5 % quantile with ``dof`` >= 1 degrees of freedom."""
    if dof < 1:
        raise ValueError(f"degrees of freedom must be >= 1, got {dof}")
    if dof <= len(_T_975):
        return _T_975[dof - 1]
    z, n = Z_975, float(dof)
    return (
        z
        + (z**3 + z) / (4 * n)
        + (5 * z**5 + 16 * z**3 + 3 * z) / (96 * n**2)
        + (3 * z**7 + 19 * z**5 + 17 * z**3 - 15 * z) / (384 * n**3)
    )


@dataclass(frozen=True)
class Spread:
    """A figure over a cell's runs (those that report it). ``ci95``: the mean's 95 % interval (Student's t); for a
    single run, or runs that all agree, it is the mean itself."""

    count: int
    mean: float
    median: float
    min: float
    max: float
    ci95_lo: float
    ci95_hi: float


def spread(values: Sequence[float | None]) -> Spread | None:
    """The spread of the finite values given, None when there are none."""
    known = sorted(float(v) for v in values if v is not None and math.isfinite(float(v)))
    n = len(known)
    if n == 0:
        return None
    mean = math.fsum(known) / n
    mid = n // 2
    median = known[mid] if n % 2 else 0.5 * (known[mid - 1] + known[mid])
    half = 0.0
    if n > 1:
        var = math.fsum((v - mean) ** 2 for v in known) / (n - 1)
        half = t_975(n - 1) * math.sqrt(var / n)
    return Spread(n, mean, median, known[0], known[-1], mean - half, mean + half)


@dataclass(frozen=True)
class Rate:
    """A fraction of runs (those with a collision) and its 95 % Wilson score interval, which stays inside [0, 1]
    and means something at 0 of 5 as at 5 of 5, where the normal interval collapses to a point."""

    hits: int
    runs: int
    fraction: float
    lo: float
    hi: float


def wilson(hits: int, runs: int, z: float = Z_975) -> Rate | None:
    if runs <= 0:
        return None
    p = hits / runs
    z2 = z * z
    centre = (p + z2 / (2 * runs)) / (1 + z2 / runs)
    half = z / (1 + z2 / runs) * math.sqrt(p * (1 - p) / runs + z2 / (4 * runs * runs))
    # The interval holds p analytically; in floating point 5 of 5 gives a top of 0.9999999999999999.
    return Rate(hits, runs, p, max(0.0, min(p, centre - half)), min(1.0, max(p, centre + half)))

"""The extremes of a function of x over a range, sampled in bounded memory and time.

`swarm check` looks at the valley over the whole x range a mission can fly, which grows with
``duration_s``: 720 km for ``duration_s: 600000``, 72 million samples at 1 cm. The samples are taken in
chunks of :data:`CHUNK_SAMPLES` (memory stays that of one chunk), and at most :data:`MAX_SAMPLES` of them
over the range; when the range needs more, the grid is coarser and each extreme is then refined at the fine
step within one coarse step around it, so a smooth border's widest and narrowest x come out as before.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
# xs -> (the x kept, the values there): a function may drop the x where it has no value (beyond an end wall).
Sampled = Callable[[FloatArray], tuple[FloatArray, FloatArray]]

CHUNK_SAMPLES = 65_536
MAX_SAMPLES = 2_000_000


@dataclass(frozen=True)
class Extremes:
    """Over the samples kept: the largest and smallest value that is not NaN (inf counts) and where, and
    the first x whose value is not finite (None: every value is)."""

    max_value: float
    x_of_max_m: float
    min_value: float
    x_of_min_m: float
    bad_x_m: float | None


class _Tally:
    def __init__(self) -> None:
        self.max_value = -math.inf
        self.x_of_max = math.nan
        self.min_value = math.inf
        self.x_of_min = math.nan
        self.bad_x: float | None = None
        self.seen = False

    def add(self, xs: FloatArray, values: FloatArray) -> None:
        if xs.size == 0:
            return
        finite = np.isfinite(values)
        if self.bad_x is None and not finite.all():
            self.bad_x = float(xs[int(np.argmin(finite))])
        usable = ~np.isnan(values)
        if not usable.any():
            return
        xs, values = xs[usable], values[usable]
        i_max, i_min = int(np.argmax(values)), int(np.argmin(values))
        # Strictly greater/smaller: the first x of a tie wins, as np.argmax over the whole range would have it.
        if not self.seen or values[i_max] > self.max_value:
            self.max_value, self.x_of_max = float(values[i_max]), float(xs[i_max])
        if not self.seen or values[i_min] < self.min_value:
            self.min_value, self.x_of_min = float(values[i_min]), float(xs[i_min])
        self.seen = True

    def scan(self, fn: Sampled, lo_m: float, hi_m: float, count: int) -> None:
        """``count`` evenly spaced samples from lo to hi, both included, a chunk at a time."""
        if count < 2 or hi_m <= lo_m:
            xs = np.array([lo_m], dtype=float)
            self.add(*fn(xs))
            return
        step_m = (hi_m - lo_m) / (count - 1)
        for k0 in range(0, count, CHUNK_SAMPLES):
            k1 = min(count, k0 + CHUNK_SAMPLES)
            xs = np.arange(k0, k1, dtype=float) * step_m + lo_m  # the points of np.linspace(lo, hi, count)
            if k1 == count:
                xs[-1] = hi_m
            self.add(*fn(xs))


def extremes(fn: Sampled, lo_m: float, hi_m: float, step_m: float, max_samples: int = MAX_SAMPLES) -> Extremes | None:
    """The extremes of ``fn`` over [lo, hi] sampled every ``step_m`` (coarser, then refined, beyond
    ``max_samples``); None if no sample has a value."""
    if not (math.isfinite(lo_m) and math.isfinite(hi_m) and math.isfinite(hi_m - lo_m)):
        raise ValueError(f"the range [{lo_m}, {hi_m}] is not finite")
    wanted = int(min((hi_m - lo_m) / step_m, float(max_samples))) + 1
    count = max(2, min(wanted, max_samples))
    tally = _Tally()
    tally.scan(fn, lo_m, hi_m, count)
    coarse_m = (hi_m - lo_m) / (count - 1)
    if tally.seen and coarse_m > step_m * (1 + 1e-9):
        for x_m in (tally.x_of_max, tally.x_of_min):
            a, b = max(lo_m, x_m - coarse_m), min(hi_m, x_m + coarse_m)
            tally.scan(fn, a, b, max(2, min(int((b - a) / step_m) + 1, max_samples)))
    if not tally.seen:
        return None
    return Extremes(tally.max_value, tally.x_of_max, tally.min_value, tally.x_of_min, tally.bad_x)


def of(f: Callable[[FloatArray], FloatArray]) -> Sampled:
    """A plain function of x as a :data:`Sampled` one that keeps every x."""
    return lambda xs: (xs, f(xs))

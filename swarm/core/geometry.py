"""The valley: its borders, nearest points on them, and neighbour search.

Everything here is in the *valley frame*: x along the valley (the swarm's main heading), y across it,
metres, headings counter-clockwise from +x. All functions are pure and vectorised over UAVs.

A border is one of
- :class:`FunctionBorder`: y = f(x) from a safely parsed expression (:mod:`swarm.core.expr`);
- :class:`PolylineBorder`: a list of sampled [x, y] points (the paper's Remark 13), any shape;
- :class:`OffsetBorder`: another border shifted by a constant in y (a virtual border, special case 2).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import numpy.typing as npt

from swarm.core import sampling
from swarm.core.expr import Expression, Jet, JetFn, Num, constant

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]

# The coarse search that brackets the nearest point before Newton refines it: at least this many
# samples, and no more than _GRID_SPACING_M apart. A border feature narrower than the spacing can
# hide a nearer point from it.
_GRID_SAMPLES = 33
_GRID_SPACING_M = 0.5
_GRID_MAX_SAMPLES = 4097
_NEWTON_ITERATIONS = 8
# Newton stops once a step moves no point further than this; see FunctionBorder.nearest.
_NEWTON_TOLERANCE_M = 1e-6
_STEPS = np.linspace(-1.0, 1.0, _GRID_SAMPLES)[None, :]
_ZERO, _ONE, _TINY, _INF, _NAN = (constant(v) for v in (0.0, 1.0, 1e-12, math.inf, math.nan))
_PI, _TWO_PI = constant(math.pi), constant(2.0 * math.pi)
_TOLERANCE = constant(_NEWTON_TOLERANCE_M)


@dataclass(frozen=True)
class Nearest:
    """Nearest border points of a batch of query points; NaN where none lies within range."""

    x_m: FloatArray
    y_m: FloatArray
    distance_m: FloatArray


class Border(Protocol):
    def nearest(self, x_m: FloatArray, y_m: FloatArray, max_range_m: float) -> Nearest:
        """Nearest point on the border to each (x, y), if it lies within ``max_range_m`` (may be inf)."""
        ...

    def y_at(self, x_m: FloatArray) -> FloatArray:
        """The border's y at each x (NaN where the border has no single y there)."""
        ...

    def slope_bound(self, x_lo_m: float, x_hi_m: float) -> float:
        """The largest |dy/dx| over [x_lo, x_hi]: the paper's M for this border."""
        ...

    def describe(self) -> str: ...


def _masked(nx: FloatArray, ny: FloatArray, d: FloatArray, max_range_m: float) -> Nearest:
    if max_range_m == math.inf:
        return Nearest(nx, ny, d)
    # NaN added where out of range, 0.0 elsewhere: four array operations, whatever is out.
    gone = np.where(d > max_range_m, _NAN, _ZERO)
    return Nearest(nx + gone, ny + gone, d + gone)


@dataclass(frozen=True)
class FunctionBorder:
    expression: Expression

    def y_at(self, x_m: FloatArray) -> FloatArray:
        return self.expression(np.asarray(x_m, dtype=float))

    def describe(self) -> str:
        return f"y = {self.expression.text}"

    def slope_bound(self, x_lo_m: float, x_hi_m: float) -> float:
        def slope(xs: FloatArray) -> tuple[FloatArray, FloatArray]:
            return xs, np.abs(self.expression.jet(xs)[1])

        found = sampling.extremes(slope, x_lo_m, x_hi_m, 0.05)
        return math.nan if found is None else found.max_value

    def nearest(self, x_m: FloatArray, y_m: FloatArray, max_range_m: float) -> Nearest:
        return _function_nearest(
            [self.expression.raw_jet], np.asarray(x_m, dtype=float), [np.asarray(y_m, dtype=float)], max_range_m
        )


def _function_nearest(
    jets: Sequence[JetFn], px: FloatArray, py_each: Sequence[FloatArray], max_range_m: float
) -> Nearest:
    """Nearest points of (px, py_each[k]) on the border y = f_k(x) whose jet is jets[k], for every k in
    one batch; the result holds the k borders' points one after the other."""
    n = px.size
    if n == 0:
        return Nearest(px.copy(), px.copy(), px.copy())
    if len(jets) == 1:
        f, py = jets[0], py_each[0]
    else:
        f, py, px = _stacked(jets, n), np.concatenate(py_each), np.concatenate([px] * len(jets))
        n = px.size
    with np.errstate(all="ignore"):
        half: FloatArray | float
        if max_range_m < math.inf:
            # Any point within range lies within that many metres in x.
            half = widest = max_range_m
        else:
            # The point straight above/below is at the vertical distance, so the nearest point lies
            # within that many metres in x.
            half = np.abs(f(px)[0] - py)
            half = np.where(np.isfinite(half), half, 0.0)
            widest = float(half.max())
        samples = _GRID_SAMPLES
        if widest > _GRID_SPACING_M * (_GRID_SAMPLES - 1) / 2:
            samples = min(_GRID_MAX_SAMPLES, 2 * math.ceil(widest / _GRID_SPACING_M) + 1)
        steps = _STEPS if samples == _GRID_SAMPLES else np.linspace(-1.0, 1.0, samples)[None, :]
        dx = (half if isinstance(half, float) else half[:, None]) * steps
        grid = px[:, None] + dx
        g0, g1, g2 = f(grid)
        # fmin drops NaN (a border undefined there): such a sample is never the best.
        d2 = np.fmin(dx * dx + (g0 - py[:, None]) ** 2, _INF)
        # The best sample of each row as an index into the flattened grid (2-D indexing costs 5 times more).
        best = d2.argmin(axis=1) + np.arange(0, n * samples, samples)
        t0, d2_best = grid.ravel()[best], d2.ravel()[best]
        h = half * (2.0 / (samples - 1))
        lo, hi = t0 - h, t0 + h
        # Newton on the stationarity condition g(t) = (t - px) + (f(t) - py) f'(t) = 0, kept inside the
        # bracket around the best sample. The first step starts from the jet the grid already has there.
        t, f0, f1, f2 = t0, g0.ravel()[best], _pick(g1, best), _pick(g2, best)
        for k in range(_NEWTON_ITERATIONS):
            if k:
                f0, f1, f2 = f(t)
            r = f0 - py
            g = (t - px) + r * f1
            dg = _ONE + f1 * f1 + r * f2
            # Where g' <= 0 (a maximum nearby) the huge step just lands on the bracket's edge.
            t_new = np.minimum(np.maximum(t - g / np.maximum(dg, _TINY), lo), hi)
            # Convergence is quadratic: once no step moves further than the tolerance, the point after this
            # step is off by about its square. So take this step along the tangent (off the border by
            # f'' dt^2 / 2) rather than pay for one more jet. From within a grid step the second step still
            # moves ~1e-4 m and the third ~1e-10 m: check from the third on.
            if k >= 2:
                dt = t_new - t
                if not _any(np.abs(dt) > _TOLERANCE):  # NaN (no point) is not > anything
                    t, qy = t_new, f0 + f1 * dt
                    break
            t = t_new
        else:
            qy = f(t)[0]
        d = np.hypot(t - px, qy - py)
        # Newton can only improve on the best sample; keep the sample where it did not.
        worse = ~(d * d <= d2_best)
        if _any(worse):
            t = np.where(worse, t0, t)
            qy = np.where(worse, g0.ravel()[best], qy)
            d = np.where(worse, np.sqrt(d2_best), d)
    return _masked(t, qy, d, max_range_m)


def _stacked(jets: Sequence[JetFn], n: int) -> JetFn:
    """One jet for rows [k n, (k + 1) n) evaluated by jets[k]: several borders' points in one array."""
    spans = [(fn, slice(k * n, (k + 1) * n)) for k, fn in enumerate(jets)]

    def jet(x: FloatArray) -> Jet:
        parts = [fn(x[rows]) for fn, rows in spans]
        try:
            return (
                np.concatenate([p[0] for p in parts]),
                np.concatenate([p[1] for p in parts]),
                np.concatenate([p[2] for p in parts]),
            )
        except ValueError:  # a derivative is a float (a straight part): see _joined
            return np.concatenate([p[0] for p in parts]), _joined(parts, 1), _joined(parts, 2)

    return jet


def _joined(parts: Sequence[Jet], order: int) -> Num:
    """The stacked derivative of that order; a float if it is the same float for every part."""
    derivatives = [p[order] for p in parts]
    first = derivatives[0]
    if all(isinstance(d, float) and d == first for d in derivatives):
        return first
    return np.concatenate(
        [np.full_like(p[0], d) if isinstance(d, float) else d for d, p in zip(derivatives, parts, strict=True)]
    )


def _any(mask: npt.NDArray[np.bool_]) -> bool:
    """mask.any() of a non-empty mask: argmax finds the first True, at a fifth of any()'s cost on a few values."""
    return bool(mask[mask.argmax()])


def _pick(a: Num, flat_index: IntArray) -> Num:
    """Elements of a 2-D jet array at flat indices; a derivative that is a float stays one."""
    return a if isinstance(a, float) else a.ravel()[flat_index]


@dataclass(frozen=True)
class PolylineBorder:
    points: tuple[tuple[float, float], ...]
    _ax: FloatArray = field(init=False, repr=False, compare=False)
    _ay: FloatArray = field(init=False, repr=False, compare=False)
    _dx: FloatArray = field(init=False, repr=False, compare=False)
    _dy: FloatArray = field(init=False, repr=False, compare=False)
    _len2: FloatArray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        pts = np.asarray(self.points, dtype=float)
        object.__setattr__(self, "_ax", pts[:-1, 0])
        object.__setattr__(self, "_ay", pts[:-1, 1])
        object.__setattr__(self, "_dx", np.diff(pts[:, 0]))
        object.__setattr__(self, "_dy", np.diff(pts[:, 1]))
        object.__setattr__(self, "_len2", np.maximum(self._dx**2 + self._dy**2, 1e-300))

    @property
    def is_function_of_x(self) -> bool:
        return bool(np.all(self._dx > 0.0))

    def describe(self) -> str:
        return f"{len(self.points)} sampled points"

    def y_at(self, x_m: FloatArray) -> FloatArray:
        x = np.asarray(x_m, dtype=float)
        if not self.is_function_of_x:
            return np.full_like(x, np.nan)
        pts = np.asarray(self.points)
        y = np.interp(x, pts[:, 0], pts[:, 1])
        return np.where((x < pts[0, 0]) | (x > pts[-1, 0]), np.nan, y)

    def slope_bound(self, x_lo_m: float, x_hi_m: float) -> float:
        mid = self._ax + 0.5 * self._dx
        keep = (mid >= x_lo_m) & (mid <= x_hi_m) & (self._dx > 0)
        if not keep.any():
            return math.inf
        return float(np.max(np.abs(self._dy[keep] / self._dx[keep])))

    def nearest(self, x_m: FloatArray, y_m: FloatArray, max_range_m: float) -> Nearest:
        px = np.asarray(x_m, dtype=float)[:, None]
        py = np.asarray(y_m, dtype=float)[:, None]
        u = np.clip(((px - self._ax) * self._dx + (py - self._ay) * self._dy) / self._len2, 0.0, 1.0)
        qx = self._ax + u * self._dx
        qy = self._ay + u * self._dy
        d2 = (qx - px) ** 2 + (qy - py) ** 2
        if d2.shape[0] == 0:
            empty = np.zeros(0)
            return Nearest(empty, empty.copy(), empty.copy())
        best = np.argmin(d2, axis=1)
        rows = np.arange(d2.shape[0])
        return _masked(qx[rows, best], qy[rows, best], np.sqrt(d2[rows, best]), max_range_m)

    def near_points(
        self, x_m: FloatArray, y_m: FloatArray, max_range_m: float
    ) -> tuple[IntArray, FloatArray, FloatArray]:
        """For each query point, the nearest point of every segment within ``max_range_m``, as (query, x, y) rows:
        what a ring of range sensors sees of a corner (both walls), where :meth:`nearest` gives one of them."""
        px = np.asarray(x_m, dtype=float)[:, None]
        py = np.asarray(y_m, dtype=float)[:, None]
        u = np.clip(((px - self._ax) * self._dx + (py - self._ay) * self._dy) / self._len2, 0.0, 1.0)
        qx = self._ax + u * self._dx
        qy = self._ay + u * self._dy
        within = (qx - px) ** 2 + (qy - py) ** 2 <= max_range_m * max_range_m
        rows, cols = np.nonzero(within)
        return rows.astype(np.intp), qx[rows, cols], qy[rows, cols]


@dataclass(frozen=True)
class OffsetBorder:
    """``base`` shifted by ``offset_m`` in y: the virtual border f_n + q of special case 2."""

    base: Border
    offset_m: float

    def describe(self) -> str:
        return f"({self.base.describe()}) {'+' if self.offset_m >= 0 else '-'} {abs(self.offset_m)}"

    def y_at(self, x_m: FloatArray) -> FloatArray:
        return self.base.y_at(x_m) + self.offset_m

    def slope_bound(self, x_lo_m: float, x_hi_m: float) -> float:
        return self.base.slope_bound(x_lo_m, x_hi_m)

    def nearest(self, x_m: FloatArray, y_m: FloatArray, max_range_m: float) -> Nearest:
        n = self.base.nearest(x_m, np.asarray(y_m, dtype=float) - self.offset_m, max_range_m)
        return Nearest(n.x_m, n.y_m + self.offset_m, n.distance_m)


def nearest_each(borders: Sequence[Border], x_m: FloatArray, y_m: FloatArray, max_range_m: float) -> list[Nearest]:
    """``[b.nearest(x_m, y_m, max_range_m) for b in borders]``, with every function border and every border
    shifted from one searched in one batch: on a few UAVs the search costs per array operation, not per
    point, so both borders of a valley cost little more than one."""
    px = np.asarray(x_m, dtype=float)
    py = np.asarray(y_m, dtype=float)
    found: list[Nearest | None] = [None] * len(borders)
    batch: list[tuple[int, JetFn, float]] = []
    for i, b in enumerate(borders):
        root, offset_m = b, 0.0
        while isinstance(root, OffsetBorder):
            offset_m += root.offset_m
            root = root.base
        if isinstance(root, FunctionBorder):
            batch.append((i, root.expression.raw_jet, offset_m))
        else:
            found[i] = b.nearest(px, py, max_range_m)
    if batch:
        # As OffsetBorder.nearest: the base border's nearest point to the point shifted back.
        both = _function_nearest([j for _, j, _ in batch], px, [py - o if o else py for _, _, o in batch], max_range_m)
        n = px.size
        for k, (i, _, offset_m) in enumerate(batch):
            rows = slice(k * n, (k + 1) * n)
            ny = both.y_m[rows]
            found[i] = Nearest(both.x_m[rows], ny + offset_m if offset_m else ny, both.distance_m[rows])
    return [f for f in found if f is not None]


@dataclass(frozen=True)
class Valley:
    """The area between ``upper`` (f_1) and ``lower`` (f_n)."""

    upper: Border
    lower: Border

    @property
    def is_function_of_x(self) -> bool:
        return _is_function_of_x(self.upper) and _is_function_of_x(self.lower)

    def width_at(self, x_m: FloatArray) -> FloatArray:
        return self.upper.y_at(x_m) - self.lower.y_at(x_m)

    def contains(self, x_m: FloatArray, y_m: FloatArray) -> npt.NDArray[np.bool_]:
        """Strictly between the borders (a point on a border is outside)."""
        x = np.asarray(x_m, dtype=float)
        y = np.asarray(y_m, dtype=float)
        if self.is_function_of_x:
            with np.errstate(invalid="ignore"):
                return (y < self.upper.y_at(x)) & (y > self.lower.y_at(x))
        return _inside_polygon(x, y, self.outline())

    def outline(self) -> FloatArray:
        """Closed outline: the upper border forward, the lower one back (polyline valleys)."""
        up = _points(self.upper)
        low = _points(self.lower)
        return np.vstack([up, low[::-1]])


def _root(b: Border) -> Border:
    while isinstance(b, OffsetBorder):
        b = b.base
    return b


def _is_function_of_x(b: Border) -> bool:
    root = _root(b)
    return not isinstance(root, PolylineBorder) or root.is_function_of_x


def _points(b: Border) -> FloatArray:
    if isinstance(b, PolylineBorder):
        return np.asarray(b.points, dtype=float)
    if isinstance(b, OffsetBorder):
        pts = _points(b.base).copy()
        pts[:, 1] += b.offset_m
        return pts
    raise ValueError("only sampled borders have an outline")


def _inside_polygon(x: FloatArray, y: FloatArray, poly: FloatArray) -> npt.NDArray[np.bool_]:
    """Even-odd rule, vectorised over points."""
    x1, y1 = poly[:, 0], poly[:, 1]
    x2, y2 = np.roll(x1, -1), np.roll(y1, -1)
    px, py = x[..., None], y[..., None]
    crosses = (y1 > py) != (y2 > py)
    with np.errstate(divide="ignore", invalid="ignore"):
        xi = x1 + (py - y1) * (x2 - x1) / (y2 - y1)
    inside: npt.NDArray[np.bool_] = (np.count_nonzero(crosses & (px < xi), axis=-1) % 2) == 1
    return inside


def cross_sections(outline: FloatArray, xc: FloatArray) -> tuple[IntArray, FloatArray, FloatArray]:
    """Where each vertical line x = xc (sorted) cuts a closed polygon (the outline's last point joins its
    first): one row (column, low, high) per interval inside, by the even-odd rule."""
    x1, y1 = outline[:, 0], outline[:, 1]
    x2, y2 = np.roll(x1, -1), np.roll(y1, -1)
    # Each edge cuts the columns with min(x1, x2) <= xc < max(x1, x2): a vertex is counted once.
    e_lo, e_hi = np.minimum(x1, x2), np.maximum(x1, x2)
    first = np.searchsorted(xc, e_lo, side="left")
    last = np.searchsorted(xc, e_hi, side="left")
    counts = np.maximum(last - first, 0)
    edge = np.repeat(np.arange(x1.size), counts)
    starts = np.cumsum(counts) - counts
    col = np.repeat(first, counts) + (np.arange(int(counts.sum())) - np.repeat(starts, counts))
    ex1, ey1, ex2, ey2 = x1[edge], y1[edge], x2[edge], y2[edge]
    y = ey1 + (xc[col] - ex1) * (ey2 - ey1) / (ex2 - ex1)
    order = np.lexsort((y, col))
    col, y = col[order], y[order]
    # Crossings alternate out -> in -> out along each column; pair them up.
    per = np.bincount(col, minlength=xc.size)
    rank = np.arange(col.size) - np.repeat(np.cumsum(per) - per, per)
    opens = rank % 2 == 0
    opens[-1:] = False
    opens[:-1] &= col[1:] == col[:-1]
    i = np.flatnonzero(opens)
    return col[i], y[i], y[i + 1]


@dataclass(frozen=True)
class Pairs:
    """Ordered pairs (i, j), i != j, closer than a radius: both (i, j) and (j, i) appear."""

    i: IntArray
    j: IntArray
    distance_m: FloatArray


_ALL_PAIRS_UP_TO = 16  # UAVs: up to here all n (n - 1) / 2 pairs are tested, beyond it sort-and-sweep


@functools.lru_cache(maxsize=_ALL_PAIRS_UP_TO + 1)
def _upper_pairs(n: int) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]]:
    iu, ju = np.triu_indices(n, 1)
    return iu.astype(np.intp), ju.astype(np.intp)


def pairs_within(x_m: FloatArray, y_m: FloatArray, radius_m: float) -> Pairs:
    """All ordered pairs within ``radius_m``; sort-and-sweep along the longer axis, so the cost grows
    with the number of close pairs, not with n^2, for a swarm strung out along a line."""
    x = np.asarray(x_m, dtype=float)
    y = np.asarray(y_m, dtype=float)
    n = x.size
    if n < 2:
        empty = np.zeros(0, dtype=np.intp)
        return Pairs(empty, empty.copy(), np.zeros(0))
    if n <= _ALL_PAIRS_UP_TO:
        # A few UAVs: every pair at once is cheaper than sorting (half the numpy calls).
        iu, ju = _upper_pairs(n)
        d = np.hypot(x[iu] - x[ju], y[iu] - y[ju])
        keep = d <= radius_m
        ia, ib, d = iu[keep], ju[keep], d[keep]
        return Pairs(np.concatenate([ia, ib]), np.concatenate([ib, ia]), np.concatenate([d, d]))
    # Array methods rather than the np.* functions, and argmax/argmin rather than max/min (a NaN wins
    # either way): on a few UAVs these cost a quarter.
    key = x if x[x.argmax()] - x[x.argmin()] >= y[y.argmax()] - y[y.argmin()] else y
    order = key.argsort(kind="stable")
    s = key[order]
    # Sorted UAV k pairs with the counts[k] UAVs after it up to ends[k], the first of them at k + 1.
    after = np.arange(1, n + 1)
    counts = s.searchsorted(s + radius_m, side="right") - after
    cum = counts.cumsum()
    starts = cum - counts
    a = (after - 1).repeat(counts)
    b = np.arange(int(cum[-1])) + (after - starts).repeat(counts)
    ia, ib = order[a], order[b]
    d = np.hypot(x[ia] - x[ib], y[ia] - y[ib])
    keep = d <= radius_m
    ia, ib, d = ia[keep], ib[keep], d[keep]
    return Pairs(np.concatenate([ia, ib]), np.concatenate([ib, ia]), np.concatenate([d, d]))


def wrap(a: npt.ArrayLike) -> FloatArray:
    """An angle in [-pi, pi): the one wrap of the code (heading.wrap_angle is it for one float; a heading of
    exactly pi is -pi everywhere)."""
    w: FloatArray = np.remainder(np.asarray(a, dtype=float) + _PI, _TWO_PI) - _PI
    return w


def polyline_from(points: Sequence[Sequence[float]]) -> PolylineBorder:
    """A border from points as a mission file gives them (YAML lists, integers among them): the border keeps a
    tuple of float pairs, so that it is immutable and compares by value like the rest of a mission."""
    return PolylineBorder(tuple((float(p[0]), float(p[1])) for p in points))

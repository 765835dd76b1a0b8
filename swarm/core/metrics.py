"""What a flight achieved, measured on trajectories alone (ground truth, never a controller's view).

- the paper's separation figure: min over time of min({d_ij / 2} U {d_if});
- collision episodes: a pair closer than 2 R_p, or a UAV within R_p of a border or outside the valley,
  each maximal run of consecutive steps counted once;
- coverage (Condition 3): the fraction of the valley between two x covered by the union of the R_a
  disks over the whole flight, with the uncovered x intervals;
- the fraction of steps at which Lemma 5's condition (8) holds.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np
import numpy.typing as npt

from swarm.core.geometry import OffsetBorder, Valley, cross_sections, pairs_within
from swarm.core.progress import ProgressField, progress_field

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]

# A swarm is deployed when no UAV's offset across the main heading moves more than this any more.
DEPLOYMENT_TOLERANCE_M = 0.1


@dataclass(frozen=True)
class Trajectory:
    """States at steps 0..K-1 of n UAVs; arrays of shape (K, n)."""

    t_s: FloatArray
    x_m: FloatArray
    y_m: FloatArray
    heading_rad: FloatArray
    speed_m_s: FloatArray

    @property
    def steps(self) -> int:
        return int(self.x_m.shape[0])

    @property
    def n(self) -> int:
        return int(self.x_m.shape[1])


@dataclass(frozen=True)
class Episode:
    kind: str  # "pair" or "border"
    uavs: tuple[int, ...]  # 1-based UAV numbers, as in the paper
    first_step: int
    last_step: int
    t_start_s: float
    x_m: float  # where it started (mean x of the UAVs involved)
    x_end_m: float  # where it ended
    worst_m: float  # smallest pair distance, or smallest border clearance (negative: outside)

    def as_dict(self) -> dict[str, object]:
        return {
            "kind": self.kind,
            "uavs": list(self.uavs),
            "first_step": self.first_step,
            "last_step": self.last_step,
            "t_start_s": self.t_start_s,
            "x_m": self.x_m,
            "x_end_m": self.x_end_m,
            "worst_m": self.worst_m,
        }


@dataclass(frozen=True)
class Coverage:
    fraction: float
    x_from_m: float
    x_to_m: float
    uncovered_m: list[tuple[float, float]] = field(default_factory=list)


def border_clearance(traj: Trajectory, valley: Valley) -> tuple[FloatArray, FloatArray, npt.NDArray[np.bool_]]:
    """Distance of every UAV at every step to the upper and lower border, and whether it is inside."""
    x, y = traj.x_m.ravel(), traj.y_m.ravel()
    du = valley.upper.nearest(x, y, math.inf).distance_m.reshape(traj.x_m.shape)
    dl = valley.lower.nearest(x, y, math.inf).distance_m.reshape(traj.x_m.shape)
    inside = valley.contains(x, y).reshape(traj.x_m.shape)
    return du, dl, inside


def separation_at(x_m: FloatArray, y_m: FloatArray, valley: Valley) -> float:
    """The paper's separation figure at one instant: min({d_ij / 2} U {d_if}), negative while a UAV is
    outside the valley."""
    x, y = np.asarray(x_m, dtype=float), np.asarray(y_m, dtype=float)
    du = valley.upper.nearest(x, y, math.inf).distance_m
    dl = valley.lower.nearest(x, y, math.inf).distance_m
    clearance = np.where(valley.contains(x, y), np.minimum(du, dl), -np.minimum(du, dl))
    d = np.hypot(x[:, None] - x[None, :], y[:, None] - y[None, :])
    np.fill_diagonal(d, np.inf)
    return float(min(d.min() / 2.0 if x.size > 1 else math.inf, clearance.min()))


def _runs(flags: npt.NDArray[np.bool_]) -> list[tuple[int, int]]:
    """(first, last) index of each run of True."""
    if not flags.any():
        return []
    padded = np.concatenate([[False], flags, [False]]).astype(np.int8)
    edges = np.flatnonzero(np.diff(padded))
    return [(int(a), int(b) - 1) for a, b in zip(edges[::2], edges[1::2], strict=True)]


@dataclass(frozen=True)
class SafetyReport:
    min_separation_m: float  # the paper's figure
    min_pair_distance_m: float
    min_border_distance_m: float
    episodes: list[Episode]


# Up to this many UAVs every pair at every step is measured at once (in blocks of steps); beyond, step by step
# with the neighbour search's sort-and-sweep.
_ALL_PAIRS_UP_TO = 64
_PAIRS_PER_BLOCK = 1 << 20


def _close_pairs(
    traj: Trajectory, radius_m: float, closer_than_m: float
) -> tuple[float, dict[tuple[int, int], list[tuple[int, float]]]]:
    """The least distance of any pair within ``radius_m`` at any step, and for each pair (i < j) the steps
    (and distances) at which it was closer than ``closer_than_m``, in step order."""
    pair_min = math.inf
    close: dict[tuple[int, int], list[tuple[int, float]]] = {}
    n = traj.n
    if 2 <= n <= _ALL_PAIRS_UP_TO:
        iu, ju = np.triu_indices(n, 1)
        block = max(1, _PAIRS_PER_BLOCK // iu.size)
        for a in range(0, traj.steps, block):
            xs, ys = traj.x_m[a : a + block], traj.y_m[a : a + block]
            d = np.hypot(xs[:, iu] - xs[:, ju], ys[:, iu] - ys[:, ju])  # as pairs_within measures them
            near = d <= radius_m
            if near.any():
                pair_min = min(pair_min, float(d[near].min()))
            for k, p in zip(*np.nonzero(near & (d < closer_than_m)), strict=True):
                close.setdefault((int(iu[p]), int(ju[p])), []).append((a + int(k), float(d[k, p])))
        return pair_min, close
    for k in range(traj.steps):
        pr = pairs_within(traj.x_m[k], traj.y_m[k], radius_m)
        if pr.distance_m.size:
            pair_min = min(pair_min, float(pr.distance_m.min()))
            hit = (pr.distance_m < closer_than_m) & (pr.i < pr.j)
            for i, j, d in zip(pr.i[hit], pr.j[hit], pr.distance_m[hit], strict=True):
                close.setdefault((int(i), int(j)), []).append((k, float(d)))
    return pair_min, close


def safety(traj: Trajectory, valley: Valley, safety_radius_m: float, sensing_radius_m: float) -> SafetyReport:
    """The paper's min separation and the collision episodes, judged on the trajectory alone (the ground truth,
    never what a controller believed). A pair closer than 2 R_p, or a UAV within R_p of a border or outside,
    counts once per maximal run of steps, so that a long brush is one episode and result.json can say where
    each began and ended."""
    du, dl, inside = border_clearance(traj, valley)
    border_d = np.minimum(du, dl)
    # A UAV outside the valley has a negative clearance: it has crossed its border.
    clearance = np.where(inside, border_d, -border_d)
    radius = max(2.0 * sensing_radius_m, 4.0 * safety_radius_m)
    pair_min, close = _close_pairs(traj, radius, 2.0 * safety_radius_m)
    episodes: list[Episode] = []
    for (i, j), hits in close.items():
        steps = np.zeros(traj.steps, dtype=bool)
        steps[[h[0] for h in hits]] = True
        dist = dict(hits)
        for a, b in _runs(steps):
            episodes.append(
                Episode(
                    "pair",
                    (i + 1, j + 1),
                    a,
                    b,
                    float(traj.t_s[a]),
                    float(0.5 * (traj.x_m[a, i] + traj.x_m[a, j])),
                    float(0.5 * (traj.x_m[b, i] + traj.x_m[b, j])),
                    min(dist[s] for s in range(a, b + 1)),
                )
            )
    bad = clearance < safety_radius_m
    for u in np.flatnonzero(bad.any(axis=0)):
        for a, b in _runs(bad[:, u]):
            episodes.append(
                Episode(
                    "border",
                    (int(u) + 1,),
                    a,
                    b,
                    float(traj.t_s[a]),
                    float(traj.x_m[a, u]),
                    float(traj.x_m[b, u]),
                    float(clearance[a : b + 1, u].min()),
                )
            )
    episodes.sort(key=lambda e: (e.first_step, e.uavs))
    border_min = float(np.min(clearance)) if clearance.size else math.inf
    return SafetyReport(
        min_separation_m=min(pair_min / 2.0, border_min),
        min_pair_distance_m=pair_min,
        min_border_distance_m=border_min,
        episodes=episodes,
    )


def densify(traj: Trajectory, max_gap_m: float) -> tuple[FloatArray, FloatArray]:
    """Every UAV position, with points added along each step's straight segment so that no two
    consecutive points are more than ``max_gap_m`` apart: the union of disks over continuous time."""
    x, y = traj.x_m, traj.y_m
    if traj.steps < 2:
        return x.ravel(), y.ravel()
    dx, dy = np.diff(x, axis=0), np.diff(y, axis=0)
    gap = float(np.nanmax(np.hypot(dx, dy)))
    pieces = max(1, math.ceil(gap / max_gap_m)) if math.isfinite(gap) else 1
    frac = np.arange(pieces) / pieces
    xs = x[:-1, None, :] + frac[None, :, None] * dx[:, None, :]
    ys = y[:-1, None, :] + frac[None, :, None] * dy[:, None, :]
    return np.concatenate([xs.ravel(), x[-1]]), np.concatenate([ys.ravel(), y[-1]])


@dataclass(frozen=True)
class _Segments:
    """The step segments a-b of every UAV with what the cut of each one's capsule needs per segment (its
    two straight sides, offset by r along the upward normal), sorted by the x where the capsule starts."""

    ax: FloatArray
    ay: FloatArray
    bx: FloatArray
    by: FloatArray
    uav: IntArray
    x_lo: FloatArray  # min(ax, bx) - r
    x_hi: FloatArray  # max(ax, bx) + r
    moving: npt.NDArray[np.bool_]  # not straight up or down
    dx: FloatArray  # bx - ax where moving, else 1 (a divisor)
    dy: FloatArray
    side_x: tuple[FloatArray, FloatArray]  # upper and lower side: the x and y of its first point
    side_y: tuple[FloatArray, FloatArray]


def _segments(traj: Trajectory, r: float) -> _Segments:
    n = traj.n
    # Every step of every UAV is a segment; the last position also stands alone.
    if traj.steps >= 2:
        ax, ay = traj.x_m[:-1].ravel(), traj.y_m[:-1].ravel()
        bx, by = traj.x_m[1:].ravel(), traj.y_m[1:].ravel()
    else:
        ax, ay = traj.x_m.ravel(), traj.y_m.ravel()
        bx, by = ax, ay
    uav = np.tile(np.arange(n, dtype=np.intp), ax.size // max(n, 1))
    ok = np.isfinite(ax) & np.isfinite(ay) & np.isfinite(bx) & np.isfinite(by)
    ax, ay, bx, by, uav = ax[ok], ay[ok], bx[ok], by[ok], uav[ok]
    seg_lo = np.minimum(ax, bx) - r
    order = np.argsort(seg_lo)
    ax, ay, bx, by, seg_lo, uav = ax[order], ay[order], bx[order], by[order], seg_lo[order], uav[order]
    dx, dy = bx - ax, by - ay
    length = np.hypot(dx, dy)
    moving = np.abs(dx) > 1e-12 * np.maximum(length, 1.0)
    safe_len = np.where(length > 0.0, length, 1.0)
    # Unit normal pointing up (+y); for a segment along +x or -x it is (0, 1).
    nx, ny = -dy / safe_len, dx / safe_len
    flip = ny < 0.0
    nx, ny = np.where(flip, -nx, nx), np.where(flip, -ny, ny)
    sides = [(ax + sign * r * nx, ay + sign * r * ny) for sign in (1.0, -1.0)]
    return _Segments(
        ax,
        ay,
        bx,
        by,
        uav,
        seg_lo,
        np.maximum(ax, bx) + r,
        moving,
        np.where(moving, dx, 1.0),
        dy,
        (sides[0][0], sides[1][0]),
        (sides[0][1], sides[1][1]),
    )


def _capsule_spans(xc: FloatArray, seg: _Segments, idx: IntArray, r: float) -> tuple[FloatArray, FloatArray]:
    """Where the vertical line x = xc[j] cuts the capsule of radius r around segment idx[j] (the ground a
    disk sweeps in one step): [low, high], NaN where it misses. The capsule is convex, so this is one
    interval, bounded by the two end disks and the segment's two copies offset by r along its normal."""
    low: FloatArray | None = None
    high: FloatArray | None = None
    for px, py in ((seg.ax[idx], seg.ay[idx]), (seg.bx[idx], seg.by[idx])):
        h = np.sqrt(r * r - (xc - px) ** 2)  # NaN outside the disk
        low = py - h if low is None else np.fmin(low, py - h)
        high = py + h if high is None else np.fmax(high, py + h)
    assert low is not None and high is not None
    moving, dx, dy = seg.moving[idx], seg.dx[idx], seg.dy[idx]
    for side, out in ((0, high), (1, low)):
        f = (xc - seg.side_x[side][idx]) / dx
        on = moving & (f >= 0.0) & (f <= 1.0)
        y = seg.side_y[side][idx] + f * dy
        if side == 0:
            high = np.fmax(out, np.where(on, y, np.nan))
        else:
            low = np.fmin(out, np.where(on, y, np.nan))
    return low, high


Spans = tuple[IntArray, FloatArray, FloatArray, IntArray]
# Spans already cut, by (radius, columns): one per trajectory, shared by the measures of one flight that cut
# the same columns (coverage and overlap of a mission), see mission_coverage.
SpanCache = dict[tuple[float, bytes], Spans]


def _swept_spans(traj: Trajectory, r: float, xc: FloatArray, cache: SpanCache | None = None) -> Spans:
    """Where each column x = xc (sorted) cuts the ground swept by the R_a disks: one row (column, low,
    high, UAV) per step segment that reaches the column."""
    key = (r, np.ascontiguousarray(xc, dtype=np.float64).tobytes())
    if cache is not None and key in cache:
        return cache[key]
    spans = _cut(traj, r, xc)
    if cache is not None:
        cache[key] = spans
    return spans


def _cut(traj: Trajectory, r: float, xc: FloatArray) -> Spans:
    seg = _segments(traj, r)
    seg_lo, seg_hi = seg.x_lo, seg.x_hi
    reach = float((seg_hi - seg_lo).max()) if seg_lo.size else 0.0
    # Candidates for column c: segments whose x-extent (+- r) starts within `reach` before it.
    lo_i = np.searchsorted(seg_lo, xc - reach, side="left")
    hi_i = np.searchsorted(seg_lo, xc, side="right")
    counts = hi_i - lo_i
    col = np.repeat(np.arange(xc.size), counts)
    starts = np.cumsum(counts) - counts
    idx = np.repeat(lo_i, counts) + (np.arange(int(counts.sum())) - np.repeat(starts, counts))
    near = seg_hi[idx] >= xc[col]
    col, idx = col[near], idx[near]
    with np.errstate(invalid="ignore"):
        span_lo, span_hi = _capsule_spans(xc[col], seg, idx, r)
    return col, span_lo, span_hi, seg.uav[idx]


def _merged(
    key: IntArray, lo: FloatArray, hi: FloatArray, keys: int, base: float, band: float
) -> tuple[FloatArray, IntArray, FloatArray, FloatArray, FloatArray]:
    """The length of the union of the intervals [lo, hi] that share a key, for every key in 0..keys-1.
    All intervals must lie within [base, base + band - 1]. Also the intervals sorted by (key, lo), as
    (key, shifted lo, running end of the union with each one, and before it), for the gaps."""
    # Shift each key into its own band of y so one running maximum merges the intervals of all
    # keys at once without mixing them.
    shift = key * band - base
    lo_s, hi_s = lo + shift, hi + shift
    # The bands are disjoint, so sorting by the shifted low end alone sorts by (key, low); stable, as
    # lexsort was, for the same order of equal ends.
    order = np.argsort(lo_s, kind="stable")
    key, lo_s, hi_s = key[order], lo_s[order], hi_s[order]
    running = np.maximum.accumulate(hi_s) if hi_s.size else hi_s
    before = np.concatenate([[-np.inf], running[:-1]])
    gained = np.maximum(0.0, hi_s - np.maximum(lo_s, before))
    covered = np.bincount(key, weights=gained, minlength=keys).astype(np.float64, copy=False)
    return covered, key, lo_s, running, before


def _merged_length(key: IntArray, lo: FloatArray, hi: FloatArray, keys: int, base: float, band: float) -> FloatArray:
    """The length of the union of the intervals that share a key, for every key (see :func:`_merged`)."""
    return _merged(key, lo, hi, keys, base, band)[0]


def _merged_runs(
    key: IntArray, lo: FloatArray, hi: FloatArray, keys: int, base: float, band: float
) -> tuple[FloatArray, IntArray, FloatArray, FloatArray, FloatArray]:
    """:func:`_merged_length`, with the intervals sorted by (key, lo) and the running end of the union
    before each one (for finding the gaps), back in y."""
    covered, key, lo_s, running, before = _merged(key, lo, hi, keys, base, band)
    return covered, key, lo_s - key * band + base, running - key * band + base, before - key * band + base


def coverage(
    traj: Trajectory,
    valley: Valley,
    coverage_radius_m: float,
    x_from_m: float,
    x_to_m: float,
    column_m: float = 0.05,
    tolerance_m: float = 1e-3,
    *,
    cache: SpanCache | None = None,
) -> Coverage:
    """Condition 3 over [x_from, x_to]: the valley cut into columns ``column_m`` wide; in each column,
    the exact length of its cross-section covered by the ground the R_a disks swept, step by step.
    ``cache``: a dict shared by the measures of this trajectory, so that columns are cut only once."""
    if not x_to_m > x_from_m:
        return Coverage(1.0, x_from_m, x_to_m, [])
    r = coverage_radius_m
    cols = max(1, math.ceil((x_to_m - x_from_m) / column_m))
    xc = x_from_m + (np.arange(cols) + 0.5) * (x_to_m - x_from_m) / cols
    top, bottom = valley.upper.y_at(xc), valley.lower.y_at(xc)
    width = np.maximum(top - bottom, 0.0)
    col, span_lo, span_hi, _ = _swept_spans(traj, r, xc, cache)
    lo = np.maximum(span_lo, bottom[col])
    hi = np.minimum(span_hi, top[col])
    keep = hi > lo  # False for NaN too
    col, lo, hi = col[keep], lo[keep], hi[keep]
    base = float(np.nanmin(bottom)) if bottom.size else 0.0
    band = float(np.nanmax(top)) - base + 1.0 if top.size else 1.0
    covered = _merged_length(col, lo, hi, cols, base, band)
    missing = width - covered
    total = float(width.sum())
    fraction = 1.0 if total <= 0.0 else float(np.clip(covered.sum() / total, 0.0, 1.0))
    step = (x_to_m - x_from_m) / cols
    uncovered = [
        (float(x_from_m + a * step), float(x_from_m + (b + 1) * step)) for a, b in _runs(missing > tolerance_m)
    ]
    return Coverage(fraction, x_from_m, x_to_m, uncovered)


@dataclass(frozen=True)
class AreaCoverage:
    """Coverage of a region that is not a function of x (a polygon, cut into columns)."""

    fraction: float
    area_m2: float  # of the region
    uncovered_m2: float
    x_from_m: float
    x_to_m: float
    uncovered_x: list[tuple[float, float]] = field(default_factory=list)  # columns with a gap
    # Gaps, as vertical strips (x of the column, low, high) of width ``column_m``.
    strips: list[tuple[float, float, float]] = field(default_factory=list)
    column_m: float = 0.05


def region_columns(
    outline: FloatArray, x_from_m: float, x_to_m: float, column_m: float
) -> tuple[FloatArray, IntArray, FloatArray, FloatArray]:
    """Columns over [x_from, x_to] and the polygon's cross-section intervals (column, low, high) in them."""
    lo_x = max(x_from_m, float(outline[:, 0].min()))
    hi_x = min(x_to_m, float(outline[:, 0].max()))
    cols = max(1, math.ceil((hi_x - lo_x) / column_m)) if hi_x > lo_x else 0
    xc = lo_x + (np.arange(cols) + 0.5) * (hi_x - lo_x) / max(cols, 1)
    col, a, b = cross_sections(outline, xc)
    return xc, col, a, b


def area_coverage(
    traj: Trajectory,
    outline: FloatArray,
    coverage_radius_m: float,
    x_from_m: float = -math.inf,
    x_to_m: float = math.inf,
    column_m: float = 0.05,
    tolerance_m: float = 1e-3,
    *,
    cache: SpanCache | None = None,
) -> AreaCoverage:
    """The fraction of a polygon (with x in [x_from, x_to]) covered by the ground the R_a disks swept.
    Exact along each column (the capsule of every step cut by the column's line, the polygon's cross-
    section cut the same way), sampled across columns ``column_m`` wide: the method of
    :func:`coverage`, for valleys that turn back on themselves."""
    xc, icol, ia, ib = region_columns(outline, x_from_m, x_to_m, column_m)
    if xc.size == 0 or ia.size == 0:
        return AreaCoverage(1.0, 0.0, 0.0, x_from_m, x_to_m, column_m=column_m)
    x0 = max(x_from_m, float(outline[:, 0].min()))
    x1 = min(x_to_m, float(outline[:, 0].max()))
    width_step = (x1 - x0) / xc.size
    col, span_lo, span_hi, _ = _swept_spans(traj, coverage_radius_m, xc, cache)
    lo, hi, key, _ = _clip_to_intervals(col, span_lo, span_hi, icol, ia, ib)
    y_base = float(ia.min())
    band = float(ib.max()) - y_base + 1.0
    covered, skey, slo, srun, sbefore = _merged_runs(key, lo, hi, ia.size, y_base, band)
    lengths = ib - ia
    missing = lengths - covered
    area = float(lengths.sum()) * width_step
    fraction = 1.0 if area <= 0.0 else float(np.clip(covered.sum() / lengths.sum(), 0.0, 1.0))
    per_col = np.bincount(icol, weights=missing, minlength=xc.size)
    gaps_x = [(x0 + a * width_step, x0 + (b + 1) * width_step) for a, b in _runs(per_col > tolerance_m)]
    strips = _gaps(skey, slo, srun, sbefore, icol, ia, ib, xc, tolerance_m)
    return AreaCoverage(
        fraction,
        area,
        max(0.0, float(missing.sum()) * width_step),
        x0,
        x1,
        gaps_x,
        strips,
        width_step,
    )


def _clip_to_intervals(
    col: IntArray, lo: FloatArray, hi: FloatArray, icol: IntArray, ia: FloatArray, ib: FloatArray
) -> tuple[FloatArray, FloatArray, IntArray, IntArray]:
    """Each span cut by every cross-section interval of its column: (low, high, interval, span)."""
    cols = int(max(col.max(initial=-1), icol.max(initial=-1))) + 1
    per = np.bincount(icol, minlength=cols)
    first = np.cumsum(per) - per  # intervals are sorted by column
    counts = per[col]
    span = np.repeat(np.arange(col.size), counts)
    starts = np.cumsum(counts) - counts
    interval = np.repeat(first[col], counts) + (np.arange(int(counts.sum())) - np.repeat(starts, counts))
    c_lo = np.maximum(lo[span], ia[interval])
    c_hi = np.minimum(hi[span], ib[interval])
    keep = c_hi > c_lo  # False for NaN too
    return c_lo[keep], c_hi[keep], interval[keep], span[keep]


def _gaps(
    key: IntArray,
    lo: FloatArray,
    running: FloatArray,
    before: FloatArray,
    icol: IntArray,
    ia: FloatArray,
    ib: FloatArray,
    xc: FloatArray,
    tolerance_m: float,
) -> list[tuple[float, float, float]]:
    """The uncovered pieces of each interval: before its first span, between spans, after its last."""
    out_col: list[IntArray] = []
    out_lo: list[FloatArray] = []
    out_hi: list[FloatArray] = []
    nint = ia.size
    has = np.zeros(nint, dtype=bool)
    has[key] = True
    # Intervals that no span reaches are gaps from end to end.
    out_col.append(icol[~has])
    out_lo.append(ia[~has])
    out_hi.append(ib[~has])
    if key.size:
        first = np.concatenate([[True], key[1:] != key[:-1]])
        lastk = np.concatenate([key[1:] != key[:-1], [True]])
        start_gap = np.where(first, lo - ia[key], lo - before)
        gap_lo = np.where(first, ia[key], before)
        sel = start_gap > tolerance_m
        out_col.append(icol[key[sel]])
        out_lo.append(gap_lo[sel])
        out_hi.append(lo[sel])
        end_gap = ib[key] - running
        sel = lastk & (end_gap > tolerance_m)
        out_col.append(icol[key[sel]])
        out_lo.append(running[sel])
        out_hi.append(ib[key[sel]])
    c = np.concatenate(out_col)
    a = np.concatenate(out_lo)
    b = np.concatenate(out_hi)
    return [(float(xc[i]), float(p), float(q)) for i, p, q in zip(c.tolist(), a.tolist(), b.tolist(), strict=True)]


def overlap_ratio(
    traj: Trajectory,
    valley: Valley,
    coverage_radius_m: float,
    x_from_m: float,
    x_to_m: float,
    column_m: float = 0.05,
    *,
    cache: SpanCache | None = None,
) -> float:
    """How many times over the covered ground was covered, less one: the sum over UAVs of the area each
    one's R_a disk swept (within the valley, for x in [x_from, x_to]) divided by the area they swept
    together, minus 1. 0: no two UAVs covered the same ground; 1: all of it twice on average."""
    if not x_to_m > x_from_m:
        return 0.0
    n = traj.n
    if valley.is_function_of_x:
        cols = max(1, math.ceil((x_to_m - x_from_m) / column_m))
        xc = x_from_m + (np.arange(cols) + 0.5) * (x_to_m - x_from_m) / cols
        top, bottom = valley.upper.y_at(xc), valley.lower.y_at(xc)
        icol = np.arange(cols)
        ia, ib = bottom, np.maximum(top, bottom)
    else:
        xc, icol, ia, ib = region_columns(valley.outline(), x_from_m, x_to_m, column_m)
    if ia.size == 0:
        return 0.0
    col, span_lo, span_hi, uav = _swept_spans(traj, coverage_radius_m, xc, cache)
    lo, hi, key, span = _clip_to_intervals(col, span_lo, span_hi, icol, ia, ib)
    y_base = float(np.nanmin(ia))
    band = float(np.nanmax(ib)) - y_base + 1.0
    together = _merged_length(key, lo, hi, ia.size, y_base, band).sum()
    if together <= 0.0:
        return 0.0
    each = _merged_length(key * n + uav[span], lo, hi, ia.size * n, y_base, band).sum()
    return float(each / together - 1.0)


def lemma5_fraction(traj: Trajectory, valley: Valley, coverage_radius_m: float) -> float:
    """Fraction of steps at which (8) holds: neighbours within 2 R_a, and UAVs 1 and n within R_a
    (in y) of their borders."""
    if traj.steps == 0:
        return 0.0
    gaps = np.hypot(np.diff(traj.x_m, axis=1), np.diff(traj.y_m, axis=1))
    chain = np.all(gaps < 2.0 * coverage_radius_m, axis=1)
    up = np.abs(traj.y_m[:, 0] - valley.upper.y_at(traj.x_m[:, 0])) < coverage_radius_m
    low = np.abs(traj.y_m[:, -1] - valley.lower.y_at(traj.x_m[:, -1])) < coverage_radius_m
    return float(np.mean(chain & up & low))


def final_x(traj: Trajectory, uavs: Sequence[int] | None = None) -> tuple[float, float]:
    """[min, max] of the final x of the UAVs (0-based ``uavs``; default, and when none is left, every one)."""
    last = traj.x_m[-1]
    if uavs:
        last = last[np.asarray(uavs, dtype=np.intp)]
    return float(np.min(last)), float(np.max(last))


def deployment(
    traj: Trajectory, tolerance_m: float, frame_rad: float = 0.0, settled_min_steps: int = 20
) -> tuple[float, int] | None:
    """Where the swarm reached its final deployment: the first step from which on every UAV's offset
    across the main heading ``frame_rad`` stays within ``tolerance_m`` of its final value, and the
    largest x along the main heading of any UAV then (the paper's "all x_i(t) < 10"). None when the
    swarm was settled for fewer than ``settled_min_steps`` steps at the end (it never settled)."""
    if traj.steps == 0:
        return None
    c, s = math.cos(frame_rad), math.sin(frame_rad)
    across = traj.y_m * c - traj.x_m * s
    along = traj.x_m * c + traj.y_m * s
    off = np.abs(across - across[-1]).max(axis=1)
    bad = np.flatnonzero(~(off <= tolerance_m))
    first = int(bad[-1]) + 1 if bad.size else 0
    if traj.steps - 1 - first < settled_min_steps:
        return None
    return float(np.max(along[first])), first


def time_to_pass(traj: Trajectory, x_m: float) -> float | None:
    """When every UAV had passed x (the time to cover the valley up to x), or None if they never did."""
    passed = np.flatnonzero(np.min(traj.x_m, axis=1) >= x_m)
    return float(traj.t_s[passed[0]]) if passed.size else None


class CoverageKind(StrEnum):
    FUNCTION = "valley between x_from and x_to"  # the valley is a function of x
    POLYGON = "valley polygon with x in [x_from, x_to]"  # a valley that turns back
    SWEEP_RANGE = "sweep range [f_n, f_n + q] between x_from and x_to"  # the line sweep


class CoverageOf(StrEnum):
    """What coverage is measured on: the ``valley``, or the ``sweep_range`` between the lower border and
    the first virtual border f_n + q (the paper's line sweep, where there is no upper border)."""

    VALLEY = "valley"
    SWEEP_RANGE = "sweep_range"


@dataclass(frozen=True)
class Task:
    """What a flight is judged against: the mission's valley, radii and coverage window, as parameters (a
    mission gives its own as ``Mission.task``)."""

    name: str
    valley: Valley
    coverage_radius_m: float  # R_a
    safety_radius_m: float  # R_p
    sensing_radius_m: float  # R_s
    coverage_from_x_m: float
    coverage_to_x_m: float | None = None  # None: the smallest final x (a valley that is a function of x)
    coverage_of: CoverageOf = CoverageOf.VALLEY
    sweep_offset_m: float | None = None  # q of the first virtual border f_n + q (a sweep range needs it)
    initial_heading_rad: float = 0.0  # the first main heading: deployment is measured across it


@dataclass(frozen=True)
class ProgressWindow:
    """Coverage of a polygon valley up to the progress of the UAV that got least far along it."""

    limit_m: float  # the smallest progress of the UAVs' final positions
    full_m: float  # the progress beyond which the window is the whole measured polygon
    fraction: float  # of the polygon in the window (the whole polygon's figure once limit >= full)
    area_m2: float  # of the window


@dataclass(frozen=True)
class MissionCoverage:
    kind: CoverageKind
    fraction: float
    x_from_m: float
    x_to_m: float
    uncovered_x: list[tuple[float, float]]
    uncovered_m2: float | None
    overlap: float
    area: AreaCoverage | None = None  # the polygon's columns (for the figure)
    valley: Valley | None = None  # the function-of-x valley measured on
    window: ProgressWindow | None = None  # a polygon valley's window by progress


def sweep_range(task: Task) -> Valley:
    """The band between the lower border and the first virtual border f_n + q."""
    assert task.sweep_offset_m is not None
    return Valley(OffsetBorder(task.valley.lower, task.sweep_offset_m), task.valley.lower)


def mission_coverage(
    traj: Trajectory, task: Task, x_from_m: float | None = None, window_uavs: Sequence[int] | None = None
) -> MissionCoverage:
    """Condition 3 as the mission asks for it: over [coverage_from_x, coverage_to_x or the smallest final
    x] of a valley that is a function of x (or of the sweep range), else over the valley's polygon with x
    in [coverage_from_x, coverage_to_x or its end]. ``window_uavs`` (0-based): whose final x may end the
    window (a vehicle a pilot took over stopped where the swarm had not finished: it must not shrink it)."""
    r = task.coverage_radius_m
    lo = task.coverage_from_x_m if x_from_m is None else x_from_m
    if task.coverage_of is CoverageOf.SWEEP_RANGE or task.valley.is_function_of_x:
        valley = sweep_range(task) if task.coverage_of is CoverageOf.SWEEP_RANGE else task.valley
        kind = CoverageKind.SWEEP_RANGE if task.coverage_of is CoverageOf.SWEEP_RANGE else CoverageKind.FUNCTION
        hi = final_x(traj, window_uavs)[0] if task.coverage_to_x_m is None else task.coverage_to_x_m
        cache: SpanCache = {}
        cov = coverage(traj, valley, r, lo, hi, cache=cache)
        ovl = overlap_ratio(traj, valley, r, lo, hi, cache=cache)
        return MissionCoverage(kind, cov.fraction, cov.x_from_m, cov.x_to_m, cov.uncovered_m, None, ovl, None, valley)
    hi = math.inf if task.coverage_to_x_m is None else task.coverage_to_x_m
    outline = task.valley.outline()
    cache = {}
    area = area_coverage(traj, outline, r, lo, hi, cache=cache)
    ovl = overlap_ratio(traj, task.valley, r, lo, hi, cache=cache)
    # No x ends the window of a valley that turns back: its progress does (swarm.core.progress). The whole
    # polygon stays the mission's coverage figure; the window is a figure of its own beside it.
    window = None if task.coverage_to_x_m is not None else progress_window(traj, task.valley, area, lo, hi, window_uavs)
    return MissionCoverage(
        CoverageKind.POLYGON,
        area.fraction,
        area.x_from_m,
        area.x_to_m,
        area.uncovered_x,
        area.uncovered_m2,
        ovl,
        area,
        window=window,
    )


def valley_progress(valley: Valley) -> ProgressField:
    """The progress field of a polygon valley from its entrance, the segment from the lower border's first
    point to the upper border's (the outline's last point and its first)."""
    outline = valley.outline()
    start_lower = (float(outline[-1, 0]), float(outline[-1, 1]))
    start_upper = (float(outline[0, 0]), float(outline[0, 1]))
    return progress_field(outline, (start_lower, start_upper))


def progress_window(
    traj: Trajectory,
    valley: Valley,
    area: AreaCoverage,
    x_from_m: float,
    x_to_m: float,
    window_uavs: Sequence[int] | None = None,
    column_m: float = 0.05,
) -> ProgressWindow:
    """The polygon's coverage up to the smallest progress of the final positions of ``window_uavs``
    (0-based; every UAV by default): the ground the whole swarm has passed. ``area`` is the polygon's
    coverage over [x_from, x_to] on columns ``column_m`` wide (its cross-sections and gaps are cut by the
    window)."""
    field = valley_progress(valley)
    uavs = np.asarray(window_uavs if window_uavs else range(traj.n), dtype=np.intp)
    finals_x, finals_y = _last_positions(traj)
    limit = float(np.min(field.at(finals_x[uavs], finals_y[uavs]))) if uavs.size else math.inf
    full = field.max_between(area.x_from_m, area.x_to_m)
    if limit >= full or area.area_m2 <= 0.0:
        return ProgressWindow(limit, full, area.fraction, area.area_m2)
    xc, icol, ia, ib = region_columns(valley.outline(), x_from_m, x_to_m, column_m)
    inside = field.length_within(xc[icol], ia, ib, limit)
    total = float(inside.sum())
    if area.strips:
        sx, slo, shi = np.asarray(area.strips, dtype=float).T
        missing = float(field.length_within(sx, slo, shi, limit).sum())
    else:
        missing = 0.0
    fraction = 1.0 if total <= 0.0 else float(np.clip(1.0 - missing / total, 0.0, 1.0))
    return ProgressWindow(limit, full, fraction, total * area.column_m)


def _last_positions(traj: Trajectory) -> tuple[FloatArray, FloatArray]:
    """Each UAV's last position with a value (a vehicle whose truth ended early keeps its last row)."""
    x, y = traj.x_m, traj.y_m
    ok = np.isfinite(x) & np.isfinite(y)
    last = np.where(ok.any(axis=0), traj.steps - 1 - np.argmax(ok[::-1], axis=0), 0)
    cols = np.arange(traj.n)
    return x[last, cols], y[last, cols]


def evaluate(
    traj: Trajectory, task: Task, law_start_step: int | None = None, window_uavs: Sequence[int] | None = None
) -> dict[str, object]:
    """Every figure of a flight, as the keys of ``result.json`` (without engine/timing keys).
    ``law_start_step``: the step from which the law flew (a plan's law start), for the collisions
    after it and the deployment. ``window_uavs``: see :func:`mission_coverage`."""
    rep = safety(traj, task.valley, task.safety_radius_m, task.sensing_radius_m)
    fx = final_x(traj)
    cov = mission_coverage(traj, task, window_uavs=window_uavs)
    out: dict[str, object] = {
        "mission": task.name,
        "uavs": traj.n,
        "min_separation": rep.min_separation_m,
        "min_pair_distance": rep.min_pair_distance_m,
        "min_border_distance": rep.min_border_distance_m,
        "collisions": len(rep.episodes),
        "collision_episodes": [e.as_dict() for e in rep.episodes],
        "coverage": cov.fraction,
        "coverage_x": [cov.x_from_m, cov.x_to_m],
        "coverage_of": cov.kind.value,
        "uncovered_x": [list(iv) for iv in cov.uncovered_x],
        "final_x": list(fx),
        "lemma5_fraction": (
            lemma5_fraction(traj, cov.valley, task.coverage_radius_m) if cov.valley is not None else None
        ),
        "overlap_ratio": cov.overlap,
        "steps": traj.steps - 1,
        "duration_s": float(traj.t_s[-1]) if traj.steps else 0.0,
    }
    if cov.uncovered_m2 is not None:
        out["uncovered_area_m2"] = cov.uncovered_m2
    if cov.window is not None:
        # What the swarm passed, by progress (the same as the whole polygon's once it has passed it all).
        out["coverage_passed"] = cov.window.fraction
        out["coverage_progress_m"] = [cov.window.limit_m, cov.window.full_m]
    dep = deployment(traj, DEPLOYMENT_TOLERANCE_M, task.initial_heading_rad)
    out["deployment_x"] = None if dep is None else dep[0]
    out["deployment_step"] = None if dep is None else dep[1]
    if law_start_step is not None:
        out["law_start_step"] = law_start_step
        out["collisions_after_law_start"] = sum(1 for e in rep.episodes if e.last_step >= law_start_step)
    # Coverage after the final deployment: the line sweep's figure (a swarm that flies in from afar).
    if law_start_step is not None and dep is not None and cov.kind is not CoverageKind.POLYGON and cov.x_to_m > dep[0]:
        after = mission_coverage(traj, task, x_from_m=dep[0], window_uavs=window_uavs)
        out["coverage_after_deployment"] = after.fraction
        out["coverage_after_deployment_x"] = [after.x_from_m, after.x_to_m]
        out["overlap_after_deployment"] = after.overlap
    return out

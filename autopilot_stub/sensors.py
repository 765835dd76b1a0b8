"""The barrier sensor: a ring of range beams around each vehicle, ray-cast against the valley's borders.

Pure and vectorised over vehicles. Conventions (what DISTANCE_SENSOR carries):

- ``beams`` beams, body-relative, beam 0 straight ahead along the vehicle's heading, beam j at
  j * 360/beams degrees **clockwise** from the nose (MAVLink yaw is clockwise seen from above). In the
  valley frame (counter-clockwise angles) beam j points at ``heading - j * 2 pi / beams``;
- each beam reads the distance to the first crossing of either border along it, up to the range
  (R_s); a vehicle outside the valley sees the border too (the first crossing on its way back in);
  ``inf`` when no border is crossed within range;
- DISTANCE_SENSOR fields: ``id`` = j, ``orientation`` = MAV_SENSOR_ROTATION_YAW_(45 j) for an
  8-beam ring, otherwise MAV_SENSOR_ROTATION_CUSTOM (100); the ``quaternion`` extension always holds
  the beam's rotation about the body z (down) axis, (cos(psi/2), 0, 0, sin(psi/2)) with psi = j*360/beams
  degrees; distances in whole cm.

Borders may be analytic (y = f(x)), sampled polylines of any shape, or offsets of either. Every border
becomes segments near the vehicle (an analytic one is sampled at most ``SAMPLE_SPACING_M`` apart in x:
the chord lies within kappa h^2 / 8 of the curve, 3e-5 m for the paper's valleys), and each segment is
tested only against the beams inside the angle it subtends from the vehicle, so the cost grows with
the segments within range plus the hits, not with beams x segments.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from swarm.core.geometry import Border, FunctionBorder, OffsetBorder, PolylineBorder, Valley

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]

SAMPLE_SPACING_M = 0.1  # an analytic border is sampled this finely in x (coarser only past MAX_SAMPLES)
MAX_SAMPLES = 4097  # per vehicle and border, for very long ranges
_U_TOLERANCE = 1e-9  # a beam through a vertex shared by two segments must not slip between them
_ANGLE_TOLERANCE_RAD = 1e-9
_DENSE_LIMIT = 4_000_000  # vehicles x polyline segments tested at once before going vehicle by vehicle

MAV_SENSOR_ROTATION_CUSTOM = 100


def beam_offsets_rad(beams: int) -> FloatArray:
    """Each beam's direction, clockwise from the vehicle's nose."""
    return np.arange(beams, dtype=np.float64) * (2.0 * math.pi / beams)


def beam_orientation(beams: int, beam: int) -> tuple[int, tuple[float, float, float, float]]:
    """MAV_SENSOR_ROTATION and the quaternion (w, x, y, z) of one beam of the ring."""
    psi = beam * 2.0 * math.pi / beams
    q = (math.cos(psi / 2.0), 0.0, 0.0, math.sin(psi / 2.0))
    orientation = beam if beams == 8 else MAV_SENSOR_ROTATION_CUSTOM  # YAW_0 .. YAW_315 are 0 .. 7
    return orientation, q


@dataclass(frozen=True)
class Segments:
    """Candidate border segments, each owned by one vehicle (the one it is near)."""

    owner: IntArray
    ax: FloatArray
    ay: FloatArray
    bx: FloatArray
    by: FloatArray

    @staticmethod
    def empty() -> Segments:
        z = np.zeros(0)
        return Segments(np.zeros(0, dtype=np.intp), z, z.copy(), z.copy(), z.copy())


def _sampled(y_at: object, x: FloatArray, y: FloatArray, range_m: FloatArray) -> Segments:
    """Segments of y = f(x) over [x - range, x + range] of each vehicle, keeping only those that
    may come within range (an end point within range + the segment's length)."""
    assert callable(y_at)
    reach = np.where(np.isfinite(range_m), range_m, 0.0)
    samples = int(min(MAX_SAMPLES, max(3, math.ceil(2.0 * float(reach.max(initial=0.0)) / SAMPLE_SPACING_M) + 1)))
    grid = np.linspace(-1.0, 1.0, samples)[None, :]
    rel_x = reach[:, None] * grid
    xs = x[:, None] + rel_x
    ys = np.asarray(y_at(xs), dtype=np.float64)
    with np.errstate(invalid="ignore"):
        near = np.hypot(rel_x, ys - y[:, None])
        length = np.hypot(np.diff(rel_x, axis=1), np.diff(ys, axis=1))
        keep = np.minimum(near[:, :-1], near[:, 1:]) <= reach[:, None] + length
    v, i = np.nonzero(keep)
    return Segments(v, xs[v, i], ys[v, i], xs[v, i + 1], ys[v, i + 1])


def _polyline(border: PolylineBorder, x: FloatArray, y: FloatArray, range_m: FloatArray) -> Segments:
    pts = np.asarray(border.points, dtype=np.float64)
    ax, ay, bx, by = pts[:-1, 0], pts[:-1, 1], pts[1:, 0], pts[1:, 1]
    owners: list[IntArray] = []
    idx: list[IntArray] = []
    chunk = max(1, _DENSE_LIMIT // max(1, ax.size))
    for start in range(0, x.size, chunk):
        sl = slice(start, start + chunk)
        d = _point_segment_distance(x[sl, None], y[sl, None], ax[None, :], ay[None, :], bx[None, :], by[None, :])
        v, s = np.nonzero(d <= range_m[sl, None])
        owners.append(v + start)
        idx.append(s)
    if not owners:
        return Segments.empty()
    o, s = np.concatenate(owners), np.concatenate(idx)
    return Segments(o, ax[s], ay[s], bx[s], by[s])


def border_segments(border: Border, x: FloatArray, y: FloatArray, range_m: FloatArray) -> Segments:
    """The pieces of ``border`` that may lie within each vehicle's range."""
    if isinstance(border, OffsetBorder):
        base = border_segments(border.base, x, y - border.offset_m, range_m)
        off = border.offset_m
        return Segments(base.owner, base.ax, base.ay + off, base.bx, base.by + off)
    if isinstance(border, PolylineBorder):
        return _polyline(border, x, y, range_m)
    if isinstance(border, FunctionBorder):
        return _sampled(border.expression, x, y, range_m)
    return _sampled(border.y_at, x, y, range_m)  # any other border that is a function of x


def _point_segment_distance(
    px: FloatArray, py: FloatArray, ax: FloatArray, ay: FloatArray, bx: FloatArray, by: FloatArray
) -> FloatArray:
    dx, dy = bx - ax, by - ay
    len2 = dx * dx + dy * dy
    u = np.clip(((px - ax) * dx + (py - ay) * dy) / np.where(len2 > 0.0, len2, 1.0), 0.0, 1.0)
    d: FloatArray = np.hypot(ax + u * dx - px, ay + u * dy - py)
    return d


def cast(
    segments: Segments,
    x: FloatArray,
    y: FloatArray,
    heading_rad: FloatArray,
    beams: int,
    range_m: FloatArray,
) -> FloatArray:
    """Distance along each beam (shape (vehicles, beams)) to the first segment it crosses within
    range; inf where it crosses none."""
    n = x.size
    out = np.full(n * beams, np.inf)
    with np.errstate(all="ignore"):
        o = segments.owner
        px, py, h, r = x[o], y[o], heading_rad[o], range_m[o]
        ax, ay, bx, by = segments.ax - px, segments.ay - py, segments.bx - px, segments.by - py
        # Keep segments that may reach within range: an end point within range + the length.
        ex, ey = bx - ax, by - ay
        keep = np.minimum(np.hypot(ax, ay), np.hypot(bx, by)) <= r + np.hypot(ex, ey)
        o = o[keep]
        h, r, ax, ay, bx, by, ex, ey = (a[keep] for a in (h, r, ax, ay, bx, by, ex, ey))
        if o.size == 0:
            return out.reshape(n, beams)
        step = 2.0 * math.pi / beams
        two_pi = 2.0 * math.pi
        # Clockwise angle from the nose of each end point, and the (shorter) arc the segment subtends.
        beta_a = np.remainder(h - np.arctan2(ay, ax), two_pi)
        beta_b = np.remainder(h - np.arctan2(by, bx), two_pi)
        d = np.remainder(beta_b - beta_a + math.pi, two_pi) - math.pi
        lo = beta_a + np.minimum(d, 0.0) - _ANGLE_TOLERANCE_RAD
        hi = lo + np.abs(d) + 2.0 * _ANGLE_TOLERANCE_RAD
        first = np.ceil(lo / step).astype(np.intp)
        count = np.floor(hi / step).astype(np.intp) - first + 1
        # A segment through (or touching) the vehicle subtends no definite arc: try every beam.
        touching = (np.abs(ax * ey - ay * ex) <= 1e-9 * np.hypot(ex, ey)) & (ax * bx + ay * by <= 1e-18)
        touching |= np.minimum(np.hypot(ax, ay), np.hypot(bx, by)) <= 1e-9
        first = np.where(touching, 0, first)
        count = np.clip(np.where(touching, beams, count), 0, beams)
        total = int(count.sum())
        if total == 0:
            return out.reshape(n, beams)
        seg = np.repeat(np.arange(o.size), count)
        starts = np.cumsum(count) - count
        beam = np.remainder(first[seg] + (np.arange(total) - starts[seg]), beams)
        # The beam's direction in the valley frame (counter-clockwise): heading - offset.
        phi = h[seg] - beam * step
        cx, cy = np.cos(phi), np.sin(phi)
        sax, say = ax[seg], ay[seg]
        ex, ey = ex[seg], ey[seg]
        denom = cx * ey - cy * ex
        t = (sax * ey - say * ex) / denom  # along the beam
        u = (sax * cy - say * cx) / denom  # along the segment
        hit = (np.abs(denom) > 1e-15) & (u >= -_U_TOLERANCE) & (u <= 1.0 + _U_TOLERANCE) & (t >= -1e-9) & (t <= r[seg])
        key = o[seg[hit]] * beams + beam[hit]
        np.minimum.at(out, key, np.maximum(t[hit], 0.0))
    return out.reshape(n, beams)


@dataclass(frozen=True)
class Ring:
    """One ring reading per vehicle: distances (vehicles, beams), inf for nothing within range, and
    which border each beam sees (0 upper, 1 lower, -1 none)."""

    distance_m: FloatArray
    border: npt.NDArray[np.int8]


def ring(
    valley: Valley,
    x_m: FloatArray,
    y_m: FloatArray,
    heading_rad: FloatArray,
    beams: int,
    range_m: FloatArray | float,
) -> Ring:
    """The barrier sensor of every vehicle: each beam's distance to the nearer border crossing."""
    x = np.asarray(x_m, dtype=np.float64)
    y = np.asarray(y_m, dtype=np.float64)
    h = np.asarray(heading_rad, dtype=np.float64)
    r = np.broadcast_to(np.asarray(range_m, dtype=np.float64), x.shape).copy()
    if x.size == 0:
        return Ring(np.zeros((0, beams)), np.zeros((0, beams), dtype=np.int8))
    up = cast(border_segments(valley.upper, x, y, r), x, y, h, beams, r)
    low = cast(border_segments(valley.lower, x, y, r), x, y, h, beams, r)
    dist = np.minimum(up, low)
    which = np.where(np.isinf(dist), -1, np.where(up <= low, 0, 1)).astype(np.int8)
    return Ring(dist, which)


def centimetres(distance_m: FloatArray, range_m: float) -> tuple[npt.NDArray[np.int64], int, int]:
    """DISTANCE_SENSOR's (current_distance, min_distance, max_distance) in cm: a hit is rounded to
    whole cm and kept within [min, max] (touching the border reads 1 cm, the minimum); no hit
    within range reads max + 1."""
    max_cm = min(65534, round(range_m * 100.0))
    min_cm = 1
    cm = np.where(
        np.isfinite(distance_m),
        np.clip(np.rint(np.where(np.isfinite(distance_m), distance_m, 0.0) * 100.0), min_cm, max_cm),
        max_cm + 1,
    )
    return cm.astype(np.int64), min_cm, max_cm

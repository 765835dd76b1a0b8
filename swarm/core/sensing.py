"""From raw barrier-sensor readings to what the law needs: the nearest point of each border.

A controller does not know the borders; it sees them through a ring of range beams (MAVLink
DISTANCE_SENSOR). :func:`borders_from_beams` turns one ring into at most one point per border, in the
valley frame:

1. each beam that hits within range gives a hit point;
2. the nearest point of a border lies where its distance function has a minimum along the ring; we take
   the nearest hit and refine it by projecting the UAV onto the two segments joining that hit to its
   neighbours' hits (exact for a straight border, off by curvature x spacing^2 otherwise);
3. the refined point is the *upper* border's when it lies to the left of the swarm's main heading
   (the +y side of the UAV in the valley frame; in a valley that turns, the +y' side of the heading frame
   the law runs in), the *lower* one's otherwise. Only local minima of the range along the ring count, so
   one border seen by many beams gives one point. Inside a valley whose borders are less steep than 45
   degrees to the main heading the normal from a UAV to a border always points that way.

Pure functions, valley frame, metres and radians.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass


@dataclass(frozen=True)
class Beam:
    """One range beam: its direction in the valley frame and the distance it measured (None: no hit)."""

    direction_rad: float
    distance_m: float | None


@dataclass(frozen=True)
class BorderPoints:
    upper: tuple[float, float] | None
    lower: tuple[float, float] | None


def _project(px: float, py: float, a: tuple[float, float], b: tuple[float, float]) -> tuple[float, float]:
    dx, dy = b[0] - a[0], b[1] - a[1]
    den = dx * dx + dy * dy
    if den <= 0.0:
        return a
    u = min(1.0, max(0.0, ((px - a[0]) * dx + (py - a[1]) * dy) / den))
    return a[0] + u * dx, a[1] + u * dy


def _on_circle(
    x: float, y: float, a: tuple[float, float], b: tuple[float, float], c: tuple[float, float]
) -> tuple[float, float] | None:
    """The nearest point to (x, y) of the circle through a, b, c, if it lies on the arc a-b-c."""
    ax, ay = a[0] - b[0], a[1] - b[1]
    cx, cy = c[0] - b[0], c[1] - b[1]
    den = 2.0 * (ax * cy - ay * cx)
    span = max(math.hypot(ax, ay), math.hypot(cx, cy))
    if abs(den) < 1e-9 * span * span:  # collinear: a straight border, the chords are exact
        return None
    a2, c2 = ax * ax + ay * ay, cx * cx + cy * cy
    ox, oy = (cy * a2 - ay * c2) / den, (ax * c2 - cx * a2) / den  # centre, relative to b
    r = math.hypot(ox, oy)
    px, py = x - b[0] - ox, y - b[1] - oy
    dp = math.hypot(px, py)
    if dp == 0.0 or r > 1e4 * span:
        return None
    qx, qy = ox + r * px / dp, oy + r * py / dp
    # On the arc from a to c through b: the same side of chord a-c as b.
    side_b = ax * cy - ay * cx
    side_q = (ax - qx) * (cy - qy) - (ay - qy) * (cx - qx)
    if side_b * side_q < 0.0:
        return None
    return qx + b[0], qy + b[1]


def _refined(x: float, y: float, hits: list[tuple[float, float] | None], k: int) -> tuple[float, float]:
    """The nearest point near hit[k]: on the circle through it and its two ring neighbours' hits (exact
    for a border of constant curvature, close for a smooth one), else on the chords to them."""
    n = len(hits)
    centre = hits[k]
    assert centre is not None
    before, after = hits[(k - 1) % n], hits[(k + 1) % n]
    if before is not None and after is not None and n >= 3:
        q = _on_circle(x, y, before, centre, after)
        if q is not None:
            return q
    best, best_d = centre, math.hypot(centre[0] - x, centre[1] - y)
    for j in ((k - 1) % n, (k + 1) % n):
        other = hits[j]
        if other is None or j == k:
            continue
        q = _project(x, y, centre, other)
        d = math.hypot(q[0] - x, q[1] - y)
        if d < best_d:
            best, best_d = q, d
    return best


def border_points(x_m: float, y_m: float, beams: Sequence[Beam], max_range_m: float) -> list[tuple[float, float]]:
    """Every foot of a normal from the UAV to a border that the ring of ``beams`` (in ring order) shows:
    the refined local minima of the range along the ring, nearest first."""
    hits: list[tuple[float, float] | None] = []
    for beam in beams:
        d = beam.distance_m
        if d is None or not math.isfinite(d) or d < 0.0 or d > max_range_m or not math.isfinite(beam.direction_rad):
            hits.append(None)
        else:
            hits.append((x_m + d * math.cos(beam.direction_rad), y_m + d * math.sin(beam.direction_rad)))
    ranges = [math.inf if h is None else math.hypot(h[0] - x_m, h[1] - y_m) for h in hits]
    n = len(hits)
    found: list[tuple[float, float, float]] = []  # (distance, x, y)
    for k, h in enumerate(hits):
        d = ranges[k]
        # Only a local minimum of the range along the ring is the foot of a normal to a border.
        if h is None or d > ranges[(k - 1) % n] or d > ranges[(k + 1) % n]:
            continue
        q = _refined(x_m, y_m, hits, k)
        dq = math.hypot(q[0] - x_m, q[1] - y_m)
        # A point exactly abreast keeps the side of its beam's hit.
        found.append((min(d, dq), q[0], q[1]) if dq > 1e-9 else (d, h[0], h[1]))
    return [(px, py) for _, px, py in sorted(found)]


def side_of(x_m: float, y_m: float, point: tuple[float, float], frame_rad: float) -> float:
    """The sine of the point's bearing from the UAV relative to main heading ``frame_rad``: > 0 to its
    left, < 0 to its right, near 0 straight ahead or behind."""
    dx, dy = point[0] - x_m, point[1] - y_m
    d = math.hypot(dx, dy)
    if d == 0.0:
        return 0.0
    return (dy * math.cos(frame_rad) - dx * math.sin(frame_rad)) / d


def split(x_m: float, y_m: float, feet: Sequence[tuple[float, float]], frame_rad: float = 0.0) -> BorderPoints:
    """The nearest of ``feet`` (nearest first) to the left of main heading ``frame_rad`` as ``upper``,
    the nearest to its right as ``lower``."""
    up: tuple[float, float] | None = None
    low: tuple[float, float] | None = None
    for q in feet:
        if side_of(x_m, y_m, q, frame_rad) > 0.0:
            up = up or q
        else:
            low = low or q
    return BorderPoints(upper=up, lower=low)


def borders_from_beams(
    x_m: float, y_m: float, beams: Sequence[Beam], max_range_m: float, frame_rad: float = 0.0
) -> BorderPoints:
    """The nearest point of each border that the ring of ``beams`` (in ring order) shows; ``upper`` is
    the one to the left of main heading ``frame_rad``."""
    return split(x_m, y_m, border_points(x_m, y_m, beams, max_range_m), frame_rad)

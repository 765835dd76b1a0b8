"""Coverage of valleys that turn back (polygons), overlap ratio and deployment (swarm/core/metrics.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm.core import expr, metrics
from swarm.core.geometry import FunctionBorder, Valley, _inside_polygon, cross_sections, polyline_from
from swarm.core.metrics import Trajectory

# A U: the hill (upper) from (0, 10) east, round x = 60, back west at y = 20; the outer border around.
HILL = [(0.0, 10.0), (60.0, 10.0), (60.0, 20.0), (0.0, 20.0)]
OUTER = [(0.0, -10.0), (80.0, -10.0), (80.0, 40.0), (0.0, 40.0)]
U = Valley(polyline_from(HILL), polyline_from(OUTER))


def test_cross_sections_of_the_u() -> None:
    col, lo, hi = cross_sections(U.outline(), np.array([30.0, 70.0]))
    # West of the hill's end two intervals (the two legs), east of it one (the turn).
    assert col.tolist() == [0, 0, 1]
    assert lo.tolist() == pytest.approx([-10.0, 20.0, -10.0]) and hi.tolist() == pytest.approx([10.0, 40.0, 40.0])


def wander(seed: int, steps: int = 120) -> Trajectory:
    """Three UAVs wandering round the U."""
    rng = np.random.default_rng(seed)
    s = np.linspace(0.0, 1.0, steps)[:, None]
    # Along the U's centre line (east on y = 0, up at x = 70, west on y = 30), with noise.
    t = s * 190.0
    x = np.where(t < 70, t, np.where(t < 100, 70.0, 70.0 - (t - 100)))
    y = np.where(t < 70, 0.0, np.where(t < 100, t - 70, 30.0))
    x = x + np.array([0.0, 2.0, -2.0]) + rng.normal(0, 1.0, (steps, 3))
    y = y + np.array([6.0, 0.0, -6.0]) + rng.normal(0, 1.0, (steps, 3))
    return Trajectory(np.arange(steps) * 0.5, x, y, np.zeros_like(x), np.ones_like(x))


def brute_fraction(traj: Trajectory, outline: np.ndarray, r: float, x_from: float, h: float) -> float:
    """Independent: a grid of points, each covered when within r of some flown segment."""
    gx, gy = np.meshgrid(np.arange(x_from + h / 2, 80.0, h), np.arange(-10 + h / 2, 40.0, h))
    px, py = gx.ravel(), gy.ravel()
    inside = _inside_polygon(px, py, outline)
    px, py = px[inside], py[inside]
    ax, ay, bx, by = traj.x_m[:-1].ravel(), traj.y_m[:-1].ravel(), traj.x_m[1:].ravel(), traj.y_m[1:].ravel()
    dx, dy = bx - ax, by - ay
    covered = np.zeros(px.size, dtype=bool)
    for k in range(0, px.size, 2000):
        qx, qy = px[k : k + 2000, None], py[k : k + 2000, None]
        u = np.clip(((qx - ax) * dx + (qy - ay) * dy) / np.maximum(dx * dx + dy * dy, 1e-12), 0, 1)
        covered[k : k + 2000] = (np.hypot(ax + u * dx - qx, ay + u * dy - qy) <= r).any(axis=1)
    return float(covered.mean())


@pytest.mark.parametrize("seed", [1, 2])
def test_area_coverage_agrees_with_brute_force(seed: int) -> None:
    traj = wander(seed)
    got = metrics.area_coverage(traj, U.outline(), 5.0, 5.0, column_m=0.1)
    want = brute_fraction(traj, U.outline(), 5.0, 5.0, 0.25)
    assert got.fraction == pytest.approx(want, abs=0.005)
    assert 0.5 < got.fraction < 0.99  # a case with real gaps, so the agreement means something
    # The area of the region: the U less the hill, east of x = 5.
    assert got.area_m2 == pytest.approx(75 * 50 - 55 * 10, rel=1e-3)
    assert got.uncovered_m2 == pytest.approx((1 - got.fraction) * got.area_m2, rel=1e-6)
    # The gaps it reports are uncovered ground: no strip lies within r of the flight.
    for x, lo, hi in got.strips[:: max(1, len(got.strips) // 50)]:
        mid = 0.5 * (lo + hi)
        d = np.hypot(traj.x_m.ravel() - x, traj.y_m.ravel() - mid)
        assert d.min() > 5.0 - 1.0  # sampled positions only: the segments between can reach a bit nearer


def test_area_coverage_of_a_function_valley_equals_the_column_method() -> None:
    valley = Valley(FunctionBorder(expr.parse("10 + 3*sin(0.1*x)")), FunctionBorder(expr.parse("-10")))
    traj = wander(3)
    xs = np.linspace(0.0, 60.0, 601)
    outline = np.vstack(
        [np.column_stack([xs, valley.upper.y_at(xs)]), np.column_stack([xs, valley.lower.y_at(xs)])[::-1]]
    )
    a = metrics.area_coverage(traj, outline, 5.0, 5.0, 55.0)
    b = metrics.coverage(traj, valley, 5.0, 5.0, 55.0)
    assert a.fraction == pytest.approx(b.fraction, abs=2e-3)


def lanes(ys: list[float], steps: int = 121) -> Trajectory:
    xs = np.linspace(-10.0, 110.0, steps)
    x = np.repeat(xs[:, None], len(ys), axis=1)
    y = np.repeat(np.array(ys, dtype=float)[None, :], steps, axis=0)
    return Trajectory(np.arange(steps) * 0.5, x, y, np.zeros_like(x), np.ones_like(x))


def corridor(half: float) -> Valley:
    return Valley(FunctionBorder(expr.parse(str(half))), FunctionBorder(expr.parse(str(-half))))


def test_overlap_ratio_of_parallel_lanes() -> None:
    # Lanes 3 apart with R_a = 2 in a corridor 12 wide: bands [-6,-2], [-3,1], [0,4], [3,7]->[3,6] sum to
    # 4 + 4 + 4 + 3 = 15 over a union of 12: ratio 15/12 - 1.
    got = metrics.overlap_ratio(lanes([-4.0, -1.0, 2.0, 5.0]), corridor(6.0), 2.0, 0.0, 100.0)
    assert got == pytest.approx(15 / 12 - 1, abs=1e-6)
    # Lanes that do not overlap: 0.
    assert metrics.overlap_ratio(lanes([-4.0, 4.0]), corridor(6.0), 2.0, 0.0, 100.0) == pytest.approx(0.0, abs=1e-9)


def test_deployment_is_where_the_offsets_stop_moving() -> None:
    steps = 200
    x = np.repeat(np.linspace(0, 99.5, steps)[:, None], 2, axis=1)
    settle = np.exp(-np.arange(steps) / 20.0)
    y = np.stack([5.0 - 4.0 * settle, -5.0 + 2.0 * settle], axis=1)
    traj = Trajectory(np.arange(steps) * 0.5, x, y, np.zeros_like(x), np.ones_like(x))
    got = metrics.deployment(traj, 0.1)
    assert got is not None
    x_dep, step = got
    # UAV 1 is the slower to settle: 4 exp(-k/20) <= 0.1 from k = 20 ln 40 on.
    assert step == math.ceil(20 * math.log(40.0))
    assert x_dep == pytest.approx(x[step, 0])
    # A swarm that never settles has no deployment.
    wobble = Trajectory(traj.t_s, x, y + np.sin(np.arange(steps) / 3.0)[:, None], traj.heading_rad, traj.speed_m_s)
    assert metrics.deployment(wobble, 0.1) is None


def test_time_to_pass() -> None:
    traj = lanes([0.0, 1.0])
    assert metrics.time_to_pass(traj, 50.0) == pytest.approx(30.0)  # x = -10 + 2 t
    assert metrics.time_to_pass(traj, 500.0) is None

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm.core import expr, metrics
from swarm.core.geometry import FunctionBorder, Valley
from swarm.core.metrics import Trajectory


def corridor(half_width: float = 10.0) -> Valley:
    return Valley(FunctionBorder(expr.parse(str(half_width))), FunctionBorder(expr.parse(str(-half_width))))


def lanes(ys: list[float], x0: float = -10.0, x1: float = 110.0, steps: int = 121) -> Trajectory:
    xs = np.linspace(x0, x1, steps)
    x = np.repeat(xs[:, None], len(ys), axis=1)
    y = np.repeat(np.array(ys, dtype=float)[None, :], steps, axis=0)
    t = np.arange(steps) * 0.5
    return Trajectory(t, x, y, np.zeros_like(x), np.ones_like(x))


def test_coverage_of_overlapping_lanes_is_full() -> None:
    cov = metrics.coverage(lanes([6.0, 0.0, -6.0]), corridor(), 7.0, 0.0, 100.0)
    assert cov.fraction == pytest.approx(1.0, abs=1e-12)
    assert cov.uncovered_m == []


def test_coverage_measures_a_gap_between_lanes_exactly() -> None:
    # disks at y = +-8 with R_a = 7 cover [1, 10] and [-10, -1]: 18 of 20 m.
    cov = metrics.coverage(lanes([8.0, -8.0]), corridor(), 7.0, 0.0, 100.0)
    assert cov.fraction == pytest.approx(0.9, abs=1e-9)
    assert len(cov.uncovered_m) == 1
    a, b = cov.uncovered_m[0]
    assert a == pytest.approx(0.0) and b == pytest.approx(100.0)


def test_coverage_finds_where_the_valley_bulges_beyond_reach() -> None:
    bulge = Valley(FunctionBorder(expr.parse("5 + 10*exp(-((x-50)/5)**2)")), FunctionBorder(expr.parse("-5")))
    cov = metrics.coverage(lanes([0.0]), bulge, 7.0, 0.0, 100.0)
    assert 0.9 < cov.fraction < 1.0
    assert len(cov.uncovered_m) == 1
    a, b = cov.uncovered_m[0]
    assert 40 < a < 50 < b < 60
    # upper - 7 > 0 where exp(...) > 0.2: |x - 50| < 5 sqrt(ln 5) = 6.34
    assert a == pytest.approx(50 - 5 * math.sqrt(math.log(5)), abs=0.06)


def test_coverage_counts_the_ground_between_samples() -> None:
    # one sample every 10 m, R_a = 7: the disks alone leave gaps; the flown segments do not.
    cov = metrics.coverage(lanes([0.0], steps=13), corridor(5.0), 7.0, 0.0, 100.0)
    assert cov.fraction == pytest.approx(1.0, abs=1e-12)


def test_a_close_pass_is_one_pair_episode() -> None:
    steps = 41
    t = np.arange(steps) * 0.5
    x = np.stack([np.linspace(0, 40, steps), np.linspace(0, 40, steps)], axis=1)
    gap = 1.5 + np.abs(np.linspace(-3, 3, steps))  # 4.5 .. 1.5 .. 4.5
    y = np.stack([gap / 2, -gap / 2], axis=1)
    traj = Trajectory(t, x, y, np.zeros_like(x), np.ones_like(x))
    rep = metrics.safety(traj, corridor(), 1.0, 7.0)
    assert [e.kind for e in rep.episodes] == ["pair"]
    ep = rep.episodes[0]
    assert ep.uavs == (1, 2) and ep.worst_m == pytest.approx(1.5)
    assert ep.last_step - ep.first_step + 1 == int(np.sum(gap < 2.0))
    assert rep.min_pair_distance_m == pytest.approx(1.5)
    assert rep.min_separation_m == pytest.approx(0.75)


def test_leaving_the_valley_is_a_border_episode_with_negative_clearance() -> None:
    traj = lanes([0.0, 5.0])
    y = traj.y_m.copy()
    y[50:60, 1] = 12.0  # two metres above the upper border
    traj = Trajectory(traj.t_s, traj.x_m, y, traj.heading_rad, traj.speed_m_s)
    rep = metrics.safety(traj, corridor(), 1.0, 7.0)
    border = [e for e in rep.episodes if e.kind == "border"]
    assert len(border) == 1 and border[0].uavs == (2,)
    assert border[0].first_step == 50 and border[0].last_step == 59
    assert border[0].worst_m == pytest.approx(-2.0)
    assert rep.min_separation_m == pytest.approx(-2.0)


def test_lemma5_condition() -> None:
    ok = lanes([5.0, 0.0, -5.0])  # neighbours 5 apart, extremes 5 from their borders
    assert metrics.lemma5_fraction(ok, corridor(), 7.0) == 1.0
    far = lanes([9.0, -9.0])  # 18 apart > 2 R_a
    assert metrics.lemma5_fraction(far, corridor(), 7.0) == 0.0
    away = lanes([2.0, -6.0])  # UAV 1 is 8 below its border
    assert metrics.lemma5_fraction(away, corridor(), 7.0) == 0.0


def test_final_x() -> None:
    traj = lanes([1.0, -1.0])
    assert metrics.final_x(traj) == (110.0, 110.0)


def test_coverage_agrees_with_brute_force_on_a_wandering_flight() -> None:
    rng = np.random.default_rng(7)
    steps, n = 60, 3
    heading = np.cumsum(rng.normal(0, 0.4, (steps, n)), axis=0)
    x = np.cumsum(np.abs(np.cos(heading)) * 1.5, axis=0)
    y = np.array([6.0, 0.0, -6.0]) + np.cumsum(np.sin(heading) * 1.5, axis=0)
    traj = Trajectory(np.arange(steps) * 0.5, x, y, heading, np.ones_like(x))
    valley = corridor(12.0)
    x_to = float(x[-1].min())
    cov = metrics.coverage(traj, valley, 3.0, 5.0, x_to, column_m=0.5)
    # Brute force: a grid of points, each covered when within R_a of some flown segment.
    gx, gy = np.meshgrid(np.linspace(5.0, x_to, 300), np.linspace(-12, 12, 241))
    px, py = gx.ravel()[:, None], gy.ravel()[:, None]
    ax, ay, bx, by = x[:-1].ravel(), y[:-1].ravel(), x[1:].ravel(), y[1:].ravel()
    dx, dy = bx - ax, by - ay
    u = np.clip(((px - ax) * dx + (py - ay) * dy) / np.maximum(dx * dx + dy * dy, 1e-12), 0, 1)
    covered = (np.hypot(ax + u * dx - px, ay + u * dy - py) <= 3.0).any(axis=1)
    assert cov.fraction == pytest.approx(covered.mean(), abs=0.01)
    assert 0.3 < cov.fraction < 0.99


def test_close_pairs_at_once_and_step_by_step_agree(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every pair at every step at once (a few UAVs) finds what the per-step neighbour search finds, to the bit."""
    rng = np.random.default_rng(7)
    walk = np.cumsum(rng.normal(0.0, 0.4, size=(300, 12, 2)), axis=0) + rng.uniform(0.0, 12.0, size=(1, 12, 2))
    walk[40, 3] = np.nan  # a lost fix is no pair
    t = np.arange(300) * 0.5
    traj = Trajectory(t, walk[..., 0], walk[..., 1], np.zeros((300, 12)), np.zeros((300, 12)))
    at_once = metrics._close_pairs(traj, 14.0, 2.0)
    monkeypatch.setattr(metrics, "_ALL_PAIRS_UP_TO", 0)
    step_by_step = metrics._close_pairs(traj, 14.0, 2.0)
    assert at_once[1] and at_once == step_by_step

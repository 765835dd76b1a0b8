from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm.core import expr
from swarm.core.geometry import (
    FunctionBorder,
    OffsetBorder,
    PolylineBorder,
    Valley,
    nearest_each,
    pairs_within,
    polyline_from,
    wrap,
)

UPPER = FunctionBorder(expr.parse("15*cos(0.04*x) + 12"))
LOWER = FunctionBorder(expr.parse("12.5*sin(0.03*x + 1.5) - 17.5"))
WIGGLY = FunctionBorder(expr.parse("3*sin(0.5*x) + 0.2*x"))


def brute_nearest(border: FunctionBorder, px: float, py: float, half: float) -> tuple[float, float, float]:
    """Dense sampling, then golden-section refinement around the best sample: slow and independent."""
    xs = np.linspace(px - half, px + half, 200_001)
    d2 = (xs - px) ** 2 + (border.y_at(xs) - py) ** 2
    k = int(np.argmin(d2))
    a, b = xs[max(k - 1, 0)], xs[min(k + 1, xs.size - 1)]

    def dist2(t: float) -> float:
        return float((t - px) ** 2 + (border.y_at(np.array([t]))[0] - py) ** 2)

    g = (math.sqrt(5) - 1) / 2
    for _ in range(80):
        c, d = b - g * (b - a), a + g * (b - a)
        if dist2(c) < dist2(d):
            b = d
        else:
            a = c
    t = 0.5 * (a + b)
    return t, float(border.y_at(np.array([t]))[0]), math.sqrt(dist2(t))


@settings(max_examples=60, deadline=None)
@given(
    st.sampled_from([UPPER, LOWER, WIGGLY]),
    st.floats(-200, 600),
    st.floats(-40, 40),
)
def test_nearest_point_is_within_1e6_of_the_true_one(border: FunctionBorder, px: float, py: float) -> None:
    vertical = abs(float(border.y_at(np.array([px]))[0]) - py)
    got = border.nearest(np.array([px]), np.array([py]), math.inf)
    tx, ty, td = brute_nearest(border, px, py, max(vertical, 1e-9))
    assert abs(got.distance_m[0] - td) < 1e-6
    # Where two border points are (nearly) equally near, either is right; otherwise it is the point.
    if abs(got.x_m[0] - tx) > 1e-6:
        assert abs(got.distance_m[0] - td) < 1e-9
    else:
        assert abs(got.y_m[0] - ty) < 1e-6


def test_nearest_respects_the_range_and_batches() -> None:
    # f_1 peaks at (0, 27): straight below it the nearest point is the peak itself.
    x = np.array([0.0, 0.0, 100.0, np.nan, 0.0])
    y = np.array([19.0, 26.0, -30.0, 0.0, 20.0])
    got = UPPER.nearest(x, y, 7.0)
    assert np.isnan(got.distance_m[0])  # 8 m away: out of range
    assert got.distance_m[1] == pytest.approx(1.0)
    assert got.distance_m[4] == pytest.approx(7.0)  # the range is inclusive
    assert np.isnan(got.distance_m[2])
    assert np.isnan(got.distance_m[3])
    unlimited = UPPER.nearest(x[:3], y[:3], math.inf)
    assert np.all(np.isfinite(unlimited.distance_m))
    assert unlimited.distance_m[0] == pytest.approx(8.0)


def test_nearest_of_nothing_is_empty() -> None:
    got = UPPER.nearest(np.zeros(0), np.zeros(0), 7.0)
    assert got.distance_m.shape == (0,)


def test_polyline_nearest_matches_segment_projection() -> None:
    pts = [(0.0, 0.0), (10.0, 5.0), (20.0, 0.0), (20.0, -10.0)]
    b = polyline_from(pts)
    got = b.nearest(np.array([10.0, 25.0, 5.0, -3.0]), np.array([10.0, -5.0, 0.0, -4.0]), math.inf)
    assert got.x_m[0] == pytest.approx(10.0) and got.y_m[0] == pytest.approx(5.0)
    assert got.x_m[1] == pytest.approx(20.0) and got.y_m[1] == pytest.approx(-5.0)
    assert got.distance_m[1] == pytest.approx(5.0)
    # (5, 0) projects onto the first segment, direction (2, 1)/sqrt(5): foot at t = 10/5 * (2, 1) = (4, 2)
    assert (got.x_m[2], got.y_m[2]) == (pytest.approx(4.0), pytest.approx(2.0))
    assert (got.x_m[3], got.y_m[3]) == (pytest.approx(0.0), pytest.approx(0.0))
    assert got.distance_m[3] == pytest.approx(5.0)
    assert not b.is_function_of_x
    assert np.all(np.isnan(b.y_at(np.array([5.0]))))


def test_sampled_border_agrees_with_the_analytic_one() -> None:
    xs = np.linspace(-50, 350, 8001)
    sampled = PolylineBorder(tuple(zip(xs.tolist(), UPPER.y_at(xs).tolist(), strict=True)))
    px = np.array([10.0, 150.0, 230.0])
    py = np.array([20.0, 20.0, -5.0])
    a, s = UPPER.nearest(px, py, math.inf), sampled.nearest(px, py, math.inf)
    np.testing.assert_allclose(s.distance_m, a.distance_m, atol=1e-3)
    np.testing.assert_allclose(sampled.y_at(px), UPPER.y_at(px), atol=1e-3)


def test_offset_border_is_the_base_shifted() -> None:
    line = FunctionBorder(expr.parse("-8"))
    virtual = OffsetBorder(line, 14.0)
    got = virtual.nearest(np.array([3.0, 3.0]), np.array([0.0, 10.0]), 7.0)
    assert got.y_m[0] == pytest.approx(6.0) and got.distance_m[0] == pytest.approx(6.0)
    assert got.distance_m[1] == pytest.approx(4.0)
    assert virtual.y_at(np.array([1.0]))[0] == pytest.approx(6.0)
    assert "+ 14" in virtual.describe()


def test_valley_contains_and_width() -> None:
    v = Valley(UPPER, LOWER)
    inside = v.contains(np.array([0.0, 0.0, 0.0]), np.array([0.0, 27.5, -6.0]))
    assert inside.tolist() == [True, False, False]
    assert v.width_at(np.array([0.0]))[0] == pytest.approx(27 - (12.5 * math.sin(1.5) - 17.5))


def test_polygon_valley_contains() -> None:
    upper = polyline_from([(0, 10), (10, 10), (10, 30), (0, 30)])
    lower = polyline_from([(0, 0), (20, 0), (20, 40), (0, 40)])
    v = Valley(upper, lower)
    assert not v.is_function_of_x
    got = v.contains(np.array([15.0, 5.0, 5.0, 5.0]), np.array([20.0, 5.0, 20.0, 35.0]))
    assert got.tolist() == [True, True, False, True]


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 60), st.floats(0.5, 20), st.integers(0, 2**31 - 1))
def test_pairs_within_equals_brute_force(n: int, radius: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    x = rng.uniform(-30, 30, n)
    y = rng.uniform(-5, 5, n) * rng.choice([1.0, 10.0])
    got = pairs_within(x, y, radius)
    found = set(zip(got.i.tolist(), got.j.tolist(), strict=True))
    want = {(i, j) for i in range(n) for j in range(n) if i != j and math.hypot(x[i] - x[j], y[i] - y[j]) <= radius}
    assert found == want
    assert len(found) == got.i.size
    np.testing.assert_allclose(got.distance_m, np.hypot(x[got.i] - x[got.j], y[got.i] - y[got.j]))


def test_wrap() -> None:
    # [-pi, pi), the one convention (it was (-pi, pi] here and [-pi, pi) elsewhere): pi is -pi.
    got = wrap(np.array([0.0, math.pi, -math.pi, 3 * math.pi, -0.5, 7.0]))
    np.testing.assert_allclose(got, [0.0, -math.pi, -math.pi, -math.pi, -0.5, 7.0 - 2 * math.pi])


def test_nearest_each_is_each_border_on_its_own() -> None:
    # One batch of function borders (a straight one, whose derivatives are floats, among them), a border
    # shifted from one and a sampled border, which is searched on its own.
    line = FunctionBorder(expr.parse("-8"))
    sampled = polyline_from([(-50.0, 0.0), (50.0, 10.0), (150.0, -5.0)])
    borders = [UPPER, line, OffsetBorder(LOWER, 3.0), sampled, WIGGLY]
    x = np.array([0.0, 40.0, 100.0, np.nan, 250.0, -30.0])
    y = np.array([20.0, -3.0, 1.0, 0.0, -20.0, -8.0])
    for max_range in (7.0, math.inf):
        batch = nearest_each(borders, x, y, max_range)
        for b, got in zip(borders, batch, strict=True):
            want = b.nearest(x, y, max_range)
            np.testing.assert_allclose(got.x_m, want.x_m, atol=1e-9)
            np.testing.assert_allclose(got.y_m, want.y_m, atol=1e-9)
            np.testing.assert_allclose(got.distance_m, want.distance_m, atol=1e-9)

"""The barrier sensor: beam conventions, ray casts against analytic, sampled and offset borders (checked
against an independent ray march), vehicles outside the valley, and DISTANCE_SENSOR's centimetres."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot_stub import sensors
from swarm.core import expr
from swarm.core.geometry import FunctionBorder, OffsetBorder, Valley, polyline_from
from swarm.mission.loader import Mission


def straight(y: float) -> FunctionBorder:
    return FunctionBorder(expr.parse(str(y)))


CORRIDOR = Valley(upper=straight(5.0), lower=straight(-5.0))


def march(valley: Valley, x: float, y: float, heading: float, beams: int, range_m: float) -> np.ndarray:
    """Independent reference: walk each beam in 1 mm steps, first change of side of either border
    (a function of x: the side is the sign of y - f(x)), refined by bisection."""
    s = np.linspace(0.0, range_m, int(range_m / 1e-3) + 1)
    out = np.full(beams, np.inf)
    for j in range(beams):
        phi = heading - j * 2 * math.pi / beams
        xs, ys = x + s * math.cos(phi), y + s * math.sin(phi)
        best = np.inf
        for border in (valley.upper, valley.lower):
            side = np.sign(ys - border.y_at(xs))
            change = np.flatnonzero(side[1:] != side[:-1])
            if change.size:
                lo, hi = s[change[0]], s[change[0] + 1]
                for _ in range(40):
                    mid = 0.5 * (lo + hi)
                    xm, ym = x + mid * math.cos(phi), y + mid * math.sin(phi)
                    if np.sign(ym - border.y_at(np.array([xm]))[0]) == side[change[0]]:
                        lo = mid
                    else:
                        hi = mid
                best = min(best, 0.5 * (lo + hi))
        out[j] = best
    return out


def test_beams_start_ahead_and_go_clockwise() -> None:
    offsets = sensors.beam_offsets_rad(36)
    assert offsets[0] == 0.0 and math.isclose(offsets[9], math.pi / 2)
    # Heading 0 (+x) in the corridor: the lower border (-y, to the right) is beam 9, the upper beam 27.
    r = sensors.ring(CORRIDOR, np.array([0.0]), np.array([0.0]), np.array([0.0]), 36, 7.0)
    d = r.distance_m[0]
    assert math.isclose(d[9], 5.0) and math.isclose(d[27], 5.0)
    assert r.border[0, 9] == 1 and r.border[0, 27] == 0
    assert np.isinf(d[0]) and np.isinf(d[18]) and r.border[0, 0] == -1
    assert math.isclose(d[6], 5.0 / math.sin(math.radians(60)))  # 60 degrees right of the nose
    # The ring turns with the vehicle: heading +90 degrees (+y), the upper border is straight ahead.
    up = sensors.ring(CORRIDOR, np.array([0.0]), np.array([1.0]), np.array([math.pi / 2]), 36, 7.0)
    assert math.isclose(up.distance_m[0, 0], 4.0) and math.isclose(up.distance_m[0, 18], 6.0)


@pytest.mark.parametrize("beams", [4, 8, 36, 360])
def test_orientation_and_quaternion_of_each_beam(beams: int) -> None:
    for j in range(beams):
        orientation, (w, x, y, z) = sensors.beam_orientation(beams, j)
        assert orientation == (j if beams == 8 else sensors.MAV_SENSOR_ROTATION_CUSTOM)
        yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))  # clockwise about body z (down)
        assert math.isclose(math.remainder(yaw - j * 2 * math.pi / beams, 2 * math.pi), 0.0, abs_tol=1e-12)
        assert math.isclose(w * w + x * x + y * y + z * z, 1.0)


def _cases(regular: Mission) -> list[tuple[str, Valley]]:
    xs = np.linspace(-20, 320, 341)
    up, low = regular.valley.upper, regular.valley.lower
    sampled = Valley(
        upper=polyline_from(np.column_stack([xs, up.y_at(xs)]).tolist()),
        lower=polyline_from(np.column_stack([xs, low.y_at(xs)]).tolist()),
    )
    virtual = Valley(upper=OffsetBorder(low, 14.0), lower=low)
    return [("analytic", regular.valley), ("sampled", sampled), ("offset", virtual)]


def test_ray_casts_agree_with_a_ray_march(regular: Mission) -> None:
    rng = np.random.default_rng(7)
    for name, valley in _cases(regular):
        xs = rng.uniform(0, 300, 12)
        lo, hi = valley.lower.y_at(xs), valley.upper.y_at(xs)
        ys = lo + rng.uniform(-0.3, 1.3, xs.size) * (hi - lo)  # some outside the valley
        hs = rng.uniform(-math.pi, math.pi, xs.size)
        ring = sensors.ring(valley, xs, ys, hs, 36, 7.0)
        for i in range(xs.size):
            ref = march(valley, xs[i], ys[i], hs[i], 36, 7.0)
            got = ring.distance_m[i]
            assert np.array_equal(np.isinf(ref), np.isinf(got)), (name, i, ref, got)
            hit = np.isfinite(ref)
            # the analytic border is sampled 0.1 m apart: chord error below kappa h^2 / 8 (~3e-5 m)
            np.testing.assert_allclose(got[hit], ref[hit], atol=2e-3, err_msg=f"{name} vehicle {i}")


def test_a_vehicle_outside_the_valley_sees_the_border(regular: Mission) -> None:
    upper_at_0 = float(regular.valley.upper.y_at(np.array([0.0]))[0])  # 27 m
    r = sensors.ring(regular.valley, np.array([0.0]), np.array([upper_at_0 + 3.0]), np.array([0.0]), 36, 7.0)
    assert math.isclose(r.distance_m[0, 9], 3.0, abs_tol=1e-3)  # straight down (right of +x)
    assert r.border[0, 9] == 0


def test_a_closed_polyline_border_of_any_shape() -> None:
    square = polyline_from([[-3, -3], [3, -3], [3, 3], [-3, 3], [-3, -3]])
    valley = Valley(upper=square, lower=straight(-100.0))
    r = sensors.ring(valley, np.array([0.0]), np.array([0.0]), np.array([0.0]), 8, 7.0)
    expected = [3.0, 3 * math.sqrt(2)] * 4
    np.testing.assert_allclose(r.distance_m[0], expected, rtol=1e-12)
    # A beam exactly through a corner shared by two segments still hits it.
    corner = sensors.ring(valley, np.array([0.0]), np.array([0.0]), np.array([math.pi / 4]), 4, 7.0)
    np.testing.assert_allclose(corner.distance_m[0], [3 * math.sqrt(2)] * 4, rtol=1e-12)


def test_range_limits_and_vehicles_on_a_border() -> None:
    r = sensors.ring(CORRIDOR, np.array([0.0, 0.0]), np.array([0.0, 5.0]), np.array([0.0, 0.0]), 4, 4.0)
    assert np.all(np.isinf(r.distance_m[0]))  # both borders 5 m away, range 4 m
    on = r.distance_m[1]
    assert on[1] == 0.0 and on[3] == 0.0  # on the upper border: touching it to the left and right


@settings(max_examples=100, deadline=None)
@given(
    st.floats(-50, 50),
    st.floats(-8, 8),
    st.floats(-math.pi, math.pi),
    st.sampled_from([4, 8, 36, 90]),
    st.floats(0.5, 20),
)
def test_any_pose_gives_readings_within_range(x: float, y: float, heading: float, beams: int, range_m: float) -> None:
    valley = Valley(upper=FunctionBorder(expr.parse("3*sin(0.5*x) + 5")), lower=straight(-4.0))
    r = sensors.ring(valley, np.array([x]), np.array([y]), np.array([heading]), beams, range_m)
    d = r.distance_m[0]
    assert d.shape == (beams,)
    assert np.all(np.isinf(d) | ((d >= 0) & (d <= range_m)))
    assert np.array_equal(np.isinf(d), r.border[0] == -1)


def test_centimetres_for_distance_sensor() -> None:
    cm, lo, hi = sensors.centimetres(np.array([0.0, 0.004, 1.234, 6.996, 7.0, np.inf]), 7.0)
    assert (lo, hi) == (1, 700)
    assert cm.tolist() == [1, 1, 123, 700, 700, 701]


def test_no_vehicles_and_many_vehicles(regular: Mission) -> None:
    empty = sensors.ring(regular.valley, np.zeros(0), np.zeros(0), np.zeros(0), 36, 7.0)
    assert empty.distance_m.shape == (0, 36)
    n = 50
    xs = np.linspace(0, 290, n)
    mid = 0.5 * (regular.valley.upper.y_at(xs) + regular.valley.lower.y_at(xs))
    batch = sensors.ring(regular.valley, xs, mid, np.zeros(n), 36, 7.0)
    for i in (0, 17, 49):
        alone = sensors.ring(regular.valley, xs[i : i + 1], mid[i : i + 1], np.zeros(1), 36, 7.0)
        np.testing.assert_array_equal(batch.distance_m[i], alone.distance_m[0])

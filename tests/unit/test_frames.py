from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from swarm.core import frames
from swarm.core.frames import Site

NORTH = Site(bearing_deg=0.0)
EAST = Site(bearing_deg=90.0)


def test_x_along_the_bearing_and_y_to_its_left() -> None:
    # bearing 0: +x is north, +y (left of +x) is west
    assert np.allclose(frames.valley_to_ned(NORTH, 1.0, 0.0), (1.0, 0.0))
    assert np.allclose(frames.valley_to_ned(NORTH, 0.0, 1.0), (0.0, -1.0))
    # bearing 90: +x is east, +y is north
    assert np.allclose(frames.valley_to_ned(EAST, 1.0, 0.0), (0.0, 1.0))
    assert np.allclose(frames.valley_to_ned(EAST, 0.0, 1.0), (1.0, 0.0))


def test_heading_counter_clockwise_is_yaw_clockwise() -> None:
    assert frames.heading_to_yaw(EAST, 0.0) == pytest.approx(math.pi / 2)  # along +x: east
    assert frames.heading_to_yaw(EAST, math.pi / 2) == pytest.approx(0.0)  # along +y: north
    assert frames.heading_to_yaw(NORTH, math.pi / 2) == pytest.approx(-math.pi / 2)  # +y is west
    vn, ve = frames.velocity_ned(EAST, math.pi / 2, 2.0)
    assert float(vn) == pytest.approx(2.0)
    assert float(ve) == pytest.approx(0.0, abs=1e-12)


@given(st.floats(-360, 360), st.floats(-1e4, 1e4), st.floats(-1e4, 1e4), st.floats(-math.pi, math.pi))
def test_both_ways_round_trip(bearing: float, x: float, y: float, heading: float) -> None:
    site = Site(bearing_deg=bearing)
    n, e = frames.valley_to_ned(site, x, y)
    bx, by = frames.ned_to_valley(site, n, e)
    assert float(bx) == pytest.approx(x, abs=1e-6) and float(by) == pytest.approx(y, abs=1e-6)
    assert math.hypot(float(n), float(e)) == pytest.approx(math.hypot(x, y), abs=1e-6)
    back = float(frames.yaw_to_heading(site, frames.heading_to_yaw(site, heading)))
    assert math.remainder(back - heading, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
    lat, lon = frames.ned_to_geodetic(site, n, e)
    n2, e2 = frames.geodetic_to_ned(site, lat, lon)
    assert float(n2) == pytest.approx(float(n), abs=1e-6) and float(e2) == pytest.approx(float(e), abs=1e-6)


def test_geodetic_scale() -> None:
    site = Site(origin_lat_deg=-35.363261, origin_lon_deg=149.16523, bearing_deg=60, altitude_m=10)
    lat, lon = frames.ned_to_geodetic(site, 1000.0, 0.0)
    assert float(lat) - site.origin_lat_deg == pytest.approx(1000 / 111_319.5, rel=1e-4)
    lat, lon = frames.ned_to_geodetic(site, 0.0, 1000.0)
    assert float(lon) - site.origin_lon_deg == pytest.approx(
        1000 / (111_319.5 * math.cos(math.radians(-35.363261))), rel=1e-4
    )

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from swarm.core.sensing import Beam, border_points, borders_from_beams, side_of


def ring(
    x: float, y: float, lines: list[tuple[float, float]], beams: int = 36, offset: float = 0.0, max_range: float = 7.0
) -> list[Beam]:
    """Beams cast against straight borders y = a + b x (a test double of the stub's ray caster)."""
    out = []
    for k in range(beams):
        ang = offset + 2 * math.pi * k / beams
        c, s = math.cos(ang), math.sin(ang)
        best = None
        for a, b in lines:
            den = s - b * c
            if abs(den) < 1e-12:
                continue
            t = (a + b * x - y) / den
            if 0 < t <= max_range and (best is None or t < best):
                best = t
        out.append(Beam(ang, best))
    return out


def test_straight_borders_are_found_exactly() -> None:
    got = borders_from_beams(0.0, 0.0, ring(0.0, 0.0, [(3.0, 0.0), (-2.0, 0.0)]), 7.0)
    assert got.upper == (pytest.approx(0.0, abs=1e-9), pytest.approx(3.0))
    assert got.lower == (pytest.approx(0.0, abs=1e-9), pytest.approx(-2.0))


@given(st.floats(-0.9, 0.9), st.floats(1.0, 5.5), st.floats(0, 2 * math.pi), st.integers(24, 72))
def test_a_sloped_border_gives_the_foot_of_the_normal(slope: float, gap: float, offset: float, beams: int) -> None:
    got = borders_from_beams(0.0, 0.0, ring(0.0, 0.0, [(gap, slope)], beams, offset), 7.0)
    # the foot of the normal from the origin to y = gap + slope x
    fx, fy = -gap * slope / (1 + slope**2), gap / (1 + slope**2)
    assert got.lower is None and got.upper is not None
    assert got.upper[0] == pytest.approx(fx, abs=1e-6) and got.upper[1] == pytest.approx(fy, abs=1e-6)


def test_out_of_range_borders_are_not_seen() -> None:
    got = borders_from_beams(0.0, 0.0, ring(0.0, 0.0, [(9.0, 0.0), (-1.5, 0.1)]), 7.0)
    assert got.upper is None and got.lower is not None
    assert math.hypot(*got.lower) == pytest.approx(1.5 / math.sqrt(1.01), abs=1e-6)


def test_garbage_readings_are_ignored() -> None:
    beams = [Beam(0.0, math.nan), Beam(1.0, -3.0), Beam(math.inf, 2.0), Beam(2.0, 99.0), Beam(3.0, None)]
    got = borders_from_beams(0.0, 0.0, beams, 7.0)
    assert got.upper is None and got.lower is None
    assert borders_from_beams(0.0, 0.0, [], 7.0).upper is None


@given(st.floats(-0.6, 0.6), st.floats(-0.6, 0.6), st.floats(1.0, 4.0), st.floats(1.0, 4.0), st.floats(0, 6.3))
def test_a_narrow_passage_shows_both_borders(s_up: float, s_low: float, g_up: float, g_low: float, off: float) -> None:
    got = borders_from_beams(0.0, 0.0, ring(0.0, 0.0, [(g_up, s_up), (-g_low, s_low)], 72, off), 7.0)
    assert got.upper is not None and got.lower is not None
    assert math.hypot(*got.upper) == pytest.approx(g_up / math.sqrt(1 + s_up**2), abs=1e-6)
    assert math.hypot(*got.lower) == pytest.approx(g_low / math.sqrt(1 + s_low**2), abs=1e-6)


def test_border_points_lists_every_border_nearest_first() -> None:
    pts = border_points(0.0, 0.0, ring(0.0, 0.0, [(3.0, 0.0), (-2.0, 0.0)]), 7.0)
    assert [round(p[1], 9) for p in pts] == [-2.0, 3.0]


def test_the_sides_follow_the_main_heading() -> None:
    beams = ring(0.0, 0.0, [(3.0, 0.0), (-2.0, 0.0)])
    # Swept westwards (main heading pi), the border at y = +3 is on the right: UAV n's.
    got = borders_from_beams(0.0, 0.0, beams, 7.0, frame_rad=math.pi)
    assert got.lower is not None and got.lower[1] == pytest.approx(3.0)
    assert got.upper is not None and got.upper[1] == pytest.approx(-2.0)
    assert side_of(0.0, 0.0, (5.0, 0.1), 0.0) == pytest.approx(0.1 / math.hypot(5.0, 0.1))
    assert side_of(0.0, 0.0, (0.0, 2.0), math.pi / 2) == pytest.approx(0.0, abs=1e-12)

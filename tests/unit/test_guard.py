"""The border guard (swarm/core/guard.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm.core import guard
from swarm.core.law import Command

P = guard.GuardParams(clearance_m=1.5, max_turn_rad=math.pi / 4, speed_min_m_s=0.5, period_s=0.5)


def one(
    heading: float, cmd_heading: float, cmd_speed: float, wall: tuple[float, float], frame: float = 0.0
) -> tuple[Command, bool]:
    """A UAV at the origin, a border point at ``wall``."""
    out, changed = guard.guard(
        x_m=np.array([0.0]),
        y_m=np.array([0.0]),
        heading_rad=np.array([heading]),
        frame_rad=np.array([frame]),
        command=Command(np.array([cmd_heading]), np.array([cmd_speed])),
        owner=np.array([0], dtype=np.intp),
        border_x_m=np.array([wall[0]]),
        border_y_m=np.array([wall[1]]),
        params=P,
    )
    return out, bool(changed[0])


def test_a_command_that_keeps_clear_is_flown_unchanged() -> None:
    cmd, changed = one(0.0, 0.2, 2.0, (0.0, 3.0))  # wall 3 m to the left, moving along it
    assert not changed and cmd.heading_rad[0] == 0.2 and cmd.speed_m_s[0] == 2.0


def test_heading_for_the_wall_slows_down_first() -> None:
    # Straight at a wall 2.2 m ahead at 2 m/s: the step would end 1.2 m from it; 1.4 m/s keeps 1.5 m.
    cmd, changed = one(0.0, 0.0, 2.0, (2.2, 0.0))
    assert changed and cmd.heading_rad[0] == 0.0
    assert cmd.speed_m_s[0] == pytest.approx((2.2 - 1.5) / 0.5)


def test_where_slowing_is_not_enough_it_turns_within_the_limit() -> None:
    # Straight on at v_min would end 1.45 m from a wall 1.7 m ahead; 45 degrees off, 1.52 m.
    cmd, changed = one(0.0, 0.0, 2.0, (1.7, 0.0))
    assert changed
    assert 0.0 < abs(cmd.heading_rad[0]) <= P.max_turn_rad + 1e-12
    # The step it flies ends at least the clearance from the wall's tangent line x = 1.7.
    end_x = cmd.speed_m_s[0] * P.period_s * math.cos(cmd.heading_rad[0])
    assert 1.7 - end_x >= P.clearance_m - 1e-9


def test_with_no_way_to_keep_clear_it_keeps_the_most_room() -> None:
    cmd, changed = one(0.0, 0.0, 2.0, (1.6, 0.0))
    assert changed and cmd.speed_m_s[0] == P.speed_min_m_s
    assert abs(cmd.heading_rad[0]) == pytest.approx(P.max_turn_rad)


@settings(max_examples=200, deadline=None)
@given(
    st.floats(-1.5, 1.5),
    st.floats(-math.pi, math.pi),
    st.floats(0.5, 2.5),
    st.floats(-math.pi, math.pi),
    st.floats(1.6, 7.0),
)
def test_the_guard_keeps_clear_or_keeps_the_most_room(
    heading: float, offset: float, speed: float, bearing: float, distance: float
) -> None:
    cmd_h = heading + max(-P.max_turn_rad, min(P.max_turn_rad, offset))
    wall = (distance * math.cos(bearing), distance * math.sin(bearing))
    cmd, _ = one(heading, cmd_h, speed, wall)
    turned = math.remainder(cmd.heading_rad[0] - heading, 2 * math.pi)
    assert abs(turned) <= P.max_turn_rad + 1e-9 or cmd.heading_rad[0] == pytest.approx(cmd_h)
    assert P.speed_min_m_s <= cmd.speed_m_s[0] <= speed + 1e-12
    # Distance towards the wall's tangent line after the step.
    nx, ny = -math.cos(bearing), -math.sin(bearing)  # from the wall towards the UAV
    dx = cmd.speed_m_s[0] * P.period_s * math.cos(cmd.heading_rad[0])
    dy = cmd.speed_m_s[0] * P.period_s * math.sin(cmd.heading_rad[0])
    room = distance + dx * nx + dy * ny
    assert room >= P.clearance_m - 1e-9 or room >= distance - P.speed_min_m_s * P.period_s - 1e-9


def test_a_hovering_vehicle_ahead_is_passed_outside_2_r_p() -> None:
    from swarm.core.guard import avoid_stopped
    from swarm.core.law import LawParams

    law = LawParams(5.0, 3.5, 0.5, 2.5, 1.2, math.pi / 4)
    before = Command(np.array([0.0]), np.array([2.5]))
    # Straight at a vehicle 3 m ahead at 2.5 m/s: the step would end 1.75 m from it (< 2 R_p = 2).
    cmd, changed = avoid_stopped(
        x_m=0.0,
        y_m=0.0,
        before=before,
        command=before,
        frame_rad=0.0,
        stopped=[(3.0, 0.0)],
        law=law,
        safety_radius_m=1.0,
        period_s=0.5,
    )
    assert changed
    h, v = float(cmd.heading_rad[0]), float(cmd.speed_m_s[0])
    end = (v * 0.5 * math.cos(h), v * 0.5 * math.sin(h))
    assert math.hypot(end[0] - 3.0, end[1]) >= 2.0
    assert abs(h) <= math.pi / 4 + 1e-12 and 0.5 <= v <= 2.5
    # Nothing stopped nearby, or one behind: the command is flown unchanged.
    same, changed = avoid_stopped(
        x_m=0.0,
        y_m=0.0,
        before=before,
        command=before,
        frame_rad=0.0,
        stopped=[(-3.0, 0.0)],
        law=law,
        safety_radius_m=1.0,
        period_s=0.5,
    )
    assert not changed and same == before

"""The safety filter (swarm/core/safety.py) as a pure function."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm.core import dynamics, safety
from swarm.core.law import Command

T = 0.5
R_P = 1.0
V_MAX = 2.5
TURN = math.pi / 4


def params(gain_per_s: float = 1.0) -> safety.SafetyParams:
    return safety.SafetyParams(R_P, V_MAX, TURN, T, gain_per_s)


def run_filter(
    x: list[float],
    y: list[float],
    heading: list[float],
    speed: list[float],
    before_heading: list[float],
    before_speed: list[float],
    *,
    neighbours: safety.Neighbours | None = None,
    borders: safety.BorderPoints | None = None,
    frame: list[float] | None = None,
    margin: list[float] | None = None,
    gain_per_s: float = 1.0,
) -> safety.Filtered:
    n = len(x)
    return safety.filter_command(
        x_m=np.array(x, dtype=float),
        y_m=np.array(y, dtype=float),
        command=Command(np.array(heading, dtype=float), np.array(speed, dtype=float)),
        heading_before_rad=np.array(before_heading, dtype=float),
        speed_before_m_s=np.array(before_speed, dtype=float),
        frame_rad=np.zeros(n) if frame is None else np.array(frame, dtype=float),
        own_margin=np.zeros(n) if margin is None else np.array(margin, dtype=float),
        neighbours=safety.Neighbours.none() if neighbours is None else neighbours,
        borders=safety.BorderPoints.none() if borders is None else borders,
        params=params(gain_per_s),
    )


def mutual(x: np.ndarray, y: np.ndarray, heading: np.ndarray, speed: np.ndarray) -> safety.Neighbours:
    """Every UAV senses every other, all cooperating, flying their last command."""
    n = x.size
    i, j = (a.ravel() for a in np.meshgrid(np.arange(n), np.arange(n), indexing="ij"))
    keep = i != j
    i, j = i[keep], j[keep]
    vx, vy = speed * np.cos(heading), speed * np.sin(heading)
    return safety.Neighbours(i, x[j], y[j], vx[j], vy[j], np.zeros(i.size), np.ones(i.size, dtype=bool))


@pytest.mark.parametrize("gain_per_s", [0.05, 0.2, 0.5, 1.0, 1.5, 2.0])
@pytest.mark.parametrize("bearing", [0.0, 0.4, 1.2])
def test_a_pair_on_a_collision_course_is_kept_apart_for_every_gain(gain_per_s: float, bearing: float) -> None:
    # Two UAVs fly straight at each other (or at an angle) at v_max, model (3) exactly; each runs the filter on
    # its own with the other's last command as the reference. They must never come within 2 R_p.
    x = np.array([0.0, 12.0 * math.cos(bearing)])
    y = np.array([0.0, 12.0 * math.sin(bearing)])
    h = np.array([bearing, bearing + math.pi])
    v = np.array([V_MAX, V_MAX])
    lowest = math.inf
    acted = False
    for _ in range(80):
        out = safety.filter_command(
            x_m=x,
            y_m=y,
            command=Command(h.copy(), np.full(2, V_MAX)),  # the law insists: straight on at v_max
            heading_before_rad=h,
            speed_before_m_s=v,
            frame_rad=h.copy(),
            own_margin=np.zeros(2),
            neighbours=mutual(x, y, h, v),
            borders=safety.BorderPoints.none(),
            params=params(gain_per_s),
        )
        acted |= bool(out.corrected.any())
        h, v = out.command.heading_rad, out.command.speed_m_s
        x, y = dynamics.advance(x, y, h, v, T)
        lowest = min(lowest, math.hypot(x[1] - x[0], y[1] - y[0]))
    assert lowest >= 2 * R_P - 1e-6
    assert acted


@pytest.mark.parametrize("gain_per_s", [0.1, 0.5, 1.0, 2.0])
@pytest.mark.parametrize("angle", [-0.3, -0.7, -1.2])
def test_a_uav_driven_at_a_border_stops_short_of_it(gain_per_s: float, angle: float) -> None:
    # The border is the line y = 0; the law drives the UAV at it. Sensed: the foot of the normal.
    x, y, h, v = 0.0, 6.0, 0.0, V_MAX
    for _ in range(60):
        out = run_filter(
            [x],
            [y],
            [angle],
            [V_MAX],
            [h],
            [v],
            borders=safety.BorderPoints.toward_uav(np.array([0]), np.array([x]), np.array([0.0])),
            frame=[0.0],
            gain_per_s=gain_per_s,
        )
        h, v = float(out.command.heading_rad[0]), float(out.command.speed_m_s[0])
        x += v * T * math.cos(h)
        y += v * T * math.sin(h)
        assert y >= R_P - 1e-9


def test_a_border_with_margin_is_kept_at_r_p_plus_the_margin() -> None:
    x, y, h, v = 0.0, 5.0, 0.0, V_MAX
    for _ in range(60):
        out = run_filter(
            [x],
            [y],
            [-0.7],
            [V_MAX],
            [h],
            [v],
            borders=safety.BorderPoints.toward_uav(np.array([0]), np.array([x]), np.array([0.0])),
            margin=[0.8],
        )
        h, v = float(out.command.heading_rad[0]), float(out.command.speed_m_s[0])
        x += v * T * math.cos(h)
        y += v * T * math.sin(h)
    assert R_P + 0.8 - 1e-9 <= y < R_P + 0.8 + 0.05  # kept at the margin, not far beyond it


def test_a_command_that_keeps_every_barrier_comes_back_unchanged() -> None:
    command = Command(np.array([0.1, -0.2]), np.array([1.3, 2.2]))
    x, y = np.array([0.0, 0.0]), np.array([3.0, -3.0])
    out = safety.filter_command(
        x_m=x,
        y_m=y,
        command=command,
        heading_before_rad=np.array([0.0, 0.0]),
        speed_before_m_s=np.array([1.2, 1.2]),
        frame_rad=np.zeros(2),
        own_margin=np.zeros(2),
        neighbours=mutual(x, y, np.zeros(2), np.full(2, 1.2)),
        borders=safety.BorderPoints.toward_uav(np.array([0, 1]), np.array([0.0, 0.0]), np.array([8.0, -8.0])),
        params=params(),
    )
    assert out.command is command
    assert not out.corrected.any() and not out.correction_m_s.any()


@settings(max_examples=300, deadline=None)
@given(
    st.floats(-math.pi / 2, math.pi / 2),
    st.floats(-TURN, TURN),
    st.floats(0.5, V_MAX),
    st.floats(0.0, V_MAX),
    st.floats(-4.0, 4.0),
    st.floats(-4.0, 4.0),
    st.floats(0.0, 3.0),
    st.floats(0.1, 2.0),
    st.booleans(),
)
def test_the_output_is_within_the_speed_and_turn_limits_and_optimal(
    before: float,
    turn: float,
    speed: float,
    before_speed: float,
    ox: float,
    oy: float,
    wall_m: float,
    gain: float,
    cooperating: bool,
) -> None:
    # One UAV at the origin, one other UAV at (ox, oy) coming at it, a border point below it; the law's command
    # within the turn limit of the heading flown last.
    cmd_heading = max(-math.pi / 2, min(math.pi / 2, before + turn))
    nb = safety.Neighbours(
        np.array([0]),
        np.array([ox]),
        np.array([oy]),
        np.array([-ox * 0.3]),
        np.array([-oy * 0.3]),
        np.array([0.2]),
        np.array([cooperating]),
    )
    bd = safety.BorderPoints.toward_uav(np.array([0]), np.array([0.0]), np.array([-wall_m]))
    out = run_filter(
        [0.0], [0.0], [cmd_heading], [speed], [before], [before_speed], neighbours=nb, borders=bd, gain_per_s=gain
    )
    h, v = float(out.command.heading_rad[0]), float(out.command.speed_m_s[0])
    assert 0.0 <= v <= V_MAX + 1e-9
    if v > 0.0:
        assert abs(math.remainder(h - before, 2 * math.pi)) <= TURN + 1e-9
        assert abs(h) <= math.pi / 2 + 1e-9
    u = np.array([v * math.cos(h), v * math.sin(h)])
    u0 = np.array([speed * math.cos(cmd_heading), speed * math.sin(cmd_heading)])
    _, ax, ay, b, _, _ = safety.barrier_rows(
        x_m=np.zeros(1),
        y_m=np.zeros(1),
        vel_x_m_s=np.array([before_speed * math.cos(before)]),
        vel_y_m_s=np.array([before_speed * math.sin(before)]),
        own_margin=np.zeros(1),
        obstacles=safety.Obstacles.of(nb, bd, R_P),
        params=params(gain),
    )
    usable = np.isfinite(ax) & np.isfinite(b)
    ax, ay, b = ax[usable], ay[usable], b[usable]
    holds = ax * u[0] + ay * u[1] >= b - 1e-7
    if not out.infeasible[0]:
        assert holds.all()
        # No velocity within the limits that keeps every barrier is closer to the law's (a fine grid).
        hs = before + np.linspace(-TURN, TURN, 241)
        hs = hs[np.abs(hs) <= math.pi / 2]
        vs = np.linspace(0.0, V_MAX, 251)
        gx = (vs[None, :] * np.cos(hs[:, None])).ravel()
        gy = (vs[None, :] * np.sin(hs[:, None])).ravel()
        ok = np.all(ax[:, None] * gx[None, :] + ay[:, None] * gy[None, :] >= b[:, None], axis=0)
        if ok.any():
            best = np.min(np.hypot(gx[ok] - u0[0], gy[ok] - u0[1]))
            assert float(np.hypot(*(u - u0))) <= best + 1e-6


def test_squeezed_between_two_borders_it_takes_the_safest_and_says_so() -> None:
    # A passage 2.4 m wide with a margin of 0.5 m each side: no velocity keeps both borders at R_p + 0.5. The
    # safest keeps the UAV in the middle, flying on along the passage.
    bd = safety.BorderPoints.toward_uav(np.array([0, 0]), np.array([0.0, 0.0]), np.array([1.3, -1.1]))
    out = run_filter([0.0], [0.0], [0.3], [1.2], [0.0], [1.2], borders=bd, margin=[0.5])
    assert out.infeasible[0] and out.corrected[0]
    h, v = float(out.command.heading_rad[0]), float(out.command.speed_m_s[0])
    vy = v * math.sin(h)
    assert vy > 0.0  # towards the middle (y = 0.1), away from the nearer lower border
    assert v * math.cos(h) > 0.5  # and on along the passage


def test_a_neighbour_that_does_not_cooperate_is_avoided_whole() -> None:
    # A hovering vehicle 2.5 m straight ahead; the law flies on at 2 m/s. Cooperating, this UAV would take half
    # the room; not cooperating, all of it: it must slow more.
    def speed_toward(cooperating: bool) -> float:
        nb = safety.Neighbours(
            np.array([0]),
            np.array([2.5]),
            np.array([0.0]),
            np.zeros(1),
            np.zeros(1),
            np.zeros(1),
            np.array([cooperating]),
        )
        out = run_filter([0.0], [0.0], [0.0], [2.0], [0.0], [2.0], neighbours=nb)
        return float(out.command.speed_m_s[0] * math.cos(out.command.heading_rad[0]))

    half, whole = speed_toward(True), speed_toward(False)
    assert whole < half < 2.0
    # Not cooperating: the room 0.5 m may shrink by gain * room per second: 0.5 m/s along the line.
    assert whole == pytest.approx(0.5, abs=1e-9)


def test_it_may_slow_below_v_min_to_a_hover() -> None:
    nb = safety.Neighbours(
        np.array([0]), np.array([2.0]), np.array([0.0]), np.zeros(1), np.zeros(1), np.zeros(1), np.array([False])
    )
    out = run_filter([0.0], [0.0], [0.0], [1.2], [0.0], [1.2], neighbours=nb)
    # Against the heading's turn limit the UAV can only stop: it hovers.
    assert float(out.command.speed_m_s[0] * math.cos(out.command.heading_rad[0])) <= 1e-9


def test_margins() -> None:
    m = safety.own_margin_m(
        position_uncertainty_m=0.3, latency_s=0.1, speed_m_s=2.0, disturbance_m_s=0.2, gain_per_s=1.0
    )
    assert float(m) == pytest.approx(0.3 + 0.2 + 0.2)
    assert float(safety.peer_margin_m(position_uncertainty_m=0.1, age_s=0.5, speed_m_s=2.0)) == pytest.approx(1.1)
    assert float(safety.own_margin_m()) == 0.0


def test_the_gain_must_be_within_one_over_t() -> None:
    with pytest.raises(ValueError, match="gain_per_s"):
        safety.SafetyParams(R_P, V_MAX, TURN, T, 2.5)
    with pytest.raises(ValueError, match="gain_per_s"):
        safety.SafetyParams(R_P, V_MAX, TURN, T, 0.0)


def test_tally_and_summary() -> None:
    t = safety.Tally().add(True, 0.4, False, True).add(False, 0.0, False, False).add(True, 0.9, True, False)
    assert t.as_dict() == {
        "steps": 3,
        "interventions": 2,
        "max_correction_m_s": 0.9,
        "infeasible": 1,
        "below_min_speed": 1,
    }
    assert safety.Tally.from_dict(t.as_dict()) == t
    s = safety.summary({2: t, 1: safety.Tally()}, True)
    assert s["interventions"] == 2 and s["max_correction_m_s"] == 0.9 and list(s["per_uav"]) == ["1", "2"]


def test_a_command_that_may_be_flown_blind_is_no_faster_than_the_unseen_allows() -> None:
    # Two vehicles just beyond sensing range (7 m), head-on, each flying a stuck command for 3 s: they close in by
    # twice their run and must keep 2 R_p = 2 m: 2 * 3 s * v <= 5 m.
    p = params(1.0)
    v = safety.blind_speed_m_s(sensing_radius_m=7.0, safety_radius_m=1.0, blind_s=3.0, params=p)
    assert v == pytest.approx(5.0 / 6.0)
    assert 2.0 * v * 3.0 <= 7.0 - 2.0 + 1e-12
    # A vehicle that takes time to stop runs on for its stopping distance too: slower still.
    slow = dataclasses.replace(p, stopping=((0.0, 1.0, 2.5), (0.0, 0.5, 2.0)))
    v_loop = safety.blind_speed_m_s(sensing_radius_m=7.0, safety_radius_m=1.0, blind_s=3.0, params=slow)
    assert 0.0 < v_loop < v
    assert v_loop * 3.0 + float(np.interp(v_loop, (0.0, 1.0, 2.5), (0.0, 0.5, 2.0))) <= 2.5 + 1e-12
    # Never above v_max; nothing when the range cannot hold two vehicles apart.
    assert safety.blind_speed_m_s(sensing_radius_m=70.0, safety_radius_m=1.0, blind_s=0.5, params=p) == p.speed_max_m_s
    assert safety.blind_speed_m_s(sensing_radius_m=2.0, safety_radius_m=1.0, blind_s=3.0, params=p) == 0.0


def test_bring_up_shortens_a_long_setpoint_timeout_and_leaves_a_short_one() -> None:
    # auto: the longest whole number of periods a command may fly blind and still cruise, at least three. With
    # R_s = 7, R_p = 1 and model (3): (7 - 2) / (2 * 1.2 m/s) = 2.08 s, so 4 periods of 0.5 s.
    p = params(1.0)
    auto = safety.auto_setpoint_timeout_s(
        period_s=0.5, cruise_speed_m_s=1.2, sensing_radius_m=7.0, safety_radius_m=1.0, params=p
    )
    assert auto == pytest.approx(2.0)
    blind = safety.blind_speed_m_s(sensing_radius_m=7.0, safety_radius_m=1.0, blind_s=auto, params=p)
    longer = safety.blind_speed_m_s(sensing_radius_m=7.0, safety_radius_m=1.0, blind_s=auto + 0.5, params=p)
    assert blind >= 1.2 > longer
    # A vehicle that takes time to stop may fly blind less long; never fewer than three periods; a fast cruise.
    slow = dataclasses.replace(p, stopping=((0.0, 1.0, 2.5), (0.0, 0.5, 2.0)))
    kw = {"period_s": 0.5, "sensing_radius_m": 7.0, "safety_radius_m": 1.0}
    assert safety.auto_setpoint_timeout_s(cruise_speed_m_s=1.2, params=slow, **kw) < auto
    assert safety.auto_setpoint_timeout_s(cruise_speed_m_s=2.5, params=p, **kw) == pytest.approx(1.5)
    assert safety.auto_setpoint_timeout_s(cruise_speed_m_s=0.1, params=p, **kw) == pytest.approx(5.0)
    # auto only ever shortens (PX4's 1 s stays); REAL32 read back as set; keep; a number is set either way.
    assert safety.setpoint_timeout_target_s("auto", 3.0, auto) == pytest.approx(2.0)
    assert safety.setpoint_timeout_target_s("auto", 1.0, auto) is None
    assert safety.setpoint_timeout_target_s("auto", 2.0 + 5e-4, auto) is None
    assert safety.setpoint_timeout_target_s("auto", None, auto) == pytest.approx(2.0)
    assert safety.setpoint_timeout_target_s("keep", 3.0, auto) is None
    assert safety.setpoint_timeout_target_s(2.5, 3.0, auto) == 2.5
    assert safety.setpoint_timeout_target_s(2.5, 1.0, auto) == 2.5
    assert safety.setpoint_timeout_target_s(2.5, 2.5, auto) is None

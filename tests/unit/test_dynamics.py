"""Model (3) as the autopilot stub flies it: limits, exactness against advance() and swarm.run.sim, hold,
braking, takeoff, landing and the return flight."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm.core import dynamics
from swarm.core.dynamics import Limits, Motion, Setpoint, State
from swarm.core.geometry import wrap
from swarm.mission.loader import Mission
from swarm.run import sim

LIM = Limits(speed_min_m_s=0.5, speed_max_m_s=2.5, max_turn_rad=math.pi / 4, period_s=0.5)
T = LIM.period_s


def one(x: float = 0.0, y: float = 0.0, heading: float = 0.0, speed: float = 0.0, alt: float = 10.0) -> State:
    return dynamics.state_of(np.array([x]), np.array([y]), np.array([heading]), np.array([speed]), np.array([alt]))


def setpoint(motion: Motion, **kw: float) -> Setpoint:
    def arr(name: str, default: float = math.nan) -> np.ndarray:
        return np.array([kw.get(name, default)], dtype=float)

    return Setpoint(
        motion=np.array([int(motion)], dtype=np.int8),
        vel_x_m_s=arr("vx", 0.0),
        vel_y_m_s=arr("vy", 0.0),
        climb_m_s=arr("climb", 0.0),
        target_x_m=arr("tx"),
        target_y_m=arr("ty"),
        target_alt_m=arr("talt"),
    )


def test_advance_is_model_3() -> None:
    x, y = dynamics.advance(np.array([1.0]), np.array([2.0]), np.array([math.pi / 2]), np.array([2.0]), 0.5)
    assert x[0] == 1.0 + 2.0 * 0.5 * math.cos(math.pi / 2)
    assert y[0] == 3.0


finite = st.floats(-1e3, 1e3, allow_nan=False)
angle = st.floats(-math.pi, math.pi)


@settings(max_examples=300, deadline=None)
@given(finite, finite, angle, st.floats(0, 3), st.floats(-10, 10), st.floats(-10, 10), st.sampled_from([1.0, 0.5, 0.1]))
def test_velocity_command_stays_within_the_limits(
    x: float, y: float, heading: float, speed: float, vx: float, vy: float, fraction: float
) -> None:
    dt = T * fraction
    s = one(x, y, heading, speed)
    out = dynamics.step(s, setpoint(Motion.VELOCITY, vx=vx, vy=vy), dt, LIM)
    commanded = math.hypot(vx, vy)
    if commanded < LIM.hold_below_m_s:
        assert out.heading_rad[0] == heading  # a hover, at once: keep the heading, stay put
        assert out.speed_m_s[0] == 0.0 and out.x_m[0] == x and out.y_m[0] == y
        return
    v = out.speed_m_s[0]
    assert 0.0 < v <= LIM.speed_max_m_s
    # Below v_min too: the safety filter may slow a copter down (numpy's hypot and math's may differ by an ulp).
    assert math.isclose(v, min(commanded, LIM.speed_max_m_s), rel_tol=1e-15)
    turn = float(wrap(out.heading_rad[0] - heading))
    assert abs(turn) <= LIM.max_turn_rad * fraction + 1e-12
    # Model (3): the whole step along the new heading at the new speed.
    assert math.isclose(out.x_m[0], x + v * dt * math.cos(out.heading_rad[0]), abs_tol=1e-9)
    assert math.isclose(out.y_m[0], y + v * dt * math.sin(out.heading_rad[0]), abs_tol=1e-9)
    assert -math.pi <= out.heading_rad[0] < math.pi  # [-pi, pi), the one wrap convention


@settings(max_examples=300, deadline=None)
@given(finite, finite, st.floats(-math.pi / 2, math.pi / 2), st.floats(-1, 1), st.floats(0.5, 2.5))
def test_a_command_within_the_limits_is_flown_as_advance_flies_it(
    x: float, y: float, heading: float, turn_fraction: float, speed: float
) -> None:
    new_heading = heading + turn_fraction * LIM.max_turn_rad
    s = one(x, y, heading, 1.0)
    vx, vy = speed * math.cos(new_heading), speed * math.sin(new_heading)
    sp = dynamics.velocity_setpoint(np.array([vx]), np.array([vy]))
    out = dynamics.step(s, sp, T, LIM)
    ex, ey = dynamics.advance(np.array([x]), np.array([y]), np.array([new_heading]), np.array([speed]), T)
    assert abs(out.x_m[0] - ex[0]) <= 1e-12 * max(1.0, abs(x))
    assert abs(out.y_m[0] - ey[0]) <= 1e-12 * max(1.0, abs(y))
    assert math.isclose(out.heading_rad[0], new_heading, rel_tol=0, abs_tol=1e-14)
    assert math.isclose(out.speed_m_s[0], speed, rel_tol=1e-15)


def test_the_stub_dynamics_reproduce_the_in_process_engine(regular: Mission) -> None:
    """Feed swarm.run.sim's commands to step() as velocity vectors: the same flight, to rounding."""
    run = sim.run(regular, steps=200)
    traj = run.trajectory
    p = regular.law
    lim = Limits(p.speed_min_m_s, p.speed_max_m_s, p.max_turn_rad, regular.period_s)
    s = dynamics.state_of(traj.x_m[0], traj.y_m[0], traj.heading_rad[0], traj.speed_m_s[0], np.full(traj.n, 10.0))
    for k in range(1, traj.steps):
        h, v = traj.heading_rad[k], traj.speed_m_s[k]  # the command of step k-1, flown into step k
        s = dynamics.step(s, dynamics.velocity_setpoint(v * np.cos(h), v * np.sin(h)), regular.period_s, lim)
        np.testing.assert_allclose(s.x_m, traj.x_m[k], rtol=0, atol=1e-9)
        np.testing.assert_allclose(s.y_m, traj.y_m[k], rtol=0, atol=1e-9)


def test_a_turn_beyond_the_limit_is_clamped_at_the_rate_of_the_limit() -> None:
    s = one(heading=0.0, speed=1.0)
    out = dynamics.step(s, setpoint(Motion.VELOCITY, vx=0.0, vy=-1.0), T, LIM)  # asks for -90 degrees
    assert out.heading_rad[0] == -LIM.max_turn_rad
    out = dynamics.step(s, setpoint(Motion.VELOCITY, vx=0.0, vy=-1.0), T / 5, LIM)
    assert math.isclose(out.heading_rad[0], -LIM.max_turn_rad / 5, rel_tol=1e-12)
    # Turning the short way round across +-pi.
    back = one(heading=math.pi - 0.1, speed=1.0)
    out = dynamics.step(back, setpoint(Motion.VELOCITY, vx=-1.0, vy=-0.1), T, LIM)
    wanted = math.pi + math.atan(0.1) - 2 * math.pi  # just past -pi: 0.2 rad the short way round
    assert math.isclose(out.heading_rad[0], wanted, abs_tol=1e-12)


def test_hold_brakes_at_the_braking_deceleration_and_stops_for_good() -> None:
    s = one(heading=0.3, speed=2.0)
    hold = setpoint(Motion.HOLD)
    dt = 0.05
    start_x, start_y = s.x_m[0], s.y_m[0]
    for _ in range(40):
        s = dynamics.step(s, hold, dt, LIM)
    assert s.speed_m_s[0] == 0.0
    assert s.heading_rad[0] == 0.3
    travelled = math.hypot(s.x_m[0] - start_x, s.y_m[0] - start_y)
    assert math.isclose(travelled, 2.0**2 / (2 * LIM.brake_m_s2), rel_tol=1e-9)
    assert s.alt_m[0] == 10.0
    # One long step brakes to the same point.
    t = dynamics.step(one(heading=0.3, speed=2.0), hold, 5.0, LIM)
    assert math.isclose(t.x_m[0], s.x_m[0], rel_tol=1e-12) and t.speed_m_s[0] == 0.0


def test_a_zero_or_non_finite_velocity_holds() -> None:
    for vx, vy in ((0.0, 0.0), (0.001, 0.0), (math.nan, 1.0), (math.inf, 0.0)):
        out = dynamics.step(one(speed=1.0), setpoint(Motion.VELOCITY, vx=vx, vy=vy), T, LIM)
        assert out.speed_m_s[0] == max(0.0, 1.0 - LIM.brake_m_s2 * T)
        assert np.all(np.isfinite([out.x_m[0], out.y_m[0], out.heading_rad[0], out.alt_m[0]]))


def test_vertical_motion_takeoff_climb_and_landing() -> None:
    s = one(alt=0.0)
    take = setpoint(Motion.TAKEOFF, talt=10.0)
    alts = []
    for _ in range(10):
        s = dynamics.step(s, take, T, LIM)
        alts.append(s.alt_m[0])
    assert alts[0] == LIM.climb_m_s * T and alts[-1] == 10.0 and max(alts) == 10.0
    assert s.x_m[0] == 0.0 and s.y_m[0] == 0.0  # straight up
    climb = dynamics.step(s, setpoint(Motion.VELOCITY, vx=1.0, climb=100.0), T, LIM)
    assert climb.alt_m[0] == 10.0 + LIM.climb_m_s * T  # clamped to the climb rate
    sink = dynamics.step(s, setpoint(Motion.VELOCITY, vx=1.0, climb=-100.0), T, LIM)
    assert sink.alt_m[0] == 10.0 - LIM.descent_m_s * T
    land = setpoint(Motion.LAND)
    for _ in range(100):
        s = dynamics.step(s, land, T, LIM)
    assert s.alt_m[0] == 0.0
    ground = dynamics.step(one(x=3.0, speed=2.0, alt=5.0), setpoint(Motion.GROUND), T, LIM)
    assert (ground.x_m[0], ground.alt_m[0], ground.speed_m_s[0]) == (3.0, 0.0, 0.0)


def test_goto_flies_to_the_target_and_stops_there() -> None:
    s = one(x=0.0, y=0.0, heading=math.pi, speed=1.0)  # facing away
    go = setpoint(Motion.GOTO, tx=20.0, ty=5.0)
    for _ in range(400):
        s = dynamics.step(s, go, 0.05, LIM)
        assert s.speed_m_s[0] <= LIM.speed_max_m_s
    assert math.hypot(s.x_m[0] - 20.0, s.y_m[0] - 5.0) <= LIM.arrive_m
    slow = Limits(0.5, 2.5, math.pi / 4, 0.5, goto_speed_m_s=1.0)
    out = dynamics.step(one(speed=0.0), setpoint(Motion.GOTO, tx=100.0, ty=0.0), T, slow)
    assert out.speed_m_s[0] == 1.0


def test_vectorised_over_vehicles_with_different_motions() -> None:
    n = 4
    s = dynamics.state_of(np.zeros(n), np.arange(n, dtype=float), np.zeros(n), np.ones(n), np.full(n, 10.0))
    sp = Setpoint(
        motion=np.array([Motion.GROUND, Motion.VELOCITY, Motion.HOLD, Motion.TAKEOFF], dtype=np.int8),
        vel_x_m_s=np.array([9.0, 1.0, 9.0, 9.0]),
        vel_y_m_s=np.zeros(n),
        climb_m_s=np.zeros(n),
        target_x_m=np.full(n, np.nan),
        target_y_m=np.full(n, np.nan),
        target_alt_m=np.array([np.nan, np.nan, np.nan, 20.0]),
    )
    out = dynamics.step(s, sp, T, LIM)
    stop = 1.0**2 / (2 * LIM.brake_m_s2)  # stops within the step
    assert out.x_m.tolist() == [0.0, 0.5, stop, stop]
    assert out.alt_m.tolist() == [0.0, 10.0, 10.0, 10.0 + LIM.climb_m_s * T]

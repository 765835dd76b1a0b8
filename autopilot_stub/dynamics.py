"""Model (3) of the paper: the discrete-time unicycle every UAV of valley-swarm flies.

Pure and vectorised; the in-process engine and the autopilot stub both integrate with it.
Valley frame: x along the valley, y across it, heading counter-clockwise from +x; altitude up.

:func:`advance` is the paper's position update. :func:`step` is what the autopilot stub flies: a
whole vehicle (a copter) whose horizontal motion in GUIDED velocity control *is* model (3):

- the commanded horizontal velocity vector becomes a speed and a heading; the speed is clamped to
  [v_min, v_max] and the heading may turn by at most ``max_turn_rad`` per control period T (a rate of
  max_turn_rad / T, so a step shorter than T turns proportionally less). Model (3) changes speed and
  heading at once at the start of a step, and so does this: with ``dt_s == period_s`` and a command
  already within the limits, ``step`` gives ``advance(x, y, heading, speed, T)`` to rounding;
- a commanded velocity below ``hold_below_m_s`` means "hold": the copter brakes to a hover, as
  ArduPilot does on a zero velocity, and as the stub does after GUID_TIMEOUT. Braking is the one
  gradual change: a constant deceleration ``brake_m_s2`` along the heading, which it keeps;
- the vertical axis is the copter's own (takeoff, climb and descent rates, landing); the paper's
  model is planar.

:func:`wind_velocity` and :func:`drift` are the stub's wind (``faults.wind``): a velocity per control
period, drawn from the generator passed in, that carries the positions of the vehicles flying velocity
commands beyond model (3): the error of the autopilot's velocity tracking in gusts. Position-holding motions
(hover, takeoff, landing, RTL) hold against it, as a copter's position controller does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int8]


def advance(
    x_m: FloatArray, y_m: FloatArray, heading_rad: FloatArray, speed_m_s: FloatArray, dt_s: float
) -> tuple[FloatArray, FloatArray]:
    """x(k+1) = x(k) + v T cos(theta), y(k+1) = y(k) + v T sin(theta)."""
    return x_m + speed_m_s * dt_s * np.cos(heading_rad), y_m + speed_m_s * dt_s * np.sin(heading_rad)


class Motion(IntEnum):
    """What a vehicle's autopilot does with it during one step."""

    GROUND = 0  # on the ground (disarmed or waiting to take off): nothing moves
    VELOCITY = 1  # GUIDED velocity control: model (3) horizontally, the commanded climb rate vertically
    HOLD = 2  # brake to a hover and hold the altitude (BRAKE, LOITER, a zero velocity, GUID_TIMEOUT)
    TAKEOFF = 3  # hold horizontally, climb to target_alt_m at climb_m_s
    LAND = 4  # brake, descend at land_m_s to the ground
    GOTO = 5  # fly to (target_x_m, target_y_m) at up to v_max, turn-limited, holding the altitude (RTL)


@dataclass(frozen=True)
class Limits:
    speed_min_m_s: float  # v_min: the least speed of model (3) in the air
    speed_max_m_s: float  # v_max
    max_turn_rad: float  # dtheta_max per period
    period_s: float  # T, the period the turn limit is stated for
    # The copter's own rates: one value for all vehicles, or one per vehicle (its parameters).
    brake_m_s2: float | FloatArray = 2.5  # braking deceleration (ArduPilot's LOIT_BRK_ACCEL, 250 cm/s/s)
    climb_m_s: float | FloatArray = 2.5  # takeoff and maximum climb rate (WPNAV_SPEED_UP, 250 cm/s)
    descent_m_s: float | FloatArray = 1.5  # maximum descent rate in velocity control (WPNAV_SPEED_DN)
    land_m_s: float | FloatArray = 0.5  # final descent rate when landing (LAND_SPEED, 50 cm/s)
    goto_speed_m_s: float | FloatArray = math.inf  # GOTO (RTL) cruise speed, at most v_max
    hold_below_m_s: float = 0.01  # a commanded horizontal speed below this means "hold"
    arrive_m: float = 0.05  # GOTO: this close to the target counts as there


@dataclass(frozen=True)
class State:
    """Every vehicle's physical state; arrays of shape (n,). ``speed_m_s`` and ``heading_rad`` are
    the horizontal velocity flown during the last step (model (3)'s state)."""

    x_m: FloatArray
    y_m: FloatArray
    heading_rad: FloatArray
    speed_m_s: FloatArray
    alt_m: FloatArray  # above home, up
    climb_m_s: FloatArray  # vertical speed during the last step, up


@dataclass(frozen=True)
class Setpoint:
    """What each vehicle's autopilot asks of it; arrays of shape (n,). Fields a motion does not use
    are ignored (any value, NaN included)."""

    motion: IntArray  # Motion values
    vel_x_m_s: FloatArray  # VELOCITY: commanded horizontal velocity, valley frame
    vel_y_m_s: FloatArray
    climb_m_s: FloatArray  # VELOCITY: commanded climb rate (up; MAVLink's -vz)
    target_x_m: FloatArray  # GOTO
    target_y_m: FloatArray
    target_alt_m: FloatArray  # TAKEOFF


def state_of(
    x_m: FloatArray,
    y_m: FloatArray,
    heading_rad: FloatArray,
    speed_m_s: FloatArray | None = None,
    alt_m: FloatArray | None = None,
) -> State:
    """A State from positions and headings (speed and altitude default to 0: on the ground)."""
    x = np.asarray(x_m, dtype=float)
    zero = np.zeros_like(x)
    return State(
        x_m=x,
        y_m=np.asarray(y_m, dtype=float),
        heading_rad=np.asarray(heading_rad, dtype=float),
        speed_m_s=zero.copy() if speed_m_s is None else np.asarray(speed_m_s, dtype=float),
        alt_m=zero.copy() if alt_m is None else np.asarray(alt_m, dtype=float),
        climb_m_s=zero.copy(),
    )


def velocity_setpoint(vel_x_m_s: FloatArray, vel_y_m_s: FloatArray, climb_m_s: FloatArray | None = None) -> Setpoint:
    """A VELOCITY setpoint for every vehicle (a convenience for tests and tools)."""
    vx = np.asarray(vel_x_m_s, dtype=float)
    nan = np.full_like(vx, np.nan)
    return Setpoint(
        motion=np.full(vx.shape, int(Motion.VELOCITY), dtype=np.int8),
        vel_x_m_s=vx,
        vel_y_m_s=np.asarray(vel_y_m_s, dtype=float),
        climb_m_s=np.zeros_like(vx) if climb_m_s is None else np.asarray(climb_m_s, dtype=float),
        target_x_m=nan,
        target_y_m=nan.copy(),
        target_alt_m=nan.copy(),
    )


def _wrap(a: FloatArray) -> FloatArray:
    """An angle in (-pi, pi]; angles already there are returned unchanged, bit for bit (adding and
    subtracting pi would round them)."""
    inside = (a > -math.pi) & (a <= math.pi)
    if bool(np.all(inside)):
        return a
    w = np.remainder(a + math.pi, 2.0 * math.pi) - math.pi
    w = np.where(w == -math.pi, math.pi, w)
    return np.where(inside, a, w)


def _finite(a: FloatArray, default: float | FloatArray) -> FloatArray:
    return np.where(np.isfinite(a), a, default)


def step(state: State, setpoint: Setpoint, dt_s: float, limits: Limits) -> State:
    """Fly every vehicle for ``dt_s`` seconds. Pure; any setpoint (NaN and inf included) gives a finite
    state from a finite one: a non-finite velocity command holds, a non-finite target stays put."""
    with np.errstate(all="ignore"):
        return _step(state, setpoint, dt_s, limits)


def _step(s: State, sp: Setpoint, dt: float, lim: Limits) -> State:
    motion = sp.motion
    x, y, heading, speed, alt = s.x_m, s.y_m, s.heading_rad, s.speed_m_s, s.alt_m
    vx, vy = sp.vel_x_m_s, sp.vel_y_m_s
    cmd_speed = np.hypot(vx, vy)
    velocity = (motion == Motion.VELOCITY) & (cmd_speed >= lim.hold_below_m_s) & (cmd_speed < math.inf)
    goto = motion == Motion.GOTO
    tx = _finite(sp.target_x_m, x)
    ty = _finite(sp.target_y_m, y)
    to_go = np.hypot(tx - x, ty - y)
    goto = goto & (to_go > lim.arrive_m)
    moving = velocity | goto

    desired = np.where(velocity, np.arctan2(vy, vx), np.where(goto, np.arctan2(ty - y, tx - x), heading))
    max_turn = lim.max_turn_rad * dt / lim.period_s
    turn = _wrap(desired - heading)
    within = np.abs(turn) <= max_turn
    # Within the limit the heading *is* the command (not heading + turn, which would round).
    turned = _wrap(np.where(within, desired, heading + np.copysign(max_turn, turn)))
    new_heading = np.where(moving, turned, heading)

    v_cmd = np.minimum(np.maximum(cmd_speed, lim.speed_min_m_s), lim.speed_max_m_s)
    # GOTO: cruise at v_max, slow down to stop at the target, and turn on the spot when facing away.
    cruise = np.minimum(lim.speed_max_m_s, lim.goto_speed_m_s)
    v_goto = np.minimum(cruise, np.minimum(to_go / dt, np.sqrt(2.0 * lim.brake_m_s2 * to_go)))
    v_goto = v_goto * np.maximum(0.0, np.cos(desired - new_heading))
    new_speed = np.where(velocity, v_cmd, np.where(goto, v_goto, 0.0))

    # Braking: constant deceleration until stopped; the mean speed over the step moves the vehicle.
    braked = np.maximum(0.0, speed - lim.brake_m_s2 * dt)
    stop_dist = np.where(
        speed > lim.brake_m_s2 * dt, 0.5 * (speed + braked) * dt, speed * speed / (2.0 * lim.brake_m_s2)
    )
    on_ground = motion == Motion.GROUND
    brake_speed = np.where(on_ground, 0.0, braked)
    new_speed = np.where(moving, new_speed, brake_speed)
    flown_speed = np.where(moving, new_speed, np.where(on_ground, 0.0, stop_dist / dt))
    nx, ny = advance(x, y, new_heading, flown_speed, dt)

    climb_cmd = np.minimum(np.maximum(_finite(sp.climb_m_s, 0.0), -lim.descent_m_s), lim.climb_m_s)
    target_alt = _finite(sp.target_alt_m, alt)
    takeoff_alt = np.where(
        target_alt >= alt,
        np.minimum(target_alt, alt + lim.climb_m_s * dt),
        np.maximum(target_alt, alt - lim.descent_m_s * dt),
    )
    new_alt = np.select(
        [on_ground, motion == Motion.VELOCITY, motion == Motion.TAKEOFF, motion == Motion.LAND],
        [
            np.zeros_like(alt),
            np.maximum(0.0, alt + climb_cmd * dt),
            takeoff_alt,
            np.maximum(0.0, alt - lim.land_m_s * dt),
        ],
        alt,
    )
    return State(
        x_m=nx,
        y_m=ny,
        heading_rad=new_heading,
        speed_m_s=new_speed,
        alt_m=new_alt,
        climb_m_s=(new_alt - alt) / dt,
    )


def wind_velocity(
    rng: np.random.Generator, n: int, sigma_m_s: float, mean_x_m_s: float = 0.0, mean_y_m_s: float = 0.0
) -> tuple[FloatArray, FloatArray]:
    """The wind at each of ``n`` vehicles during one control period (valley frame, m/s): the mean plus an
    isotropic Gaussian gust, ``sigma_m_s`` per axis. Draws 2 n numbers from ``rng`` whatever sigma is, so
    the draws that follow do not depend on it."""
    g = rng.standard_normal((2, n))
    return mean_x_m_s + sigma_m_s * g[0], mean_y_m_s + sigma_m_s * g[1]


def velocity_flight(setpoint: Setpoint, limits: Limits) -> npt.NDArray[np.bool_]:
    """Which vehicles fly a velocity command (VELOCITY, a finite speed of at least ``hold_below_m_s``): the
    ones the wind carries. Every other motion holds a position (hover, takeoff, landing) or flies to one
    (RTL), and a copter's position controller holds it against the wind."""
    cmd_speed = np.hypot(setpoint.vel_x_m_s, setpoint.vel_y_m_s)
    with np.errstate(invalid="ignore"):
        flying: npt.NDArray[np.bool_] = (
            (setpoint.motion == Motion.VELOCITY) & (cmd_speed >= limits.hold_below_m_s) & (cmd_speed < math.inf)
        )
    return flying


def drift(
    state: State, wind_x_m_s: FloatArray, wind_y_m_s: FloatArray, dt_s: float, carried: npt.NDArray[np.bool_]
) -> State:
    """``state`` carried by the wind for ``dt_s``: the positions of the ``carried`` vehicles that are in the
    air move by wind * dt. Heading and speed stay model (3)'s (the vehicle's own motion through the air).
    Pure."""
    moved = carried & (state.alt_m > 0.0)
    return State(
        x_m=np.where(moved, state.x_m + wind_x_m_s * dt_s, state.x_m),
        y_m=np.where(moved, state.y_m + wind_y_m_s * dt_s, state.y_m),
        heading_rad=state.heading_rad,
        speed_m_s=state.speed_m_s,
        alt_m=state.alt_m,
        climb_m_s=state.climb_m_s,
    )

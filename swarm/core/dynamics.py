"""Model (3) of the paper: the discrete-time unicycle every UAV of valley-swarm flies, and a copter's velocity loop.

Pure and vectorised; the in-process engine and the autopilot stub both integrate with it.
Valley frame: x along the valley, y across it, heading counter-clockwise from +x; altitude up.

:func:`advance` is the paper's position update. :func:`step` is what the autopilot stub flies by default: a
whole vehicle (a copter) whose horizontal motion in GUIDED velocity control *is* model (3):

- the commanded horizontal velocity vector becomes a speed and a heading; the speed is clamped to
  [0, v_max] (v_min is the law's: a slower command, the safety filter's, is flown as it is) and the heading
  may turn by at most ``max_turn_rad`` per control period T (a rate of max_turn_rad / T, so a step shorter
  than T turns proportionally less). Model (3) changes speed and heading at once at the start of a step,
  and so does this: with ``dt_s == period_s`` and a command already within the limits, ``step`` gives
  ``advance(x, y, heading, speed, T)`` to rounding;
- a commanded velocity below ``hold_below_m_s`` is a hover, flown at once like any other command of model
  (3) (the safety filter's hover; the copter's velocity loop flies it gradually). The autopilot's own holds
  (HOLD: BRAKE, LOITER, after GUID_TIMEOUT) brake: the one gradual change of model (3), a constant
  deceleration ``brake_m_s2`` along the heading, which it keeps;
- the vertical axis is the copter's own (takeoff, climb and descent rates, landing); the paper's
  model is planar.

:func:`wind_velocity` and :func:`drift` are the stub's wind (``faults.wind``) with model (3): a velocity per
control period, drawn from the generator passed in, that carries the positions of the vehicles flying velocity
commands beyond model (3): the error of the autopilot's velocity tracking in gusts. Position-holding motions
(hover, takeoff, landing, RTL) hold against it, as a copter's position controller does.

:func:`fly` is a copter instead of model (3) (the mission's ``vehicle.velocity_loop``): :class:`VelocityLoop`,
ArduPilot Copter's horizontal position controller (AC_PosControl) as GUIDED flies a velocity setpoint, reduced
to what shapes the response. A kinematic shaper turns the setpoint into a desired path: its acceleration goes
towards ``(jerk / accel) * (setpoint - desired velocity)``, at most ``accel_max``, changing at most at
``jerk_max``; a position target moves along the desired velocity. The controller adds the position error times
PSC_POSXY_P to the desired velocity and asks the desired acceleration plus a PI (PSC_VELXY_P, _I) of the
velocity error, at most the lean angle's; the flown acceleration follows it with a first-order lag (attitude and
thrust), and linear drag pulls the velocity towards the wind's. So the velocity vector follows the setpoint with
no turn limit (a copter is holonomic); the yaw follows the setpoint's direction at ``yaw_rate_max``. The wind is
a disturbance the loop rejects: a steady wind in steady state (the integrator holds its drag), a gust only with
the loop's lag. The preset :data:`ARDUCOPTER` is fitted to ArduPilot Copter 4.5.7 SITL's recorded response.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
import numpy.typing as npt

from swarm.core.geometry import wrap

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
    speed_min_m_s: float  # v_min: the law's least speed (a copter flies a slower command, down to a hover)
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
class CopterState:
    """The velocity loop's state (:func:`fly`); arrays of shape (n, 2), valley frame (x, y)."""

    vel_m_s: FloatArray  # the flown horizontal velocity
    accel_m_s2: FloatArray  # the flown (thrust) acceleration, lagging the controller's
    path_vel_m_s: FloatArray  # the kinematic shaper's desired velocity
    path_accel_m_s2: FloatArray  # ... and desired acceleration
    pos_error_m: FloatArray  # the position target minus the position
    integral_m_s2: FloatArray  # the velocity PI's integrator (what holds the drag)


@dataclass(frozen=True)
class State:
    """Every vehicle's physical state; arrays of shape (n,). ``speed_m_s`` and ``heading_rad`` are
    the horizontal velocity flown during the last step (model (3)'s state). With the velocity loop
    (:func:`fly`) ``copter`` holds its state: the flown velocity is ``copter.vel_m_s``, ``speed_m_s`` its
    length and ``heading_rad`` the yaw, which need not be the direction of flight."""

    x_m: FloatArray
    y_m: FloatArray
    heading_rad: FloatArray
    speed_m_s: FloatArray
    alt_m: FloatArray  # above home, up
    climb_m_s: FloatArray  # vertical speed during the last step, up
    copter: CopterState | None = None  # None: model (3)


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
    """An angle in [-pi, pi) (:func:`swarm.core.geometry.wrap`'s convention); angles already there are
    returned unchanged, bit for bit (adding and subtracting pi would round them)."""
    inside = (a >= -math.pi) & (a < math.pi)
    if bool(np.all(inside)):
        return a
    return np.where(inside, a, wrap(a))


def _finite(a: FloatArray, default: float | FloatArray) -> FloatArray:
    return np.where(np.isfinite(a), a, default)


def turned(heading: FloatArray, desired: FloatArray, max_turn: float | FloatArray) -> FloatArray:
    """``heading`` turned towards ``desired`` by at most ``max_turn``, the short way round: where a vehicle that
    turns at a limited rate points after that much turning (model (3), a copter's yaw)."""
    turn = _wrap(desired - heading)
    within = np.abs(turn) <= max_turn
    # Within the limit the heading *is* the command (not heading + turn, which would round).
    return _wrap(np.where(within, desired, heading + np.copysign(max_turn, turn)))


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
    turned_rad = turned(heading, desired, lim.max_turn_rad * dt / lim.period_s)
    new_heading = np.where(moving, turned_rad, heading)

    # [0, v_max], not [v_min, v_max]: v_min is the law's, and the safety filter may slow a UAV below it.
    v_cmd = np.minimum(cmd_speed, lim.speed_max_m_s)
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
    # A velocity command of zero (below hold_below_m_s) is flown as model (3) flies any other: at once. Only the
    # autopilot's own holds (HOLD: BRAKE, LOITER, GUID_TIMEOUT) brake.
    on_ground = motion == Motion.GROUND
    stopped = on_ground | ((motion == Motion.VELOCITY) & (cmd_speed < lim.hold_below_m_s))
    brake_speed = np.where(stopped, 0.0, braked)
    new_speed = np.where(moving, new_speed, brake_speed)
    flown_speed = np.where(moving, new_speed, np.where(stopped, 0.0, stop_dist / dt))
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


GRAVITY_M_S2 = 9.80665
ANGLE_MAX_RAD = math.radians(30.0)  # ArduPilot's ANGLE_MAX default, 3000 cdeg (PSC_ANGLE_MAX 0 uses it)
SLEW_YAW_RAD_S = math.radians(60.0)  # ATC_SLEW_YAW default, 6000 cdeg/s


@dataclass(frozen=True)
class VelocityLoop:
    """The velocity loop's parameters (see the module's docstring): one value for all vehicles, or one per
    vehicle. ArduPilot's parameter names where one exists; SI units here (cm there)."""

    accel_max_m_s2: float | FloatArray  # the shaper's acceleration limit: WPNAV_ACCEL (GUIDED uses it)
    jerk_max_m_s3: float | FloatArray  # the shaper's jerk limit: PSC_JERK_XY
    time_constant_s: float | FloatArray  # lag of the flown acceleration behind the asked (lean angle, thrust)
    drag_per_s: float | FloatArray  # linear drag: the air pulls the velocity towards the wind's at this rate
    pos_gain_per_s: float | FloatArray = 1.0  # PSC_POSXY_P
    vel_gain_per_s: float | FloatArray = 2.0  # PSC_VELXY_P
    vel_integral_per_s2: float | FloatArray = 1.0  # PSC_VELXY_I
    lean_accel_max_m_s2: float | FloatArray = GRAVITY_M_S2 * math.tan(ANGLE_MAX_RAD)  # what the lean allows
    yaw_rate_max_rad_s: float | FloatArray = SLEW_YAW_RAD_S
    substep_s: float = 0.01  # integration step; a step of dt is cut into equal substeps of at most this

    def problem(self) -> str | None:
        """What is wrong with these values, or None."""
        for name in LOOP_KEYS:
            value = np.asarray(getattr(self, name), dtype=float)
            positive = name in _POSITIVE_KEYS
            ok = bool(np.all(np.isfinite(value)) and np.all(value > 0 if positive else value >= 0))
            if not ok:
                return f"{name}: expected {'a number > 0' if positive else 'a number >= 0'}, got {getattr(self, name)}"
        if self.substep_s > 0.1:
            return f"substep_s: expected at most 0.1 s, got {self.substep_s}"
        return None


LOOP_KEYS = tuple(VelocityLoop.__dataclass_fields__)
_POSITIVE_KEYS = frozenset(
    {"accel_max_m_s2", "jerk_max_m_s3", "lean_accel_max_m_s2", "yaw_rate_max_rad_s", "substep_s"}
)

# ArduPilot Copter 4.5.7 SITL (quad +, default parameters), fitted by `python tools/fit_velocity_loop.py` to
# /work/shared/evidence/arducopter-4.5.7-sitl-velocity-steps.csv: least squares on the velocity response over
# accel_max, jerk_max, time_constant and drag, the gains at ArduPilot's defaults; the yaw rate is ATC_SLEW_YAW's
# default, as measured in the same recording.
ARDUCOPTER = VelocityLoop(
    accel_max_m_s2=2.11,
    jerk_max_m_s3=4.39,
    time_constant_s=0.108,
    drag_per_s=0.239,
)
PRESETS: dict[str, VelocityLoop] = {"arducopter": ARDUCOPTER}


def copter_of(state: State, loop: VelocityLoop) -> CopterState:
    """The loop's state of vehicles flying ``state``'s velocity steadily in still air, as ArduPilot starts its
    controller from the vehicle's present motion: no position error, the integrator holding the drag."""
    v = np.column_stack([state.speed_m_s * np.cos(state.heading_rad), state.speed_m_s * np.sin(state.heading_rad)])
    hold = _column(loop.drag_per_s) * v
    zero = np.zeros_like(v)
    return CopterState(
        vel_m_s=v,
        accel_m_s2=hold,
        path_vel_m_s=v.copy(),
        path_accel_m_s2=zero,
        pos_error_m=zero.copy(),
        integral_m_s2=hold.copy(),
    )


def _column(value: float | FloatArray) -> FloatArray:
    """A parameter as a column, to scale (n, 2) vectors row by row."""
    return np.asarray(value, dtype=float).reshape(-1, 1)


def _limited(vec: FloatArray, max_length: FloatArray) -> FloatArray:
    """Each row of ``vec`` shortened to at most ``max_length`` (a column), its direction kept."""
    length = np.hypot(vec[:, 0], vec[:, 1])[:, None]
    return np.where(length > max_length, vec * (max_length / length), vec)


def fly(
    state: State,
    setpoint: Setpoint,
    wind_x_m_s: FloatArray,
    wind_y_m_s: FloatArray,
    dt_s: float,
    limits: Limits,
    loop: VelocityLoop,
) -> State:
    """Fly every vehicle for ``dt_s`` seconds as a copter with ``loop``, in the wind (valley frame, m/s; it
    acts on the vehicles flying a velocity command, in the air, as with model (3)). Pure.

    Velocity control and every hover (a hold command, HOLD, takeoff, landing) go through the loop: a
    command's speed is clamped to [0, v_max], a hold is a zero velocity. RTL (GOTO) and the ground are model
    (3)'s, and the loop restarts from the motion they leave (as ArduPilot's controllers do on a mode
    change); the vertical axis is model (3)'s."""
    with np.errstate(all="ignore"):
        return _fly(state, setpoint, wind_x_m_s, wind_y_m_s, dt_s, limits, loop)


def _fly(s: State, sp: Setpoint, wx: FloatArray, wy: FloatArray, dt: float, lim: Limits, loop: VelocityLoop) -> State:
    base = _step(s, sp, dt, lim)  # model (3): the vertical axis, RTL and the ground
    c = s.copter if s.copter is not None else copter_of(s, loop)
    motion = sp.motion
    looped = (motion != Motion.GROUND) & (motion != Motion.GOTO)
    vx, vy = sp.vel_x_m_s, sp.vel_y_m_s
    cmd_speed = np.hypot(vx, vy)
    flying = (motion == Motion.VELOCITY) & (cmd_speed >= lim.hold_below_m_s) & (cmd_speed < math.inf)
    scale = np.minimum(1.0, lim.speed_max_m_s / cmd_speed)
    cmd = np.column_stack([np.where(flying, vx * scale, 0.0), np.where(flying, vy * scale, 0.0)])
    carried = flying & (base.alt_m > 0.0)
    wind = np.column_stack([np.where(carried, wx, 0.0), np.where(carried, wy, 0.0)])

    accel_max, jerk_max = _column(loop.accel_max_m_s2), _column(loop.jerk_max_m_s3)
    lean_max, drag = _column(loop.lean_accel_max_m_s2), _column(loop.drag_per_s)
    kp, kv, ki = _column(loop.pos_gain_per_s), _column(loop.vel_gain_per_s), _column(loop.vel_integral_per_s2)
    shaper_gain = jerk_max / accel_max  # ArduPilot's KPa: the jerk limit sets how the path closes on the setpoint
    substeps = max(1, math.ceil(dt / loop.substep_s - 1e-9))
    h = dt / substeps
    lag = 1.0 - np.exp(-h / _column(loop.time_constant_s))  # a time constant of 0: no lag
    v, a, vd, ad = c.vel_m_s, c.accel_m_s2, c.path_vel_m_s, c.path_accel_m_s2
    pe, integral = c.pos_error_m, c.integral_m_s2
    moved = np.zeros_like(v)
    for _ in range(substeps):
        # The path first moves on, then its acceleration is shaped (AC_PosControl::input_vel_accel_xy's order).
        target_moved = vd * h + 0.5 * ad * (h * h)
        vd = vd + ad * h
        wanted = _limited(shaper_gain * (cmd - vd), accel_max)
        ad = ad + _limited(wanted - ad, jerk_max * h)
        error = vd + kp * pe - v
        integral = _limited(integral + ki * error * h, lean_max)
        asked = _limited(ad + kv * error + integral, lean_max)
        a = a + (asked - a) * lag
        net = a + drag * (wind - v)
        step_moved = v * h + 0.5 * net * (h * h)
        v = v + net * h
        pe = pe + target_moved - step_moved
        moved = moved + step_moved

    desired = np.where(flying, np.arctan2(vy, vx), s.heading_rad)
    yaw = turned(s.heading_rad, desired, np.asarray(loop.yaw_rate_max_rad_s, dtype=float) * dt)
    out = State(
        x_m=np.where(looped, s.x_m + moved[:, 0], base.x_m),
        y_m=np.where(looped, s.y_m + moved[:, 1], base.y_m),
        heading_rad=np.where(looped, yaw, base.heading_rad),
        speed_m_s=np.where(looped, np.hypot(v[:, 0], v[:, 1]), base.speed_m_s),
        alt_m=base.alt_m,
        climb_m_s=base.climb_m_s,
    )
    restart = copter_of(out, loop)  # for the vehicles model (3) flew
    keep = looped[:, None]
    copter = CopterState(
        vel_m_s=np.where(keep, v, restart.vel_m_s),
        accel_m_s2=np.where(keep, a, restart.accel_m_s2),
        path_vel_m_s=np.where(keep, vd, restart.path_vel_m_s),
        path_accel_m_s2=np.where(keep, ad, restart.path_accel_m_s2),
        pos_error_m=np.where(keep, pe, restart.pos_error_m),
        integral_m_s2=np.where(keep, integral, restart.integral_m_s2),
    )
    return State(out.x_m, out.y_m, out.heading_rad, out.speed_m_s, out.alt_m, out.climb_m_s, copter)

"""The in-process engine: the same law, ideal sensors, no processes; fast and deterministic.

Shaped like a functional environment: ``transition(state, world) -> state`` is pure, the loop in
:func:`run` only repeats it and keeps the history. Ideal sensors: every UAV senses the exact nearest
point of each border and the exact position of every UAV within R_s (its own border without a range
limit when the mission asks for it), and hears its chain neighbours without loss or delay.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from swarm.core import baseline, dynamics, estimate, frames, gps, law, metrics, plan, safety
from swarm.core import wind as wind_streams
from swarm.core.geometry import Nearest, PolylineBorder, Valley, nearest_each, pairs_within
from swarm.core.law import Command, Observation, Role
from swarm.core.metrics import Trajectory
from swarm.core.plan import Beacon, LawStart, PlannerState
from swarm.mission.loader import BorderRange, Mission
from swarm.node import margins, planned

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.intp]


@dataclass(frozen=True)
class Planning:
    """Every UAV's share of the mission's plan (:mod:`swarm.core.plan`), and the beacons they sent last."""

    planners: tuple[PlannerState, ...]
    outbox: tuple[Beacon, ...]
    guarded: BoolArray  # which UAVs the border guard corrected in the last period
    step: int


@dataclass(frozen=True)
class Physics:
    """What the engine flies beyond model (3), as the stub does and from the same functions: the copter's
    velocity loop (``vehicle:``), the wind (``faults.wind``) and the GPS/EKF error of the positions the UAVs
    believe (``faults.gps``); each vehicle draws from its own generators, seeded from ``faults.seed`` as in the
    stub."""

    vehicle: dynamics.State  # true; with the loop, ``vehicle.copter`` holds its state
    gps_error: gps.GpsError
    gps_rngs: tuple[np.random.Generator, ...]
    wind_rngs: tuple[np.random.Generator, ...]
    # Each UAV's own prediction of where it would be seen now (its believed, predicted position of the last period
    # plus the command it flew for T), and the bound on how far off such predictions have been (swarm.core.safety).
    expected_x_m: FloatArray | None = None
    expected_y_m: FloatArray | None = None
    residual_m: FloatArray | None = None
    estimate: estimate.Estimate | None = None  # the believed positions (swarm.core.estimate), with GPS noise declared


@dataclass(frozen=True)
class SwarmState:
    """Ground truth of every UAV at one step; heading and speed are the last command."""

    x_m: FloatArray
    y_m: FloatArray
    heading_rad: FloatArray
    speed_m_s: FloatArray
    planning: Planning | None = None  # None: the plain law (no plan in the mission)
    filtered: safety.Filtered | None = None  # what the safety filter did in the period that led here
    physics: Physics | None = None  # None: model (3) exactly, ideal sensors
    entered: BoolArray | None = None  # which UAVs have been inside the valley (None: not tracked yet)


def initial_state(mission: Mission) -> SwarmState:
    u = mission.uavs
    planning = None
    if not mission.plan.plain:
        start = plan.initial_state(mission.plan)
        planning = Planning(tuple(start for _ in u), (), np.zeros(len(u), dtype=bool), 0)
    x = np.array([s.x_m for s in u], dtype=float)
    y = np.array([s.y_m for s in u], dtype=float)
    heading = np.array([s.heading_rad for s in u], dtype=float)
    speed = np.array([s.speed_m_s for s in u], dtype=float)
    physics = None
    if mission.vehicle is not None or mission.wind is not None or mission.gps is not None:
        vehicle = dynamics.state_of(x, y, heading, speed, np.full(x.size, mission.site.altitude_m))
        if mission.vehicle is not None:
            vehicle = dynamics.State(
                vehicle.x_m,
                vehicle.y_m,
                vehicle.heading_rad,
                vehicle.speed_m_s,
                vehicle.alt_m,
                vehicle.climb_m_s,
                dynamics.copter_of(vehicle, mission.vehicle.velocity_loop),
            )
        seed = mission.fault_seed
        physics = Physics(
            vehicle,
            gps.no_error(x.size),
            tuple(np.random.default_rng(gps.seed_sequence(seed, i)) for i in range(x.size)),
            tuple(np.random.default_rng(wind_streams.seed_sequence(seed, i)) for i in range(x.size)),
        )
    return SwarmState(x_m=x, y_m=y, heading_rad=heading, speed_m_s=speed, planning=planning, physics=physics)


def observe(state: SwarmState, mission: Mission) -> Observation:
    """What ideal sensors and a lossless network tell every UAV."""
    return _sense(state, mission)[0]


def _sense(
    state: SwarmState, mission: Mission, truth: Believed | None = None
) -> tuple[Observation, list[Nearest], planned.Neighbours]:
    """The observation, and the nearest border points (within R_s, or beyond it with an unlimited range) and the
    neighbours it came from, which the safety filter takes too. With ``truth`` the state's positions are the ones
    the UAVs believe (and predict); the barrier sensor measures from the true ones, and a UAV places what it
    sees by where it believes itself."""
    n = state.x_m.size
    x, y = state.x_m, state.y_m
    role = law.roles(n)
    r_s = mission.sensing_radius_m
    unlimited = mission.extreme_border_range is BorderRange.UNLIMITED
    borders = {}
    valley = mission.valley
    # Both borders in one batch: on a small swarm that costs little more than one.
    if truth is None:
        nearest = nearest_each((valley.upper, valley.lower), x, y, math.inf if unlimited else r_s)
    else:
        nearest = [
            truth.placed(near)
            for near in nearest_each((valley.upper, valley.lower), truth.x_m, truth.y_m, math.inf if unlimited else r_s)
        ]
    for name, near, own in (("upper", nearest[0], Role.UPPER), ("lower", nearest[1], Role.LOWER)):
        if unlimited:
            # Only the extreme UAV that follows this border sees it beyond R_s.
            far = (near.distance_m > r_s) & (role != own)
            near_x = np.where(far, np.nan, near.x_m)
            near_y = np.where(far, np.nan, near.y_m)
        else:
            near_x, near_y = near.x_m, near.y_m
        borders[name] = (near_x, near_y)
    nb = ideal_neighbours(x, y, mission)
    obs = law.observe(
        x_m=x,
        y_m=y,
        heading_rad=state.heading_rad,
        speed_m_s=state.speed_m_s,
        role=role,
        upper_x_m=borders["upper"][0],
        upper_y_m=borders["upper"][1],
        lower_x_m=borders["lower"][0],
        lower_y_m=borders["lower"][1],
        prev_x_m=nb.prev_x_m,
        prev_y_m=nb.prev_y_m,
        next_x_m=nb.next_x_m,
        next_y_m=nb.next_y_m,
        partner_x_m=nb.partner_x_m,
        uav_owner=nb.uav_owner,
        uav_x_m=nb.uav_x_m,
        uav_y_m=nb.uav_y_m,
    )
    return obs, nearest, nb


def ideal_neighbours(x: FloatArray, y: FloatArray, mission: Mission) -> planned.Neighbours:
    """A lossless network and ideal sensors: UAV i hears i - 1 and i + 1 (the extreme UAVs have no chain
    neighbours: NaN), the extreme UAVs each other while within sync range, and every UAV senses all within
    R_s."""
    n = x.size
    pairs = pairs_within(x, y, mission.sensing_radius_m)
    # One array for all six rows: on a few UAVs each array costs more than its contents.
    chain = np.full((6, n), np.nan)
    if n > 2:
        chain[0, 1:-1], chain[1, 1:-1], chain[2, 1:-1], chain[3, 1:-1] = x[:-2], y[:-2], x[2:], y[2:]
    if n >= 2 and math.hypot(x[0] - x[-1], y[0] - y[-1]) <= mission.sync_range_m:
        chain[4, 0], chain[4, -1], chain[5, 0], chain[5, -1] = x[-1], x[0], y[-1], y[0]
    prev_x, prev_y, next_x, next_y, partner_x, partner_y = chain
    return planned.Neighbours(
        prev_x, prev_y, next_x, next_y, partner_x, partner_y, pairs.i, x[pairs.j], y[pairs.j], pairs.j
    )


@dataclass(frozen=True)
class Believed:
    """Where the UAVs really are, and the error of the positions they believe: what they sense of the borders
    is measured from the true position and placed by the believed one."""

    x_m: FloatArray
    y_m: FloatArray
    error_x_m: FloatArray
    error_y_m: FloatArray

    def placed(self, near: Nearest) -> Nearest:
        return Nearest(near.x_m + self.error_x_m, near.y_m + self.error_y_m, near.distance_m)


def _believed(state: SwarmState, mission: Mission) -> tuple[SwarmState, Believed | None]:
    """The state as the UAVs see it: positions with their GPS/EKF error (estimated from the noisy fixes and the
    known motion, swarm.core.estimate) and, with ``safety.response_time_s``, carried forward along the velocity by
    it. Without physics: the state itself."""
    ph = state.physics
    if ph is None:
        return state, None
    err = ph.gps_error
    bx, by = state.x_m + err.offset_x_m, state.y_m + err.offset_y_m
    if ph.estimate is not None:
        bx, by = ph.estimate.x_m, ph.estimate.y_m
    lag = margins.response_time_s(mission) if mission.safety.prediction else 0.0
    if lag > 0.0:
        vx, vy = _velocity(state)
        bx, by = bx + lag * vx, by + lag * vy
    seen = SwarmState(bx, by, state.heading_rad, state.speed_m_s, state.planning, state.filtered, ph, state.entered)
    return seen, Believed(state.x_m, state.y_m, bx - state.x_m, by - state.y_m)


def _velocity(state: SwarmState) -> tuple[FloatArray, FloatArray]:
    """Each vehicle's velocity as its telemetry says: the loop's flown velocity, or model (3)'s command."""
    ph = state.physics
    if ph is not None and ph.vehicle.copter is not None:
        return ph.vehicle.copter.vel_m_s[:, 0].copy(), ph.vehicle.copter.vel_m_s[:, 1].copy()
    return state.speed_m_s * np.cos(state.heading_rad), state.speed_m_s * np.sin(state.heading_rad)


def transition(state: SwarmState, mission: Mission) -> SwarmState:
    """One control period: sense, run the law and the safety filter, fly model (3) (or the mission's physics)."""
    if mission.baseline is not None and state.planning is None:
        return _baseline_transition(state, mission)
    seen, truth = _believed(state, mission)
    if state.planning is not None:
        return _planned_transition(state, seen, truth, state.planning, mission)
    obs, nearest, nb = _sense(seen, mission, truth)
    command = law.step(obs, mission.law)
    frame = np.full(state.x_m.size, mission.plan.heading.initial_rad)
    command, filtered, entered, residual = _filtered(
        state, seen, command, frame, mission, nearest=nearest, neighbours=nb
    )
    x, y, physics = _fly(state, seen, command, residual, mission)
    return SwarmState(x, y, command.heading_rad, command.speed_m_s, filtered=filtered, physics=physics, entered=entered)


def _filtered(
    state: SwarmState,
    seen: SwarmState,
    command: Command,
    frame_rad: FloatArray,
    mission: Mission,
    *,
    active: BoolArray | None = None,
    nearest: Sequence[Nearest] | None = None,
    neighbours: planned.Neighbours | None = None,
) -> tuple[Command, safety.Filtered | None, BoolArray | None, FloatArray | None]:
    """The law's command through the safety filter (when the mission has it on), with each UAV's measured
    prediction error: the command, what the filter did, who has entered the valley, the error bounds."""
    if not mission.safety.filter:
        return command, None, state.entered, None
    ph = state.physics
    residual = None
    if ph is not None:
        residual = np.zeros(state.x_m.size) if ph.residual_m is None else ph.residual_m
        if ph.expected_x_m is not None and ph.expected_y_m is not None:
            off = np.hypot(seen.x_m - ph.expected_x_m, seen.y_m - ph.expected_y_m)
            residual = safety.residual_bound_m(residual, off, mission.period_s)
    entered = state.entered
    filtered, inside = safe_command(
        seen,
        command,
        frame_rad,
        mission,
        active=active,
        nearest=nearest,
        neighbours=neighbours,
        entered=entered,
        residual_m=residual,
    )
    entered = inside if entered is None else entered | inside
    return filtered.command, filtered, entered, residual


def _fly(
    state: SwarmState, seen: SwarmState, command: Command, residual_m: FloatArray | None, mission: Mission
) -> tuple[FloatArray, FloatArray, Physics | None]:
    """One period of flight: model (3) (what ``timing`` says), or the mission's physics as the stub flies it.
    With physics each UAV also expects to be seen at its believed position carried by its command for T."""
    ph = state.physics
    if ph is None:
        fly = law.flown(Command(state.heading_rad, state.speed_m_s), command, mission.law)
        x, y = dynamics.advance(state.x_m, state.y_m, fly.heading_rad, fly.speed_m_s, mission.period_s)
        return x, y, None
    T = mission.period_s
    n = state.x_m.size
    sp = dynamics.velocity_setpoint(
        command.speed_m_s * np.cos(command.heading_rad), command.speed_m_s * np.sin(command.heading_rad)
    )
    limits = dynamics.Limits(mission.law.speed_min_m_s, mission.law.speed_max_m_s, mission.law.max_turn_rad, T)
    wx, wy = np.zeros(n), np.zeros(n)
    w = mission.wind
    if w is not None:
        mean_x, mean_y = (float(v) for v in frames.ned_to_valley(mission.site, w.mean_north_m_s, w.mean_east_m_s))
        carried = dynamics.velocity_flight(sp, limits)
        wx, wy = np.full(n, mean_x), np.full(n, mean_y)
        for i in np.flatnonzero(carried).tolist():
            gx, gy = dynamics.wind_velocity(ph.wind_rngs[i], 1, w.sigma_m_s, mean_x, mean_y)
            wx[i], wy[i] = float(gx[0]), float(gy[0])
    if mission.vehicle is not None:
        vehicle = dynamics.fly(ph.vehicle, sp, wx, wy, T, limits, mission.vehicle.velocity_loop)
    else:
        vehicle = dynamics.step(ph.vehicle, sp, T, limits)
        if w is not None:
            vehicle = dynamics.drift(vehicle, wx, wy, T, dynamics.velocity_flight(sp, limits))
    err = ph.gps_error
    est = ph.estimate
    if mission.gps is not None:
        err = gps.advance(err, ph.gps_rngs, np.ones(n, dtype=bool), T, mission.gps)
        # The known motion of the period: the loop's velocity telemetry (its mean over the period), or model (3)'s
        # command; then the new fix.
        if vehicle.copter is not None:
            v0x, v0y = _velocity(state)
            mx = 0.5 * T * (v0x + vehicle.copter.vel_m_s[:, 0])
            my = 0.5 * T * (v0y + vehicle.copter.vel_m_s[:, 1])
        else:
            mx = T * vehicle.speed_m_s * np.cos(vehicle.heading_rad)
            my = T * vehicle.speed_m_s * np.sin(vehicle.heading_rad)
        est = estimate.update(
            est
            if est is not None
            else estimate.Estimate(state.x_m + ph.gps_error.offset_x_m, state.y_m + ph.gps_error.offset_y_m),
            vehicle.x_m + err.offset_x_m,
            vehicle.y_m + err.offset_y_m,
            mx,
            my,
            estimate.gain(mission.gps.sigma_m),
        )
    ex = seen.x_m + T * command.speed_m_s * np.cos(command.heading_rad)
    ey = seen.y_m + T * command.speed_m_s * np.sin(command.heading_rad)
    return vehicle.x_m, vehicle.y_m, Physics(vehicle, err, ph.gps_rngs, ph.wind_rngs, ex, ey, residual_m, est)


def safe_command(
    state: SwarmState,
    command: Command,
    frame_rad: FloatArray,
    mission: Mission,
    *,
    active: BoolArray | None = None,
    nearest: Sequence[Nearest] | None = None,
    neighbours: planned.Neighbours | None = None,
    entered: BoolArray | None = None,
    residual_m: FloatArray | None = None,
) -> tuple[safety.Filtered, BoolArray]:
    """The safety filter (:mod:`swarm.core.safety`) on every UAV's command, with ideal sensors: every UAV within R_s is
    a cooperating neighbour flying its last command, every real border's nearest point within R_s a barrier
    (``nearest``, ``neighbours``: what the period's sensing already found). A UAV that has been inside the valley
    (``entered``) and is outside now has the crossed border's barrier turned round: it flies back in. One that has
    not entered yet has no border barrier (it would hold it outside). ``residual_m``: each UAV's bound on its own
    prediction error, a margin it keeps (swarm.core.safety.residual_margin_m). Also returns which UAVs are inside."""
    x, y = state.x_m, state.y_m
    n = x.size
    r_s = mission.sensing_radius_m
    valley = mission.valley
    if neighbours is None:
        neighbours = ideal_neighbours(x, y, mission)
    if nearest is None:
        nearest = nearest_each((valley.upper, valley.lower), x, y, r_s)
    j = neighbours.uav_j if neighbours.uav_j is not None else pairs_within(x, y, r_s).j
    vx, vy = state.speed_m_s * np.cos(state.heading_rad), state.speed_m_s * np.sin(state.heading_rad)
    params = margins.safety_params(mission)
    flown = _velocity(state)
    own_m = np.full(n, margins.declared(mission).own_m)
    if residual_m is not None:
        own_m = own_m + safety.residual_margin_m(residual_m, params)
    up, low = nearest[0], nearest[1]
    with np.errstate(invalid="ignore"):
        # Inside a valley between two graphs, the nearest point of the upper border lies above the UAV (along
        # the border's normal) and that of the lower one below it.
        if valley.is_function_of_x:
            over_up, under_low = up.y_m < y, low.y_m > y
            inside = ~(over_up | under_low)
        else:
            inside = valley.contains(x, y)
            # Outside a closed outline: the nearer border is the one crossed.
            du = np.where(np.isnan(up.distance_m), np.inf, up.distance_m)
            nearer_up = du <= np.where(np.isnan(low.distance_m), np.inf, low.distance_m)
            over_up, under_low = ~inside & nearer_up, ~inside & ~nearer_up
        back = np.zeros(n, dtype=bool) if entered is None else entered & ~inside
        seen = np.concatenate(((up.distance_m <= r_s) & (inside | back), (low.distance_m <= r_s) & (inside | back)))
        # Turned round for the border crossed: the inward normal points from the UAV towards the border's foot.
        flip = np.concatenate((back & over_up, back & under_low))
    every = np.arange(n)
    k = j.size
    zeros = np.zeros(2 * n)
    nan = np.full(k + 2 * n, np.nan)
    fx, fy = np.concatenate((x[j], up.x_m, low.x_m)), np.concatenate((y[j], up.y_m, low.y_m))
    normal_x, normal_y = nan, nan
    if flip.any():
        owner2 = np.concatenate((every, every))
        dx, dy = fx[k:] - x[owner2], fy[k:] - y[owner2]
        d = np.hypot(dx, dy)
        with np.errstate(all="ignore"):
            normal_x = np.concatenate((nan[:k], np.where(flip, dx / d, np.nan)))
            normal_y = np.concatenate((nan[:k], np.where(flip, dy / d, np.nan)))
    # Borders not sensed (or of a UAV that has not entered) are NaN rows: the filter drops them.
    extra = _corner_rows(valley, x, y, r_s, inside)
    obstacles = safety.Obstacles(
        np.concatenate((neighbours.uav_owner, every, every)),
        np.where(np.concatenate((np.ones(k, dtype=bool), seen)), fx, np.nan),
        fy,
        normal_x,
        normal_y,
        np.concatenate((vx[j], zeros)),
        np.concatenate((vy[j], zeros)),
        np.concatenate((own_m[j], zeros)),
        np.concatenate((np.full(k, 2.0 * params.safety_radius_m), np.full(2 * n, params.safety_radius_m))),
        np.concatenate((np.zeros(k, dtype=np.int8), np.full(2 * n, safety.BORDER, dtype=np.int8))),
    )
    if extra is not None:
        obstacles = _joined(obstacles, extra, params.safety_radius_m)
    return safety.filter_command(
        x_m=x,
        y_m=y,
        command=command,
        heading_before_rad=state.heading_rad,
        speed_before_m_s=state.speed_m_s,
        frame_rad=frame_rad,
        own_margin=own_m,
        obstacles=obstacles,
        params=params,
        active=active,
        vel_x_m_s=flown[0],
        vel_y_m_s=flown[1],
    ), inside


def _corner_rows(
    valley: Valley, x: FloatArray, y: FloatArray, r_s: float, inside: BoolArray
) -> tuple[IntArray, FloatArray, FloatArray] | None:
    """Sampled borders have corners, where the nearest point of a border is one wall of two: every segment's
    nearest point within R_s (what a ring of range sensors sees there), for the UAVs inside."""
    rows = [b.near_points(x, y, r_s) for b in (valley.upper, valley.lower) if isinstance(b, PolylineBorder)]
    if not rows:
        return None
    owner = np.concatenate([r[0] for r in rows])
    keep = inside[owner]
    return owner[keep], np.concatenate([r[1] for r in rows])[keep], np.concatenate([r[2] for r in rows])[keep]


def _joined(ob: safety.Obstacles, extra: tuple[IntArray, FloatArray, FloatArray], r_p: float) -> safety.Obstacles:
    owner, bx, by = extra
    m = owner.size
    nan, zero = np.full(m, np.nan), np.zeros(m)
    return safety.Obstacles(
        np.concatenate((ob.owner, owner)),
        np.concatenate((ob.x_m, bx)),
        np.concatenate((ob.y_m, by)),
        np.concatenate((ob.normal_x, nan)),
        np.concatenate((ob.normal_y, nan)),
        np.concatenate((ob.vel_x_m_s, zero)),
        np.concatenate((ob.vel_y_m_s, zero)),
        np.concatenate((ob.margin_m, zero)),
        np.concatenate((ob.base_m, np.full(m, r_p))),
        np.concatenate((ob.kind, np.full(m, safety.BORDER, dtype=np.int8))),
    )


def _sense_borders(
    x: FloatArray, y: FloatArray, planners: Sequence[PlannerState], mission: Mission
) -> planned.BorderView:
    """Ideal barrier sensors: real borders within R_s (the ones an extreme UAV follows without limit if the
    mission says so), each given to the UAV that follows it as the plan says (a controller has to tell
    them apart by where they lie); virtual borders are known, not sensed: no limit. UAVs that hold equal
    copies of the virtual borders share one query."""
    n = x.size
    role = law.roles(n)
    r_s = mission.sensing_radius_m
    unlimited = mission.extreme_border_range is BorderRange.UNLIMITED
    valley = mission.valley
    real = dict(
        zip(
            (id(valley.upper), id(valley.lower)),
            nearest_each((valley.upper, valley.lower), x, y, math.inf),
            strict=True,
        )
    )
    groups: dict[object, list[int]] = {}
    for i, ps in enumerate(planners):
        groups.setdefault(None if ps.virtual is None else ps.virtual.key, []).append(i)
    slot = {name: (np.full(n, np.nan), np.full(n, np.nan), np.full(n, np.inf)) for name in ("upper", "lower")}
    owners: list[IntArray] = []
    seen_x: list[FloatArray] = []
    seen_y: list[FloatArray] = []
    for members in groups.values():
        idx = np.asarray(members, dtype=np.intp)
        sd = plan.sides(planners[members[0]], mission.plan, valley)
        for name, reals, virtuals, follower_role in (
            ("upper", sd.upper_real, sd.upper_virtual, Role.UPPER),
            ("lower", sd.lower_real, sd.lower_virtual, Role.LOWER),
        ):
            reach_real = np.where((role[idx] == follower_role) & unlimited, math.inf, r_s)
            sx, sy, sd_best = slot[name]
            for border, is_real in [(b, True) for b in reals] + [(b, False) for b in virtuals]:
                if is_real:
                    near = real[id(border)]
                    nx, ny, nd = near.x_m[idx], near.y_m[idx], near.distance_m[idx]
                    reach = reach_real
                else:
                    near = border.nearest(x[idx], y[idx], math.inf)
                    nx, ny, nd = near.x_m, near.y_m, near.distance_m
                    reach = np.full(idx.size, math.inf)
                closer = (nd <= reach) & (nd < sd_best[idx])
                sx[idx] = np.where(closer, nx, sx[idx])
                sy[idx] = np.where(closer, ny, sy[idx])
                sd_best[idx] = np.where(closer, nd, sd_best[idx])
                seen = nd <= r_s
                owners.append(idx[seen])
                seen_x.append(nx[seen])
                seen_y.append(ny[seen])
    empty = np.zeros(0)
    # f_n within the barrier sensor's range, from the search already made.
    low = real[id(valley.lower)]
    fn = low.distance_m <= r_s
    return planned.BorderView(
        slot["upper"][0],
        slot["upper"][1],
        slot["lower"][0],
        slot["lower"][1],
        np.where(fn, low.x_m, np.nan),
        np.where(fn, low.y_m, np.nan),
        np.concatenate(owners) if owners else np.zeros(0, dtype=np.intp),
        np.concatenate(seen_x) if seen_x else empty,
        np.concatenate(seen_y) if seen_y else empty,
    )


def _planned_transition(
    state: SwarmState, seen: SwarmState, truth: Believed | None, planning: Planning, mission: Mission
) -> SwarmState:
    """One control period with the mission's plan (:mod:`swarm.core.plan`), for every UAV what a controller
    does for its own: take in the peers' beacons of the last period, sense the borders it follows and
    avoids, decide (law start, main heading, border sample), fly the law in its heading frame, and let
    the border guard check the command. All but the sensing is :func:`swarm.node.planned.period`, which every
    controller process calls for its own UAV."""
    p = mission.plan
    n = state.x_m.size
    x, y = seen.x_m, seen.y_m
    k = planning.step
    planners = [
        plan.receive(ps, p, [b for b in planning.outbox if b.sender != i + 1], k)
        for i, ps in enumerate(planning.planners)
    ]
    view = (
        _sense_borders(x, y, planners, mission)
        if truth is None
        else _placed(_sense_borders(truth.x_m, truth.y_m, planners, mission), truth)
    )
    neighbours = ideal_neighbours(x, y, mission)
    planners, outbox, command, guarded = planned.period(
        planners,
        mission,
        step=k,
        uav=range(1, n + 1),
        x_m=x,
        y_m=y,
        heading_rad=state.heading_rad,
        speed_m_s=state.speed_m_s,
        view=view,
        neighbours=neighbours,
    )
    frame = np.array([ps.frame_rad for ps in planners])
    on = np.array([ps.law_on for ps in planners])
    command, filtered, entered, residual = _filtered(
        state, seen, command, frame, mission, active=on, neighbours=neighbours
    )
    nx, ny, physics = _fly(state, seen, command, residual, mission)
    return SwarmState(
        nx,
        ny,
        command.heading_rad,
        command.speed_m_s,
        Planning(tuple(planners), tuple(outbox), guarded, k + 1),
        filtered,
        physics,
        entered,
    )


def _placed(view: planned.BorderView, truth: Believed) -> planned.BorderView:
    """What the barrier sensor measured from the true positions, placed by the believed ones."""
    ex, ey = truth.error_x_m, truth.error_y_m
    o = view.seen_owner
    return planned.BorderView(
        view.upper_x_m + ex,
        view.upper_y_m + ey,
        view.lower_x_m + ex,
        view.lower_y_m + ey,
        view.fn_x_m + ex,
        view.fn_y_m + ey,
        o,
        view.seen_x_m + ex[o],
        view.seen_y_m + ey[o],
    )


def _baseline_transition(state: SwarmState, mission: Mission) -> SwarmState:
    """The fixed-formation comparison: straight on along the main heading, each UAV in its lane."""
    assert mission.baseline is not None
    cmd = baseline.command(state.x_m.size, mission.plan.heading.initial_rad, mission.baseline.speed_m_s)
    x, y = dynamics.advance(state.x_m, state.y_m, cmd.heading_rad, cmd.speed_m_s, mission.period_s)
    return SwarmState(x, y, cmd.heading_rad, cmd.speed_m_s)


@dataclass(frozen=True)
class PlanLog:
    """Per step and UAV: the main heading the law ran in, the epoch, whether the law was on and
    whether the guard acted; and the virtual borders UAV 1 knew at the end."""

    frame_rad: FloatArray
    agreed_rad: FloatArray
    epoch: npt.NDArray[np.int64]
    law_on: BoolArray
    guarded: BoolArray
    virtual_borders: tuple[PolylineBorder, ...]

    @property
    def law_start_step(self) -> int | None:
        """The first step k whose command (flown from the state of step k to that of k + 1) came from the
        law for any UAV. Rows of the log are states: the planner's state in row k + 1 is the one decided
        at step k."""
        on = np.flatnonzero(self.law_on.any(axis=1))
        return max(0, int(on[0]) - 1) if on.size else None


@dataclass(frozen=True)
class SimRun:
    trajectory: Trajectory
    ended: str  # "completed", or why not
    wall_time_s: float  # the simulation loop alone
    plan_log: PlanLog | None = None  # missions with a plan
    safety: dict[int, safety.Tally] | None = None  # per UAV (1-based), when the filter ran


def run(
    mission: Mission,
    steps: int | None = None,
    on_step: Callable[[int, SwarmState], None] | None = None,
    clock: Callable[[], float] = time.perf_counter,
) -> SimRun:
    """Fly the mission for ``steps`` periods (default: its duration). Ctrl-C ends the run early and
    keeps what was flown; so does a state that stops being finite."""
    total = mission.steps if steps is None else steps
    state = initial_state(mission)
    n = state.x_m.size
    hist = np.empty((4, total + 1, n))
    hist[:, 0] = state.x_m, state.y_m, state.heading_rad, state.speed_m_s
    planned = state.planning is not None
    phist = np.zeros((5, total + 1 if planned else 0, n))
    if state.planning is not None:
        phist[:, 0] = _plan_row(state.planning)
    done = 0
    ended = "completed"
    # The safety filter's tally per UAV: periods, interventions, largest correction, infeasible, below v_min.
    acted = np.zeros((5, n))
    start = clock()
    try:
        for k in range(total):
            state = transition(state, mission)
            f = state.filtered
            if f is not None:
                acted[0] += 1
                acted[1] += f.corrected
                np.maximum(acted[2], f.correction_m_s, out=acted[2])
                acted[3] += f.infeasible
                acted[4] += f.command.speed_m_s < mission.law.speed_min_m_s
            hist[:, k + 1] = state.x_m, state.y_m, state.heading_rad, state.speed_m_s
            if state.planning is not None:
                phist[:, k + 1] = _plan_row(state.planning)
            done = k + 1
            if not np.isfinite(hist[:2, k + 1]).all():  # the positions just kept
                ended = f"diverged: non-finite position at step {done}"
                break
            if on_step is not None:
                on_step(done, state)
    except KeyboardInterrupt:
        ended = f"interrupted at step {done}"
    wall = clock() - start
    kept = hist[:, : done + 1]
    t: FloatArray = np.arange(done + 1, dtype=np.float64) * mission.period_s
    log = None
    if state.planning is not None:
        pk = phist[:, : done + 1]
        walls = plan.virtual_walls(state.planning.planners[0], mission.plan)
        log = PlanLog(pk[0], pk[4], pk[1].astype(np.int64), pk[2] > 0.5, pk[3] > 0.5, walls)
    tallies = None
    if mission.safety.filter and mission.baseline is None:
        tallies = {
            i + 1: safety.Tally(
                int(acted[0, i]), int(acted[1, i]), float(acted[2, i]), int(acted[3, i]), int(acted[4, i])
            )
            for i in range(n)
        }
    return SimRun(Trajectory(t, kept[0], kept[1], kept[2], kept[3]), ended, wall, log, tallies)


def _plan_row(planning: Planning) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    ps = planning.planners
    return (
        np.array([p.frame_rad for p in ps]),
        np.array([p.heading.agreed.epoch for p in ps], dtype=float),
        np.array([p.law_on for p in ps], dtype=float),
        planning.guarded.astype(float),
        np.array([p.heading.agreed.heading_rad for p in ps]),
    )


@dataclass(frozen=True)
class HeadingChange:
    """A new main heading: the first step any UAV was in its epoch, and the swarm's centre then."""

    epoch: int
    step: int
    t_s: float
    heading_rad: float
    x_m: float
    y_m: float
    proposer_uav: int

    def as_dict(self) -> dict[str, object]:
        return {
            "epoch": self.epoch,
            "step": self.step,
            "t_s": self.t_s,
            "heading_deg": math.degrees(self.heading_rad),
            "x_m": self.x_m,
            "y_m": self.y_m,
            "proposer_uav": self.proposer_uav,
        }


def heading_changes(run: SimRun) -> list[HeadingChange]:
    """Every main-heading change of a planned run."""
    log, traj = run.plan_log, run.trajectory
    if log is None:
        return []
    out = []
    top = int(log.epoch.max()) if log.epoch.size else 0
    for e in range(1, top + 1):
        hits = np.argwhere(log.epoch >= e)
        if not hits.size:
            continue
        k, i = (int(v) for v in hits[0])
        out.append(
            HeadingChange(
                e,
                k,
                float(traj.t_s[k]),
                float(log.agreed_rad[k, i]),
                float(np.mean(traj.x_m[k])),
                float(np.mean(traj.y_m[k])),
                i + 1,
            )
        )
    return out


def surroundings_m(traj: Trajectory, mission: Mission) -> tuple[float, float, float, float]:
    """(x_lo, x_hi, y_lo, y_hi): the flight's extent and two sensing radii round it, where plan.json cuts
    the "straight on without end" parts of virtual borders."""
    margin = 2.0 * mission.sensing_radius_m
    return (
        float(traj.x_m.min()) - margin,
        float(traj.x_m.max()) + margin,
        float(traj.y_m.min()) - margin,
        float(traj.y_m.max()) + margin,
    )


def plan_summary(run: SimRun, extent_m: tuple[float, float, float, float] | None = None) -> dict[str, object]:
    """What a planned run did beyond the law, for ``result.json`` and ``plan.json``: the main-heading
    changes, when the law started, how often the border guard stepped in, and the virtual borders UAV 1
    knew at the end (as point lists; their "straight on without end" parts cut to ``extent_m`` =
    (x_lo, x_hi, y_lo, y_hi))."""
    log = run.plan_log
    if log is None:
        return {}
    walls = []
    for w in log.virtual_borders:
        pts = np.asarray(w.points, dtype=float)
        if pts.size and extent_m is not None:
            pts = clip_polyline(pts, extent_m)
        walls.append(pts.tolist())
    return {
        "main_heading_changes": [c.as_dict() for c in heading_changes(run)],
        "law_start_step": log.law_start_step,
        "guard_corrections": int(log.guarded.sum()),
        "virtual_borders": walls,
    }


def clip_polyline(pts: FloatArray, extent_m: tuple[float, float, float, float]) -> FloatArray:
    """The polyline with its first and last segments shortened to end within the extent."""
    x_lo, x_hi, y_lo, y_hi = extent_m
    out = pts.copy()
    for end, inner in ((0, 1), (-1, -2)):
        if out.shape[0] < 2:
            break
        p, q = out[end], out[inner]
        if x_lo <= p[0] <= x_hi and y_lo <= p[1] <= y_hi:
            continue
        # Walk from the inner point towards the far one until the extent's edge.
        d = p - q
        ts = [1.0]
        for axis, lo, hi in ((0, x_lo, x_hi), (1, y_lo, y_hi)):
            if d[axis] > 0:
                ts.append((hi - q[axis]) / d[axis])
            elif d[axis] < 0:
                ts.append((lo - q[axis]) / d[axis])
        t = max(0.0, min(ts))
        out[end] = q + t * d
    return out


def outcome(flight: SimRun, mission: Mission, mission_file: str) -> tuple[dict[str, Any], dict[str, Any]]:
    """A flight's result.json and plan.json (empty without a plan): one function for `swarm sim` and every run of
    `swarm sweep`, so that a study's run and the same mission flown alone give the same figures."""
    res: dict[str, Any] = {"engine": "sim", "ended": flight.ended, "wall_time_s": flight.wall_time_s}
    start = flight.plan_log.law_start_step if flight.plan_log is not None else None
    res |= metrics.evaluate(
        flight.trajectory,
        mission.task,
        law_start_step=start if mission.plan.law_start is not LawStart.AT_ONCE else None,
    )
    res["mission_file"] = mission_file
    if flight.safety is not None:
        res["safety"] = safety.summary(flight.safety, True)
    # plan.json: what the plan did (main-heading changes, law start, guard, virtual borders).
    plan_info: dict[str, Any] = dict(plan_summary(flight, surroundings_m(flight.trajectory, mission)))
    if plan_info:
        res["main_heading_changes"] = len(plan_info["main_heading_changes"])
        res["guard_corrections"] = plan_info["guard_corrections"]
    return res, plan_info

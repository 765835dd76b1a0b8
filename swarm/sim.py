"""The in-process engine: the same law, ideal sensors, no processes; fast and deterministic.

Shaped like a functional environment: ``transition(state, world) -> state`` is pure, the loop in
:func:`run` only repeats it and keeps the history. Ideal sensors: every UAV senses the exact nearest
point of each border and the exact position of every UAV within R_s (its own border without a range
limit when the mission asks for it), and hears its chain neighbours without loss or delay.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from autopilot_stub import dynamics
from swarm import law
from swarm.geometry import pairs_within
from swarm.law import Command, Observation, Role
from swarm.metrics import Trajectory
from swarm.mission import BorderRange, Mission

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class SwarmState:
    """Ground truth of every UAV at one step; heading and speed are the last command."""

    x_m: FloatArray
    y_m: FloatArray
    heading_rad: FloatArray
    speed_m_s: FloatArray


def initial_state(mission: Mission) -> SwarmState:
    u = mission.uavs
    return SwarmState(
        x_m=np.array([s.x_m for s in u], dtype=float),
        y_m=np.array([s.y_m for s in u], dtype=float),
        heading_rad=np.array([s.heading_rad for s in u], dtype=float),
        speed_m_s=np.array([s.speed_m_s for s in u], dtype=float),
    )


def observe(state: SwarmState, mission: Mission) -> Observation:
    """What ideal sensors and a lossless network tell every UAV."""
    n = state.x_m.size
    x, y = state.x_m, state.y_m
    role = law.roles(n)
    r_s = mission.sensing_radius_m
    unlimited = mission.extreme_border_range is BorderRange.UNLIMITED
    borders = {}
    for name, border, own in (
        ("upper", mission.valley.upper, Role.UPPER),
        ("lower", mission.valley.lower, Role.LOWER),
    ):
        near = border.nearest(x, y, math.inf if unlimited else r_s)
        if unlimited:
            # Only the extreme UAV that follows this border sees it beyond R_s.
            far = (near.distance_m > r_s) & (role != own)
            near_x = np.where(far, np.nan, near.x_m)
            near_y = np.where(far, np.nan, near.y_m)
        else:
            near_x, near_y = near.x_m, near.y_m
        borders[name] = (near_x, near_y)
    pairs = pairs_within(x, y, r_s)
    nan = np.full(n, np.nan)
    prev_x, prev_y, next_x, next_y = nan.copy(), nan.copy(), nan.copy(), nan.copy()
    if n > 2:
        prev_x[1:-1], prev_y[1:-1] = x[:-2], y[:-2]
        next_x[1:-1], next_y[1:-1] = x[2:], y[2:]
    partner = nan.copy()
    if n >= 2 and math.hypot(x[0] - x[-1], y[0] - y[-1]) <= mission.sync_range_m:
        partner[0], partner[-1] = x[-1], x[0]
    return law.observe(
        x_m=x,
        y_m=y,
        heading_rad=state.heading_rad,
        speed_m_s=state.speed_m_s,
        role=role,
        upper_x_m=borders["upper"][0],
        upper_y_m=borders["upper"][1],
        lower_x_m=borders["lower"][0],
        lower_y_m=borders["lower"][1],
        prev_x_m=prev_x,
        prev_y_m=prev_y,
        next_x_m=next_x,
        next_y_m=next_y,
        partner_x_m=partner,
        uav_owner=pairs.i,
        uav_x_m=x[pairs.j],
        uav_y_m=y[pairs.j],
    )


def transition(state: SwarmState, mission: Mission) -> SwarmState:
    """One control period: sense, run the law, fly model (3)."""
    command = law.step(observe(state, mission), mission.law)
    fly = law.flown(Command(state.heading_rad, state.speed_m_s), command, mission.law)
    x, y = dynamics.advance(state.x_m, state.y_m, fly.heading_rad, fly.speed_m_s, mission.period_s)
    return SwarmState(x, y, command.heading_rad, command.speed_m_s)


@dataclass(frozen=True)
class SimRun:
    trajectory: Trajectory
    ended: str  # "completed", or why not
    wall_time_s: float  # the simulation loop alone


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
    done = 0
    ended = "completed"
    start = clock()
    try:
        for k in range(total):
            state = transition(state, mission)
            hist[:, k + 1] = state.x_m, state.y_m, state.heading_rad, state.speed_m_s
            done = k + 1
            if not (np.all(np.isfinite(state.x_m)) and np.all(np.isfinite(state.y_m))):
                ended = f"diverged: non-finite position at step {done}"
                break
            if on_step is not None:
                on_step(done, state)
    except KeyboardInterrupt:
        ended = f"interrupted at step {done}"
    wall = clock() - start
    kept = hist[:, : done + 1]
    t: FloatArray = np.arange(done + 1, dtype=np.float64) * mission.period_s
    return SimRun(Trajectory(t, kept[0], kept[1], kept[2], kept[3]), ended, wall)

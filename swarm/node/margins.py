"""What a mission declares it does not know, as the safety filter's margins (swarm.core.safety), and whether its
narrowest passage leaves room for them.

The filter keeps R_p plus a margin from every border and 2 R_p plus both UAVs' margins from every neighbour. A
margin is what the UAV knows it does not know. Some of it is declared by the mission and known before flight:

- the position's uncertainty: ``safety.position_uncertainty_m``, or from the declared GPS/EKF noise
  (``faults.gps``) its 3-sigma bound along a barrier's normal: the white part as the UAV's estimate leaves it
  (swarm.core.estimate) and the bias together;
- the disturbance: ``safety.disturbance_m_s`` is a bound on a steady push (the room then settles d / gamma
  short, so the margin is d / gamma); from the declared wind (``faults.wind``): its steady part pushes a vehicle
  flying model (3) along (a copter's velocity loop holds against it: nothing), and its gusts, one draw per
  control period, shrink the room by a random walk that the barrier pulls back by gamma T a period, whose
  3-sigma bound is 3 sigma T / sqrt(1 - (1 - gamma T)^2);
- ``safety.margin_m``, a margin of the user's own.

The rest is measured in flight and not guessed here: the latency, the telemetry's and the peers' ages (the
controllers report them in result.json). Without faults, in lockstep, every term is 0.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from swarm.core import dynamics, estimate, safety
from swarm.mission.loader import Mission

SIGMA_BOUND = 3.0  # a normal error beyond 3 sigma along one direction: 0.13 % of the periods


@dataclass(frozen=True)
class Declared:
    position_m: float  # own position's uncertainty along a barrier's normal
    disturbance_m: float  # what the declared disturbance takes from the room
    extra_m: float  # safety.margin_m
    gain_per_s: float

    @property
    def own_m(self) -> float:
        """The margin beyond R_p that every UAV keeps before anything is measured."""
        return self.position_m + self.disturbance_m + self.extra_m


def declared(mission: Mission) -> Declared:
    s = mission.safety
    gain = s.gain(mission.period_s)
    if s.position_uncertainty_m is not None:
        position = s.position_uncertainty_m
    elif mission.gps is not None:
        # The white part as the UAV's estimate leaves it (swarm.core.estimate); the bias whole.
        position = SIGMA_BOUND * math.hypot(estimate.residual_sigma_m(mission.gps.sigma_m), mission.gps.bias_sigma_m)
    else:
        position = 0.0
    if s.disturbance_m_s is not None:
        disturbance = s.disturbance_m_s / gain
    elif mission.wind is not None:
        w, T = mission.wind, mission.period_s
        shrink = 1.0 - gain * T
        gusts = SIGMA_BOUND * w.sigma_m_s * T / math.sqrt(1.0 - shrink * shrink)
        steady = 0.0 if mission.vehicle is not None else math.hypot(w.mean_north_m_s, w.mean_east_m_s) / gain
        disturbance = gusts + steady
    else:
        disturbance = 0.0
    return Declared(position, disturbance, s.margin_m, gain)


def response_time_s(mission: Mission) -> float:
    """How far ahead along its velocity the law and the filter see a vehicle (s): ``safety.response_time_s``,
    0 by default. Not the velocity loop's lag: a vehicle that lags its setpoints is not where that point is,
    it trails it, and cuts inside every bend the point flies; measured on the regular
    mission with the ArduPilot-fitted loop in the engine, seeing it there gave 4 collisions (min separation
    -0.49 m) where the measured prediction error as a margin (swarm.core.safety.residual_margin_m) gave none."""
    if mission.safety.response_time_s is not None:
        return mission.safety.response_time_s
    return 0.0


@dataclass(frozen=True)
class RoomCheck:
    holds: bool | None
    detail: str


def room(mission: Mission, narrowest_m: float | None) -> RoomCheck:
    """Whether the narrowest passage (width ``narrowest_m``, None: not known) leaves a UAV room to pass at the
    declared margin: 2 (R_p + margin) across it."""
    d = declared(mission)
    need = 2.0 * (mission.safety_radius_m + d.own_m)
    terms = (
        f"margin {d.own_m:.3f} m = position {d.position_m:.3f} + disturbance {d.disturbance_m:.3f} "
        f"+ margin_m {d.extra_m:.3f} (gain {d.gain_per_s:g}/s); latency and peer ages add to it in flight "
        "(measured, in result.json)"
    )
    if not mission.safety.filter:
        return RoomCheck(None, "the safety filter is off; " + terms)
    if narrowest_m is None:
        return RoomCheck(None, "the narrowest passage is not known (the valley has no single cross-section); " + terms)
    verdict = ">=" if narrowest_m >= need else "<"
    return RoomCheck(
        narrowest_m >= need,
        f"narrowest passage {narrowest_m:.2f} m {verdict} 2 (R_p + margin) = {need:.3f} m; {terms}",
    )


def safety_params(mission: Mission) -> safety.SafetyParams:
    """The filter's parameters for the mission, the same in the engine and in every controller."""
    return safety.SafetyParams(
        safety_radius_m=mission.safety_radius_m,
        speed_max_m_s=mission.law.speed_max_m_s,
        max_turn_rad=mission.law.max_turn_rad,
        period_s=mission.period_s,
        gain_per_s=mission.safety.gain(mission.period_s),
        stopping=stopping_table(mission),
    )


def vehicle_loop(mission: Mission) -> dynamics.VelocityLoop | None:
    """The velocity loop the mission's vehicles fly: the declared one (``vehicle.velocity_loop``); for real
    vehicles (``vehicles:``) with none declared, ArduPilot Copter's as fitted (a real copter never stops at once);
    None for the stub's model (3)."""
    if mission.vehicle is not None:
        return mission.vehicle.velocity_loop
    if mission.vehicles:
        return dynamics.ARDUCOPTER
    return None


def stopping_table(mission: Mission) -> tuple[tuple[float, ...], tuple[float, ...]] | None:
    """How far the mission's vehicle goes before it stops when told to, against its speed (swarm.core.safety): from the
    declared velocity loop, flown by its own pure function; None for model (3), which stops at once."""
    loop = vehicle_loop(mission)
    if loop is None:
        return None
    try:
        return _cached_stopping(loop, mission.period_s, mission.law.speed_max_m_s)
    except TypeError:  # per-vehicle parameters (arrays) do not hash
        return _stopping(loop, mission.period_s, mission.law.speed_max_m_s)


@functools.lru_cache(maxsize=32)
def _cached_stopping(
    loop: dynamics.VelocityLoop, period_s: float, speed_max_m_s: float
) -> tuple[tuple[float, ...], tuple[float, ...]]:
    return _stopping(loop, period_s, speed_max_m_s)


def _stopping(
    loop: dynamics.VelocityLoop, period_s: float, speed_max_m_s: float
) -> tuple[tuple[float, ...], tuple[float, ...]]:
    speeds = np.linspace(0.0, speed_max_m_s, 11)[1:]
    n = speeds.size
    dt = min(0.01, period_s / 10.0)
    base = dynamics.state_of(np.zeros(n), np.zeros(n), np.zeros(n), speeds, np.full(n, 10.0))
    state = dynamics.State(
        base.x_m, base.y_m, base.heading_rad, base.speed_m_s, base.alt_m, base.climb_m_s, dynamics.copter_of(base, loop)
    )
    limits = dynamics.Limits(0.0, 100.0, math.pi, period_s)
    # Told to stop: a velocity setpoint of (almost) zero along its way, which the loop flies to a hover.
    sp = dynamics.velocity_setpoint(np.full(n, 0.011), np.zeros(n))
    calm = np.zeros(n)
    for _ in range(round(15.0 / dt)):
        state = dynamics.fly(state, sp, calm, calm, dt, limits, loop)
    return (0.0, *(float(v) for v in speeds)), (0.0, *(float(d) for d in state.x_m))

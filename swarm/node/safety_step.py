"""The safety step of one UAV: the law's command through the safety filter (swarm.core.safety), with the margins
worked out from what this step measured: the prediction's recent error, the latency, how long a command may fly
on a lossy link. Pure: the controller passes what it measured and keeps what comes back (the residual bound, the
tally, the trace line).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from swarm.core import containment, safety
from swarm.core.heading import turned_toward
from swarm.core.law import Command
from swarm.mission.loader import Mission
from swarm.node import margins
from swarm.node.view import View

# Positions reach the controller rounded: GLOBAL_POSITION_INT and ADS-B in 1e-7 degrees (1.1 cm of latitude),
# along any direction up to sqrt(2) of that. Kept by every UAV, so by both of a pair.
TELEMETRY_RESOLUTION_M = 0.016
RESIDUAL_RESOLUTION_M = 0.01  # a prediction error below this is the telemetry's rounding, not an error


@dataclass(frozen=True)
class Filtered:
    """The safety step's outcome."""

    command: Command  # what to fly
    residual_m: float  # the bound on how far off the prediction has been, this step's error taken in
    corrected: bool  # the filter (or the blind cap before it) changed the law's command
    correction_m_s: float  # by how much
    infeasible: bool  # no command keeps every margin: the safest one was flown
    trace: dict[str, Any]  # the trace line's share of it (empty unless asked for)


def filter_step(
    m: Mission,
    v: View,
    law_command: Command,
    before: Command,
    frame_rad: float,
    *,
    contained: containment.Containment,
    position_time_s: float,
    latency_s: float,
    hold_periods: float,
    lossy: bool,
    setpoint_timeout_s: float,
    expected: tuple[float, float, float, float, float] | None,
    residual_m: float,
    flown_velocity: tuple[float, float] | None,
    heading_rad: float,
    lockstep: bool,
    trace: bool = False,
) -> Filtered:
    """The law's command through the safety filter, a batch of one: every vehicle within R_s a neighbour, every
    sensed border point a barrier, the margins from what this step measured. ``before`` is the command flown
    until now; ``position_time_s`` when this step's position was measured and ``latency_s`` until the setpoint
    acts (autopilot seconds); ``hold_periods`` how many periods a command has lately had to fly; ``lossy`` whether
    the link lost telemetry lately (then any command may fly for ``setpoint_timeout_s``); ``expected`` the last
    step's predicted position, the velocity sent from it and when it acts; ``flown_velocity`` the velocity the
    telemetry says is flown (valley frame); ``heading_rad`` where the vehicle points now."""
    params = per_period = margins.safety_params(m)
    hold = hold_periods
    blind_cap_m_s = math.inf
    if lossy:
        # A link that loses telemetry loses setpoints too, unseen: the last one that got through flies on
        # until the next does, or until the autopilot's setpoint timeout brakes the vehicle. Any command may
        # be that one; each is planned to keep its share of the room for as long, and no faster than what it
        # cannot see allows (safety.blind_speed_m_s).
        timeout_s = setpoint_timeout_s
        hold = max(hold, timeout_s / m.period_s)
        blind_cap_m_s = safety.blind_speed_m_s(
            sensing_radius_m=m.sensing_radius_m, safety_radius_m=m.safety_radius_m, blind_s=timeout_s, params=params
        )
    if hold > 1.0:
        # A command may fly for hold periods before the next one acts: the same share of the room over that
        # whole time.
        params = dataclasses.replace(params, gain_per_s=params.gain_per_s / hold)
    declared = margins.declared(m)  # what the mission says it does not know (the same for every UAV)
    # What this UAV measures it does not know: how far its own prediction (the command flown for T from
    # where it saw itself) was off lately; it covers the latency's spread, lag, wind, noise. Without
    # prediction, the whole latency as well.
    acts_s = position_time_s + latency_s
    if expected is not None and acts_s > expected[4]:
        # Where the last command should have carried the UAV's predicted position by now (a step whose
        # telemetry was lost is two periods on, not one).
        ex, ey, evx, evy, then_s = expected
        gone = acts_s - then_s
        off = math.hypot(v.x_m - ex - evx * gone, v.y_m - ey - evy * gone) - RESIDUAL_RESOLUTION_M
        # Against a border sensed at both steps the same error is measured by range, free of the position's
        # noise (which own_margin_m covers apart): the clearance the prediction expected against the one
        # seen now. That is what the motion did that the prediction left out.
        by_range = [
            abs(
                (ex + evx * gone - b.line[0]) * b.line[2]
                + (ey + evy * gone - b.line[1]) * b.line[3]
                - ((v.x_m - s.line[0]) * s.line[2] + (v.y_m - s.line[1]) * s.line[3])
            )
            for s in contained.current_seen
            if (b := s.before) is not None and b.steps_ago == 0 and math.isfinite(b.line[2] + s.line[2])
        ]
        if by_range:
            off = max(by_range) - RESIDUAL_RESOLUTION_M
        residual_m = float(safety.residual_bound_m(np.array([residual_m]), np.array([max(0.0, off)]), m.period_s)[0])
    unpredicted_s = 0.0 if m.safety.prediction else latency_s
    own = safety.own_margin_m(
        position_uncertainty_m=declared.position_m,
        latency_s=unpredicted_s,
        speed_m_s=m.law.speed_max_m_s,
        gain_per_s=params.gain_per_s,
        extra_m=declared.disturbance_m
        + declared.extra_m
        + TELEMETRY_RESOLUTION_M
        # The residual is measured over the time a command really flew (a lost step's two periods), over
        # which the barrier gives back gamma T of the room: the per-period gain, not the held one.
        + float(safety.residual_margin_m(np.array(residual_m), per_period)),
    )
    # Borders are sensed by range from where the UAV is: none of its position's error is in where they are.
    border_own = max(0.0, float(own) - declared.position_m)
    near = v.near
    peers = safety.Neighbours(
        np.zeros(len(near), dtype=np.intp),
        np.array([u.x_m for u in near], dtype=float),
        np.array([u.y_m for u in near], dtype=float),
        np.array([u.vel_x_m_s for u in near], dtype=float),
        np.array([u.vel_y_m_s for u in near], dtype=float),
        safety.peer_margin_m(
            position_uncertainty_m=declared.position_m,
            # How much older what we know of it is than our own fix (a state broadcast ahead, for when its
            # setpoint acts, is not old).
            age_s=np.array([max(0.0, u.age_s) + unpredicted_s for u in near], dtype=float),
            speed_m_s=np.array([u.speed_m_s for u in near], dtype=float),
        ),
        np.array([u.cooperating for u in near], dtype=bool),
    )
    # Each border point with the inward normal that containment keeps for it (swarm/core/containment.py): seen
    # from just outside, the direction from the border to the UAV would point further out.
    lines = list(contained.barrier_lines)
    crossed = contained.crossed
    if crossed is not None and crossed not in lines:
        lines.append(crossed)  # out of sight: still the way back
    feet = [(q[0], q[1]) for q in lines]
    normals = [(q[2], q[3]) for q in lines]
    borders = safety.BorderPoints(
        np.zeros(len(feet), dtype=np.intp),
        np.array([f[0] for f in feet], dtype=float),
        np.array([f[1] for f in feet], dtype=float),
        np.array([q[0] for q in normals], dtype=float),
        np.array([q[1] for q in normals], dtype=float),
    )
    # The velocity flown now, as measured (a vehicle that cannot stop at once keeps its stopping point clear):
    # of this position's time, not a LOCAL_POSITION_NED that a lost frame left behind.
    measured = flown_velocity
    flown = None if measured is None else (np.array([measured[0]]), np.array([measured[1]]))
    command, heading_before = law_command, np.asarray(before.heading_rad, dtype=float)
    if not lockstep and margins.vehicle_loop(m) is None:
        # Model (3) turns at a limited rate from where it points, not from the command before: with a latency
        # it still points short of that when this command acts, and flies this one turned from there. A
        # hover (no velocity, no direction) turns it not at all. The filter judges (and sends) the command as
        # it will be flown.
        share = min(1.0, latency_s / m.period_s) if float(before.speed_m_s[0]) > 0.0 else 0.0
        h_act = turned_toward(heading_rad, float(heading_before[0]), m.law.max_turn_rad * share)
        h_new = turned_toward(h_act, float(law_command.heading_rad[0]), m.law.max_turn_rad)
        command = Command(np.array([h_new]), np.asarray(law_command.speed_m_s, dtype=float))
        heading_before = np.array([h_act])
    capped_m_s = max(0.0, float(command.speed_m_s[0]) - blind_cap_m_s)
    if capped_m_s > 0.0:
        command = Command(np.asarray(command.heading_rad, dtype=float), np.array([blind_cap_m_s]))
    out = safety.filter_command(
        x_m=np.array([v.x_m]),
        y_m=np.array([v.y_m]),
        command=command,
        heading_before_rad=heading_before,
        speed_before_m_s=np.asarray(before.speed_m_s, dtype=float),
        frame_rad=np.array([frame_rad]),
        own_margin=np.atleast_1d(own),
        neighbours=peers,
        borders=borders,
        params=params,
        vel_x_m_s=None if flown is None else flown[0],
        vel_y_m_s=None if flown is None else flown[1],
        border_margin=np.array([border_own]),
    )
    # The filter's change, or the blind cap's before it (the turn is the autopilot's, flown either way).
    correction_m_s = max(float(out.correction_m_s[0]), capped_m_s)
    corrected = bool(out.corrected[0]) or capped_m_s > 0.0
    traced: dict[str, Any] = {}
    if trace:
        traced = dict(
            own_margin_m=round(float(own), 4),
            border_margin_m=round(border_own, 4),
            residual_m=round(residual_m, 4),
            hold_periods=round(hold, 3),
            law=[round(float(law_command.heading_rad[0]), 4), round(float(law_command.speed_m_s[0]), 4)],
            flown_vel=None if flown is None else [round(float(flown[0][0]), 3), round(float(flown[1][0]), 3)],
            borders=[[round(q, 3) for q in line] for line in lines],
            outside=contained.outside,
            near=[[round(u.x_m, 3), round(u.y_m, 3), round(u.age_s, 3), u.cooperating] for u in near],
            infeasible=bool(out.infeasible[0]),
        )
    return Filtered(out.command, residual_m, corrected, correction_m_s, bool(out.infeasible[0]), traced)

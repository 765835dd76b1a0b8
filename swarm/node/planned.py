"""One control period of a mission with a plan (main-heading changes, virtual borders, a law start rule,
the border guard), for a batch of UAVs: the in-process engine passes every UAV at once, a controller
process its own UAV alone. Both call :func:`period`, so the two engines fly the same plan.

What differs between them is only what goes in: the engine's ideal sensors and lossless network, or a
controller's barrier-sensor ring, traffic reports and peer messages. :func:`border_view` turns sensed
points of the real borders (already split into the left and the right of the main heading) and the
virtual borders a UAV knows into the :class:`BorderView` the law needs. Pure functions.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from swarm.core import guard, heading, law, plan, sensing
from swarm.core.geometry import PolylineBorder
from swarm.core.law import Command, Role
from swarm.core.plan import Beacon, PlannerState
from swarm.mission.loader import Mission

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.intp]


@dataclass(frozen=True)
class BorderView:
    """What the barrier sensors and the known virtual borders show each UAV of the batch, valley frame:
    the nearest point of the borders UAV 1 follows (``upper``) and of those UAV n follows (``lower``), NaN
    where none is within reach; ``fn`` the nearest point of the valley's lower border f_n within the
    barrier sensor's range (UAV n samples it and starts the line sweep on it); every border point within
    R_s as (owner, x, y) rows, for the border guard."""

    upper_x_m: FloatArray
    upper_y_m: FloatArray
    lower_x_m: FloatArray
    lower_y_m: FloatArray
    fn_x_m: FloatArray
    fn_y_m: FloatArray
    seen_owner: IntArray
    seen_x_m: FloatArray
    seen_y_m: FloatArray


def _point(px: FloatArray, py: FloatArray, i: int) -> tuple[float, float] | None:
    return (float(px[i]), float(py[i])) if math.isfinite(px[i]) and math.isfinite(py[i]) else None


AHEAD_SINE = math.sin(math.radians(30.0))  # a border point within 30 degrees of straight ahead or behind


def border_view(
    mission: Mission,
    planner: PlannerState,
    *,
    uav: int,
    x_m: float,
    y_m: float,
    sensed: Sequence[tuple[float, float]],
) -> BorderView:
    """One UAV's :class:`BorderView` from its barrier sensor: ``sensed`` are the feet of the normals to
    the real borders it senses within R_s (:func:`swarm.core.sensing.border_points`), not told apart. A real
    border on the left of the main heading is the one UAV 1 follows if UAV 1's side has a real border at
    all (the valley's upper border in a plain valley), else the far border of the last lane, which UAV n
    follows; a real border on the right is UAV n's. A border straight ahead or behind (an end wall, the
    corner a lane ends in) is on no side: an extreme UAV takes it as its own, as the border it follows
    turns into it, and a middle UAV by the sign of its side. Virtual borders are known, not sensed: no
    range limit."""
    p = mission.plan
    sd = plan.sides(planner, p, mission.valley)
    role = Role(int(law.roles(mission.n)[uav - 1]))
    r_s = mission.sensing_radius_m
    frame = planner.frame_rad
    best: dict[str, tuple[float, float, float] | None] = {"upper": None, "lower": None}
    seen: list[tuple[float, float]] = []

    def offer(slot: str, pt: tuple[float, float] | None) -> None:
        if pt is None:
            return
        d = math.hypot(pt[0] - x_m, pt[1] - y_m)
        now = best[slot]
        if now is None or d < now[0]:
            best[slot] = (d, pt[0], pt[1])
        if d <= r_s:
            seen.append(pt)

    left_slot = "upper" if sd.upper_real else "lower"
    fn: tuple[float, float] | None = None
    for q in sensed:
        side = sensing.side_of(x_m, y_m, q, frame)
        if abs(side) < AHEAD_SINE and role is Role.UPPER and sd.upper_real:
            slot = "upper"
        elif abs(side) < AHEAD_SINE and role is Role.LOWER:
            slot = "lower"
        else:
            slot = left_slot if side > 0.0 else "lower"
        if side <= 0.0 and fn is None:
            fn = q
        offer(slot, q)
    for slot, walls in (("upper", sd.upper_virtual), ("lower", sd.lower_virtual)):
        for wall in walls:
            near = wall.nearest(np.array([x_m]), np.array([y_m]), math.inf)
            offer(slot, _point(near.x_m, near.y_m, 0))
    nan = (math.nan, math.nan, math.nan)
    up, low = best["upper"] or nan, best["lower"] or nan
    fn_xy = fn or (math.nan, math.nan)
    return BorderView(
        np.array([up[1]]),
        np.array([up[2]]),
        np.array([low[1]]),
        np.array([low[2]]),
        np.array([fn_xy[0]]),
        np.array([fn_xy[1]]),
        np.zeros(len(seen), dtype=np.intp),
        np.array([s[0] for s in seen], dtype=float),
        np.array([s[1] for s in seen], dtype=float),
    )


def known_walls(planner: PlannerState, mission: Mission) -> tuple[PolylineBorder, ...]:
    """The virtual borders a UAV knows now (for recording and figures)."""
    return plan.virtual_walls(planner, mission.plan)


@dataclass(frozen=True)
class Neighbours:
    """What each UAV of the batch knows of the others, valley frame (NaN: not known): its chain
    neighbours, the other extreme UAV (x-synchronisation of eq. (14); its y turns its x into the heading
    frame), and every UAV it senses as (owner, x, y) rows."""

    prev_x_m: FloatArray
    prev_y_m: FloatArray
    next_x_m: FloatArray
    next_y_m: FloatArray
    partner_x_m: FloatArray
    partner_y_m: FloatArray
    uav_owner: IntArray
    uav_x_m: FloatArray
    uav_y_m: FloatArray
    uav_j: IntArray | None = None  # the sensed UAV's index, where the caller knows it (the engine)


def period(
    planners: Sequence[PlannerState],
    mission: Mission,
    *,
    step: int,
    uav: Sequence[int],
    x_m: FloatArray,
    y_m: FloatArray,
    heading_rad: FloatArray,
    speed_m_s: FloatArray,
    view: BorderView,
    neighbours: Neighbours,
) -> tuple[list[PlannerState], list[Beacon], Command, BoolArray]:
    """The planned period after each UAV has taken in its peers' beacons (:func:`swarm.core.plan.receive`)
    and sensed (``view``): each decides (law start, main heading, border sample), flies the law in the
    frame of its main heading, and lets the border guard check the command. ``heading_rad`` /
    ``speed_m_s`` are each UAV's last command. Returns the new planner states, the beacons to send,
    the command to fly and which UAVs the guard corrected."""
    p = mission.plan
    n = len(uav)
    role = law.roles(mission.n)[np.asarray(uav, dtype=np.intp) - 1]
    out_planners: list[PlannerState] = []
    beacons: list[Beacon] = []
    for i in range(n):
        r = Role(int(role[i]))
        own = None
        if r is Role.UPPER:
            own = _point(view.upper_x_m, view.upper_y_m, i)
        elif r is Role.LOWER:
            own = _point(view.lower_x_m, view.lower_y_m, i)
        ps, beacon = plan.decide(
            planners[i],
            p,
            uav=int(uav[i]),
            role=r,
            step=step,
            x_m=float(x_m[i]),
            y_m=float(y_m[i]),
            own_border=own,
            lower_border=_point(view.fn_x_m, view.fn_y_m, i),
        )
        out_planners.append(ps)
        beacons.append(beacon)
    psi = np.array([ps.frame_rad for ps in out_planners])
    on = np.array([ps.law_on for ps in out_planners])
    nb = neighbours
    obs = heading.observe_in_frame(
        psi_rad=psi,
        x_m=x_m,
        y_m=y_m,
        heading_rad=heading_rad,
        speed_m_s=speed_m_s,
        role=role,
        upper_x_m=view.upper_x_m,
        upper_y_m=view.upper_y_m,
        lower_x_m=view.lower_x_m,
        lower_y_m=view.lower_y_m,
        prev_x_m=nb.prev_x_m,
        prev_y_m=nb.prev_y_m,
        next_x_m=nb.next_x_m,
        next_y_m=nb.next_y_m,
        partner_x_m=nb.partner_x_m,
        partner_y_m=nb.partner_y_m,
        partner_lag_m=np.array([plan.lag_m(ps, p, Role(int(r))) for ps, r in zip(out_planners, role, strict=True)]),
        uav_owner=nb.uav_owner,
        uav_x_m=nb.uav_x_m,
        uav_y_m=nb.uav_y_m,
    )
    command = heading.command_from_frame(law.step(obs, mission.law), psi)
    # Until the law is on, a UAV flies straight on at its initial speed.
    command = Command(np.where(on, command.heading_rad, heading_rad), np.where(on, command.speed_m_s, speed_m_s))
    guarded = np.zeros(n, dtype=bool)
    if p.border_guard_m is not None:
        command, guarded = guard.guard(
            x_m=x_m,
            y_m=y_m,
            heading_rad=heading_rad,
            frame_rad=psi,
            command=command,
            owner=view.seen_owner,
            border_x_m=view.seen_x_m,
            border_y_m=view.seen_y_m,
            params=guard.GuardParams(
                p.border_guard_m, mission.law.max_turn_rad, mission.law.speed_min_m_s, mission.period_s
            ),
            active=on,
        )
    return out_planners, beacons, command, guarded

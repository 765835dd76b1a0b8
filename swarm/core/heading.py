"""The swarm's main heading: the frame the law runs in, and how the UAVs agree to change it.

The law (:mod:`swarm.core.law`) steers in a frame whose +x axis is the swarm's *main heading*: headings are
clamped to within 90 degrees of it and the extreme UAVs' speed keeps a fixed progress v0x along it. In a
straight valley that is the valley frame. A U-shaped valley turns by 180 degrees, so the swarm changes
its main heading as the valley turns (Shi & Qin 2016, special case 1) and the law runs in a rotated frame.

**Heading frame.** The heading frame of main heading psi is the valley frame turned by psi about its
origin: x' along psi, y' 90 degrees to its left. This module owns that conversion:
:func:`to_frame` / :func:`from_frame` for points, :func:`observe_in_frame` for a whole law observation
and :func:`command_from_frame` for the law's command. Distances and bearings relative to a UAV's heading
do not change under a rotation, so the law sees exactly what it would see in a valley that runs along
psi.

**Agreement.** Main headings come in epochs: epoch 0 is the mission's initial main heading, and each
change is epoch + 1. Every UAV holds a :class:`HeadingState` and broadcasts the :class:`HeadingEpoch`
it is in with every peer message; on hearing a better one (a higher epoch, or the same epoch proposed
by a lower UAV number) it adopts it. That is max-consensus by flooding: one decision spreads through
the swarm in as many periods as the network has hops, and two UAVs that propose in the same period end
up with the same heading. A UAV proposes epoch + 1 itself

- **schedule** mode: when it crosses the next marked position of the mission's schedule (the line
  through the mark perpendicular to the main heading in force), as in the paper's Figure 8;
- **auto** mode: when the border it follows (UAVs 1 and n only) has run at more than
  ``turn_threshold_rad`` to the main heading for ``confirm_steps`` periods in a row: the valley has
  turned. The valley's direction is read off the border's nearest point, as the law's own tangent term
  (theta_if - s(i) pi/2) does: the border lies 90 degrees to the left of UAV 1's way and to the right of
  UAV n's. The proposed heading is that direction, at most ``max_change_rad`` away from the current one.

**Slew.** The frame a UAV flies in turns towards its agreed heading by at most ``slew_rad`` per period.
The law keeps every heading within 90 degrees of the frame and turns by at most dtheta_max per period,
so as long as the slew is at most dtheta_max no UAV ever turns by more than dtheta_max in one period
(a sudden 90 degree change would clamp some headings by up to 90 degrees at once).

Pure functions and frozen states, time (the step) passed in: the in-process engine runs them for every
UAV, a controller process for its own.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import StrEnum

import numpy as np
import numpy.typing as npt

from swarm.core import dynamics, law
from swarm.core.geometry import wrap
from swarm.core.law import Command, Observation, Role

FloatArray = npt.NDArray[np.float64]


def wrap_angle(a_rad: float) -> float:
    """An angle in [-pi, pi): :func:`swarm.core.geometry.wrap`, the one convention, for one float."""
    return float(wrap(a_rad))


# -- the heading frame ------------------------------------------------------------------------------


def turned_toward(heading_rad: float, desired_rad: float, max_turn_rad: float) -> float:
    """``heading_rad`` turned towards ``desired_rad`` by at most ``max_turn_rad``, the short way round: where a
    vehicle of model (3), which turns at a limited rate, points after that much turning. One UAV's
    :func:`swarm.core.dynamics.turned`, which the stub and the engine fly."""
    return float(dynamics.turned(np.array([heading_rad]), np.array([desired_rad]), max_turn_rad)[0])


def to_frame(x_m: npt.ArrayLike, y_m: npt.ArrayLike, psi_rad: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Valley-frame points in the heading frame of main heading ``psi_rad`` (broadcast per point)."""
    x, y, psi = np.asarray(x_m, dtype=float), np.asarray(y_m, dtype=float), np.asarray(psi_rad, dtype=float)
    c, s = np.cos(psi), np.sin(psi)
    return x * c + y * s, y * c - x * s


def from_frame(x_m: npt.ArrayLike, y_m: npt.ArrayLike, psi_rad: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
    """The inverse of :func:`to_frame`."""
    x, y, psi = np.asarray(x_m, dtype=float), np.asarray(y_m, dtype=float), np.asarray(psi_rad, dtype=float)
    c, s = np.cos(psi), np.sin(psi)
    return x * c - y * s, x * s + y * c


def _opt(a: npt.ArrayLike | None, n: int) -> FloatArray:
    return np.full(n, np.nan) if a is None else np.asarray(a, dtype=float)


def observe_in_frame(
    *,
    psi_rad: npt.ArrayLike,
    x_m: npt.ArrayLike,
    y_m: npt.ArrayLike,
    heading_rad: npt.ArrayLike,
    speed_m_s: npt.ArrayLike,
    role: npt.ArrayLike,
    upper_x_m: npt.ArrayLike | None = None,
    upper_y_m: npt.ArrayLike | None = None,
    lower_x_m: npt.ArrayLike | None = None,
    lower_y_m: npt.ArrayLike | None = None,
    prev_x_m: npt.ArrayLike | None = None,
    prev_y_m: npt.ArrayLike | None = None,
    next_x_m: npt.ArrayLike | None = None,
    next_y_m: npt.ArrayLike | None = None,
    partner_x_m: npt.ArrayLike | None = None,
    partner_y_m: npt.ArrayLike | None = None,
    partner_lag_m: npt.ArrayLike | None = None,
    uav_owner: npt.ArrayLike | None = None,
    uav_x_m: npt.ArrayLike | None = None,
    uav_y_m: npt.ArrayLike | None = None,
) -> Observation:
    """:func:`swarm.core.law.observe` with every input given in the valley frame, and each UAV's observation
    built in the heading frame of its own main heading ``psi_rad`` (one per UAV). The partner's y is
    needed too: its x in a turned frame depends on it. ``partner_lag_m`` (per UAV) is taken off the
    partner's x in the frame: an extreme UAV with lag L synchronises to L behind the other one."""
    x, y = np.asarray(x_m, dtype=float), np.asarray(y_m, dtype=float)
    n = x.size
    psi = np.broadcast_to(np.asarray(psi_rad, dtype=float), (n,))
    owner = np.zeros(0, dtype=np.intp) if uav_owner is None else np.asarray(uav_owner, dtype=np.intp)

    def turn(ax: npt.ArrayLike | None, ay: npt.ArrayLike | None, angle: FloatArray) -> tuple[FloatArray, FloatArray]:
        return to_frame(_opt(ax, angle.size), _opt(ay, angle.size), angle)

    fx, fy = to_frame(x, y, psi)
    ux, uy = turn(upper_x_m, upper_y_m, psi)
    lx, ly = turn(lower_x_m, lower_y_m, psi)
    px, py = turn(prev_x_m, prev_y_m, psi)
    nx, ny = turn(next_x_m, next_y_m, psi)
    partner, _ = turn(partner_x_m, partner_y_m, psi)
    if partner_lag_m is not None:
        partner = partner - np.asarray(partner_lag_m, dtype=float)
    sx = np.zeros(0) if uav_x_m is None else np.asarray(uav_x_m, dtype=float)
    sy = np.zeros(0) if uav_y_m is None else np.asarray(uav_y_m, dtype=float)
    ox, oy = to_frame(sx, sy, psi[owner])
    return law.observe(
        x_m=fx,
        y_m=fy,
        heading_rad=wrap(np.asarray(heading_rad, dtype=float) - psi),
        speed_m_s=speed_m_s,
        role=role,
        upper_x_m=ux,
        upper_y_m=uy,
        lower_x_m=lx,
        lower_y_m=ly,
        prev_x_m=px,
        prev_y_m=py,
        next_x_m=nx,
        next_y_m=ny,
        partner_x_m=partner,
        uav_owner=owner,
        uav_x_m=ox,
        uav_y_m=oy,
    )


def command_from_frame(command: Command, psi_rad: npt.ArrayLike) -> Command:
    """The law's command (heading in the heading frame) as a valley-frame heading, wrapped to
    [-pi, pi)."""
    h = command.heading_rad + np.asarray(psi_rad, dtype=float)
    return Command(wrap(h), command.speed_m_s)


# -- agreeing on a main heading ---------------------------------------------------------------------


class HeadingMode(StrEnum):
    FIXED = "fixed"  # the initial main heading throughout (a straight valley)
    SCHEDULE = "schedule"  # changes at marked positions of the mission
    AUTO = "auto"  # changes when the followed borders show that the valley has turned


@dataclass(frozen=True)
class ScheduledHeading:
    """A main heading that takes effect when a UAV crosses the line through (at_x_m, at_y_m)
    perpendicular to the main heading before it."""

    at_x_m: float
    at_y_m: float
    heading_rad: float


@dataclass(frozen=True)
class HeadingPlan:
    mode: HeadingMode = HeadingMode.FIXED
    initial_rad: float = 0.0
    schedule: tuple[ScheduledHeading, ...] = ()
    slew_rad: float = math.pi / 32  # per period
    turn_threshold_rad: float = math.radians(40.0)  # auto
    confirm_steps: int = 4  # auto
    cooldown_steps: int = 10  # auto: periods after a change before a UAV proposes another one
    max_change_rad: float = math.pi / 2  # auto: the largest change of one proposal
    reverse_after_steps: int = 160  # auto: periods after a change before a UAV proposes one the other way


@dataclass(frozen=True)
class HeadingEpoch:
    """The main heading a UAV is in, broadcast with every peer message (wire data)."""

    epoch: int  # 0: the mission's initial main heading; + 1 per change
    heading_rad: float  # valley frame
    proposer: int  # the UAV number (1-based) that proposed it; 0 for epoch 0

    def beats(self, other: HeadingEpoch) -> bool:
        """Is this the one to adopt? A higher epoch wins; in the same epoch the lower proposer."""
        if self.epoch != other.epoch:
            return self.epoch > other.epoch
        return self.proposer < other.proposer


@dataclass(frozen=True)
class HeadingState:
    """What one UAV holds about the main heading."""

    agreed: HeadingEpoch
    frame_rad: float  # the frame the law runs in now; turns towards agreed.heading_rad
    since_step: int  # when the agreed epoch was adopted
    streak: int = 0  # auto: periods in a row the valley's way disagreed with the main heading
    last_change_rad: float = 0.0  # the agreed epoch's change from the one before (its sense, for auto)


def initial_state(plan: HeadingPlan) -> HeadingState:
    """Epoch 0 on the mission's own heading, proposed by nobody, the frame already on it: every UAV starts from
    the same state without a message, so the first proposal it hears is the first change and no UAV slews at
    the start."""
    return HeadingState(HeadingEpoch(0, plan.initial_rad, 0), plan.initial_rad, 0)


def adopt(state: HeadingState, heard: HeadingEpoch, step: int) -> HeadingState:
    """Take ``heard`` if it beats what the UAV holds (a peer's message, or its own proposal)."""
    if not heard.beats(state.agreed):
        return state
    # A corrupt heading must never reach the frame (and from it, every command).
    if not math.isfinite(heard.heading_rad) or heard.epoch < 0:
        return state
    change = wrap_angle(heard.heading_rad - state.agreed.heading_rad)
    if heard.epoch == state.agreed.epoch:
        # Two proposals of one epoch: the same change, told apart by who made it.
        return replace(state, agreed=heard, last_change_rad=state.last_change_rad + change)
    return replace(state, agreed=heard, since_step=step, streak=0, last_change_rad=change)


def valley_direction_rad(role: Role, x_m: float, y_m: float, border_x_m: float, border_y_m: float) -> float | None:
    """The way the valley runs as UAV 1 or n sees it: the border it follows lies 90 degrees to the left
    of UAV 1's way (to the right of UAV n's), at its nearest point. None for a middle UAV or a UAV on
    its border."""
    if role is Role.MIDDLE:
        return None
    dx, dy = border_x_m - x_m, border_y_m - y_m
    if not (math.isfinite(dx) and math.isfinite(dy)) or (dx == 0.0 and dy == 0.0):
        return None
    return wrap_angle(math.atan2(dy, dx) - int(role) * math.pi / 2)


def crossed(mark: ScheduledHeading, heading_before_rad: float, x_m: float, y_m: float) -> bool:
    """Has a UAV at (x, y) crossed the line through the mark, perpendicular to the heading before it?"""
    along = (x_m - mark.at_x_m) * math.cos(heading_before_rad) + (y_m - mark.at_y_m) * math.sin(heading_before_rad)
    return along >= 0.0


def decide(
    state: HeadingState,
    plan: HeadingPlan,
    *,
    uav: int,
    role: Role,
    step: int,
    x_m: float,
    y_m: float,
    own_border: tuple[float, float] | None,
) -> HeadingState:
    """One UAV's main-heading decision for this period, after it has taken in what it heard: maybe a
    proposal of its own, then the frame's slew towards the agreed heading. ``own_border`` is the nearest
    point of the border it follows, when it senses it (UAVs 1 and n).

    Auto mode: UAVs 1 and n read the valley's way off the border they follow; when an extreme UAV's
    reading has run at more than ``turn_threshold_rad`` to the main heading for ``confirm_steps``
    periods in a row, it proposes the main heading turned by that much (at most ``max_change_rad``).
    The first UAV to see a turn sets the new heading: in a U-turn that is the inner UAV rounding the
    hill, which cannot wait for the outer one (its heading would hit the law's 90 degree limit and the
    law would fly it at v_max, out of sensing range of its border). The outer UAV, which then reads the
    valley running the other way for a while, may not turn the swarm back until
    ``reverse_after_steps`` periods have passed."""
    agreed = state.agreed
    if plan.mode is HeadingMode.SCHEDULE:
        if agreed.epoch < len(plan.schedule):
            mark = plan.schedule[agreed.epoch]
            if crossed(mark, agreed.heading_rad, x_m, y_m):
                state = adopt(state, HeadingEpoch(agreed.epoch + 1, mark.heading_rad, uav), step)
    elif plan.mode is HeadingMode.AUTO:
        way = None if own_border is None else valley_direction_rad(role, x_m, y_m, *own_border)
        if way is None:
            state = replace(state, streak=0)
        else:
            off = wrap_angle(way - agreed.heading_rad)
            streak = state.streak + 1 if abs(off) > plan.turn_threshold_rad else 0
            state = replace(state, streak=streak)
            waited = step - state.since_step
            back = off * state.last_change_rad < 0.0
            settled = agreed.epoch == 0 or waited >= (plan.reverse_after_steps if back else plan.cooldown_steps)
            if streak >= plan.confirm_steps and settled:
                change = max(-plan.max_change_rad, min(plan.max_change_rad, off))
                proposal = HeadingEpoch(agreed.epoch + 1, wrap_angle(agreed.heading_rad + change), uav)
                state = adopt(state, proposal, step)
    return slew(state, plan.slew_rad)


def slew(state: HeadingState, max_rad: float) -> HeadingState:
    """Turn the frame towards the agreed heading by at most ``max_rad``."""
    off = wrap_angle(state.agreed.heading_rad - state.frame_rad)
    if off == 0.0:
        return state
    turn = max(-max_rad, min(max_rad, off))
    return replace(state, frame_rad=wrap_angle(state.frame_rad + turn))

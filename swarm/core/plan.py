"""A mission's plan beyond the plain law: main-heading changes, virtual borders, when the law starts,
the border guard. One UAV's share of it is a :class:`PlannerState` and two pure steps:

1. :func:`receive`: take what the peers said in their last :class:`Beacon` (a better main-heading epoch,
   UAV n's border sample, "the law is on");
2. (sense the borders it follows and avoids: :func:`sides`, then the valley's borders within R_s and
   the virtual ones it knows)
3. :func:`decide`: its own decisions from its own sensing (start the law, propose a main heading,
   sample the lower border), and the :class:`Beacon` to send to every peer.

Then the law runs in the heading frame of :attr:`PlannerState.frame_rad`
(:func:`swarm.core.heading.observe_in_frame`), and the border guard (if the plan asks for it) checks the
command (:func:`swarm.core.guard.guard`). The in-process engine does exactly this for every UAV, with its
peers' beacons of the previous period; a controller process does it for its own UAV with the beacons its
peer socket received.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field, replace
from enum import StrEnum

from swarm.core import heading, virtual
from swarm.core.geometry import PolylineBorder, Valley
from swarm.core.heading import HeadingEpoch, HeadingPlan, HeadingState
from swarm.core.law import Role
from swarm.core.virtual import BorderSample, Sides, VirtualPlan, VirtualState


class LawStart(StrEnum):
    """When the UAVs start flying the law; until then each flies straight on at its initial speed."""

    AT_ONCE = "at_once"
    LOWER_SENSES_BORDER = "lower_senses_border"  # when UAV n first senses f_n (the paper's line sweep)


@dataclass(frozen=True)
class Plan:
    heading: HeadingPlan = field(default_factory=HeadingPlan)
    virtual: VirtualPlan | None = None
    law_start: LawStart = LawStart.AT_ONCE
    border_guard_m: float | None = None  # the guard's clearance; None: no guard

    @property
    def plain(self) -> bool:
        """Nothing beyond the law: the engine takes its plain (and fastest) path."""
        return self == Plan()

    @property
    def virtual_count(self) -> int:
        if self.virtual is None:
            return 0
        return len(self.virtual.designed) if self.virtual.designed else self.virtual.count


@dataclass(frozen=True)
class Beacon:
    """What one UAV tells every other UAV each period, beside its position (wire data)."""

    sender: int  # UAV number, 1-based
    step: int
    heading: HeadingEpoch  # the main-heading epoch it is in
    law_on: bool  # it is flying the law
    sample: BorderSample | None = None  # UAV n: the point of f_n it sensed this period


@dataclass(frozen=True)
class PlannerState:
    heading: HeadingState
    virtual: VirtualState | None
    law_on: bool
    lane: int = 1  # 1 + the number of U-turns the main heading has made
    lane_heading_rad: float = 0.0  # the main heading the current lane runs along

    @property
    def frame_rad(self) -> float:
        """The main heading the law runs in now (valley frame)."""
        return self.heading.frame_rad


def initial_state(plan: Plan) -> PlannerState:
    """The state every UAV starts a plan in, from the mission alone, so that the swarm agrees before its first
    message: epoch 0, an empty copy of the virtual borders when they are built in flight from UAV n's samples
    (designed ones are in the plan itself), and the law on at once unless it waits for UAV n to sense f_n."""
    built = plan.virtual is not None and plan.virtual.built
    return PlannerState(
        heading=heading.initial_state(plan.heading),
        virtual=virtual.initial_state(plan.heading.initial_rad) if built else None,
        law_on=plan.law_start is LawStart.AT_ONCE,
        lane_heading_rad=plan.heading.initial_rad,
    )


def _next_lane(state: PlannerState) -> PlannerState:
    """A main heading turned by more than 120 degrees from the lane's: a U-turn, the next lane."""
    if abs(heading.wrap_angle(state.heading.agreed.heading_rad - state.lane_heading_rad)) > 2 * math.pi / 3:
        return replace(
            state, lane=state.lane + 1, lane_heading_rad=heading.wrap_angle(state.lane_heading_rad + math.pi)
        )
    return state


def lag_m(state: PlannerState, plan: Plan, role: Role) -> float:
    """How far (along the main heading) this extreme UAV keeps behind the other one, negative: ahead.
    A lane that ends round the tip of virtual border V_k (k <= m) is swept with V_k's follower (UAV 1
    for odd k, UAV n for even k) trailing: it is the inner UAV of the U-turn, and has to be at the tip
    when the other one reaches the valley's end, or the turn has no room. The extreme UAVs' x-
    synchronisation of eq. (14) (l > 0) holds the lag; the engine gives the law the other UAV's x less
    the lag."""
    if plan.virtual is None or role is Role.MIDDLE or state.lane > plan.virtual_count:
        return 0.0
    follower = Role.UPPER if state.lane % 2 == 1 else Role.LOWER
    return plan.virtual.lag_m if role is follower else -plan.virtual.lag_m


def _close_if_turned(state: PlannerState) -> PlannerState:
    """The first lane is over once the main heading has changed."""
    v = state.virtual
    if v is not None and not v.closed and state.heading.agreed.epoch > 0:
        return replace(state, virtual=virtual.close(v))
    return state


def receive(state: PlannerState, plan: Plan, beacons: Iterable[Beacon], step: int) -> PlannerState:
    """Take in the peers' beacons (any order, any number; one's own is ignored by nobody: harmless)."""
    hs, v, on = state.heading, state.virtual, state.law_on
    for b in beacons:
        hs = heading.adopt(hs, b.heading, step)
        on = on or b.law_on
        if v is not None and plan.virtual is not None and b.sample is not None:
            v = virtual.ingest(v, b.sample, plan.virtual)
    return _next_lane(_close_if_turned(replace(state, heading=hs, virtual=v, law_on=on)))


def virtual_walls(state: PlannerState, plan: Plan) -> tuple[PolylineBorder, ...]:
    """The virtual borders this UAV knows now."""
    if plan.virtual is None:
        return ()
    if plan.virtual.designed:
        return plan.virtual.designed
    assert state.virtual is not None
    return virtual.walls(state.virtual, plan.virtual)


def sides(state: PlannerState, plan: Plan, valley: Valley) -> Sides:
    """The borders UAV 1 and UAV n follow, as this UAV knows them now."""
    return virtual.sides(valley, virtual_walls(state, plan), plan.virtual_count)


def decide(
    state: PlannerState,
    plan: Plan,
    *,
    uav: int,
    role: Role,
    step: int,
    x_m: float,
    y_m: float,
    own_border: tuple[float, float] | None,
    lower_border: tuple[float, float] | None,
) -> tuple[PlannerState, Beacon]:
    """One UAV's decisions of this period from its own sensing: ``own_border`` is the nearest point of
    the borders it follows (UAVs 1 and n, when sensed), ``lower_border`` the nearest point of the
    valley's lower border f_n within its barrier sensor's range (only UAV n's is used)."""
    on = state.law_on or (role is Role.LOWER and lower_border is not None)
    hs = state.heading
    if on:
        hs = heading.decide(hs, plan.heading, uav=uav, role=role, step=step, x_m=x_m, y_m=y_m, own_border=own_border)
    sample = None
    v = state.virtual
    if v is not None and plan.virtual is not None and on and role is Role.LOWER and lower_border is not None:
        sample = BorderSample(uav, step, hs.agreed.epoch, x_m, y_m, lower_border[0], lower_border[1])
        v = virtual.ingest(v, sample, plan.virtual)
    new = _next_lane(_close_if_turned(replace(state, heading=hs, virtual=v, law_on=on)))
    return new, Beacon(uav, step, new.heading.agreed, new.law_on, sample)

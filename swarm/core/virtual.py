"""Virtual borders (special case 2 of the paper): a valley wider than the UAVs can line up across.

UAV n follows the lower border f_n; UAV 1 follows the virtual border f_n + q, built from the points of
f_n that UAV n sensed and sent over the network (only what UAV n has seen is known, so ahead of its last
point the virtual border is predicted straight on along the main heading). At the valley's end the
swarm turns round the virtual border's tip and covers the other side; a valley that is wider still gets
more virtual borders, f_n + 2q, f_n + 3q, ..., one lane after another (the paper's Figure 10).

**Lanes and tips.** Virtual border V_k is f_n + k q, offset 90 degrees to the left of the first lane's
main heading (the paper's "+ q" in y). The first lane ends when the main heading first changes (the
swarm reaches the valley's end); from then on the borders are *closed*: V_1 (and every odd V_k) keeps
its start and ends ``setback_m`` short of the last point UAV n sensed, so the swarm has room to turn
round its tip between it and the valley's end; every even V_k (the next lane's far border, which the
swarm turns round at the valley's start) reaches the valley's end and has its tip ``setback_m`` after
its first point. Before the first lane ends only V_1 exists, extended straight on both ways.

**Who follows what.** A border is followed by one extreme UAV and only repels the others: UAV 1 follows
the odd V_k, UAV n the lower border and the even V_k; the real upper border is the far border of the
last lane, so it goes to UAV n when the number of virtual borders m is odd and to UAV 1 when it is even
(with m = 0, the plain valley: UAV 1 the upper border, UAV n the lower one). Each extreme UAV senses the
nearest point of the borders it follows; as they are kept apart by at least a lane, that is the one it
is flying along.

**Designed borders** (Remark 14): a mission may give the virtual borders itself, as sampled polylines
(folded, a thin hairpin, so the UAVs on its two sides cover the gap inside it); they are followed the
same way and never change.

Every UAV keeps its own copy of the built borders from the :class:`BorderSample` messages of UAV n
(:func:`ingest`); the functions are pure and the states frozen.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import cached_property

from swarm.core.geometry import Border, PolylineBorder, Valley
from swarm.core.heading import valley_direction_rad, wrap_angle
from swarm.core.law import Role

RAY_M = 10_000.0  # the length that stands for "straight on without end" of an open virtual border


@dataclass(frozen=True)
class VirtualPlan:
    offset_m: float  # q: the lane width, the paper's f_n + q
    count: int = 1  # m: how many virtual borders, f_n + q ... f_n + m q
    setback_m: float = 10.0  # tip of a closed virtual border, short of the last (first) sensed point
    lag_m: float = 0.0  # in a lane that ends round a virtual border's tip, its follower trails the other by this
    sample_spacing_m: float = 0.5  # sensed points closer than this along the lane add nothing
    max_deviation_rad: float = math.radians(50.0)  # points where f_n runs more steeply than this are not f_n
    designed: tuple[PolylineBorder, ...] = ()  # given by the mission instead of built (Remark 14)

    @property
    def built(self) -> bool:
        return not self.designed


@dataclass(frozen=True)
class BorderSample:
    """One point of the lower border as UAV n sensed it (wire data: UAV n sends one per period while it
    senses f_n). Valley frame, metres."""

    sender: int
    step: int
    epoch: int  # the sender's main-heading epoch: only the first lane's points (epoch 0) build borders
    uav_x_m: float
    uav_y_m: float
    border_x_m: float
    border_y_m: float


@dataclass(frozen=True)
class VirtualState:
    """One UAV's copy of the built virtual borders: the accepted points of f_n, in order along the lane."""

    lane_heading_rad: float  # the first lane's main heading: V_k is offset k q to its left
    points: tuple[tuple[float, float], ...] = ()
    last_along_m: float = -math.inf  # the last accepted point's position along the lane
    closed: bool = False
    _walls: dict[tuple[float, int, float], tuple[PolylineBorder, ...]] = field(
        default_factory=dict, init=False, repr=False, compare=False
    )

    @cached_property
    def key(self) -> tuple[int, bool]:
        """Equal for two copies built from the same points (the engine shares their geometry)."""
        return len(self.points), self.closed


def initial_state(lane_heading_rad: float) -> VirtualState:
    """Nothing of f_n sensed yet, the first lane flown along ``lane_heading_rad``."""
    return VirtualState(lane_heading_rad)


def ingest(state: VirtualState, sample: BorderSample, plan: VirtualPlan) -> VirtualState:
    """Add a point of f_n that UAV n sensed, if it extends the first lane's border."""
    if state.closed or not plan.built:
        return state
    if sample.epoch > 0:
        return replace(state, closed=True)  # UAV n has turned: the first lane is over
    values = (sample.uav_x_m, sample.uav_y_m, sample.border_x_m, sample.border_y_m)
    if not all(math.isfinite(v) for v in values):
        return state
    way = valley_direction_rad(Role.LOWER, *values)
    # Where UAV n's nearest border point is on the valley's end wall, the border no longer runs along
    # the lane: that point is not f_n and would fold the virtual border onto the end wall.
    if way is None or abs(wrap_angle(way - state.lane_heading_rad)) > plan.max_deviation_rad:
        return state
    c, s = math.cos(state.lane_heading_rad), math.sin(state.lane_heading_rad)
    along = sample.border_x_m * c + sample.border_y_m * s
    if along < state.last_along_m + plan.sample_spacing_m:
        return state
    return replace(state, points=(*state.points, (sample.border_x_m, sample.border_y_m)), last_along_m=along)


def close(state: VirtualState) -> VirtualState:
    """End the first lane (the UAV's main heading has changed)."""
    return state if state.closed else replace(state, closed=True)


def _cut_end(points: list[tuple[float, float]], length_m: float) -> list[tuple[float, float]]:
    """The polyline without its last ``length_m`` of arc length (at least its first point)."""
    out = list(points)
    left = length_m
    while len(out) >= 2 and left > 0.0:
        (ax, ay), (bx, by) = out[-2], out[-1]
        seg = math.hypot(bx - ax, by - ay)
        if seg <= left:
            out.pop()
            left -= seg
        else:
            f = 1.0 - left / seg
            out[-1] = (ax + f * (bx - ax), ay + f * (by - ay))
            left = 0.0
    return out


def walls(state: VirtualState, plan: VirtualPlan) -> tuple[PolylineBorder, ...]:
    """V_1 .. V_m as this UAV knows them now (fewer while the first lane goes on)."""
    if plan.designed:
        return plan.designed
    cache_key = (plan.offset_m, plan.count, plan.setback_m)
    cached = state._walls.get(cache_key)
    if cached is not None:
        return cached
    got = _build(state, plan)
    state._walls[cache_key] = got
    return got


def _build(state: VirtualState, plan: VirtualPlan) -> tuple[PolylineBorder, ...]:
    if not state.points:
        return ()
    c, s = math.cos(state.lane_heading_rad), math.sin(state.lane_heading_rad)
    first, last = state.points[0], state.points[-1]
    out = []
    for k in range(1, plan.count + 1 if state.closed else 2):
        dx, dy = -s * k * plan.offset_m, c * k * plan.offset_m
        pts = [(px + dx, py + dy) for px, py in state.points]
        start = (first[0] + dx - RAY_M * c, first[1] + dy - RAY_M * s)
        end = (last[0] + dx + RAY_M * c, last[1] + dy + RAY_M * s)
        if not state.closed:
            pts = [start, *pts, end]
        elif k % 2 == 1:
            pts = [start, *_cut_end(pts, plan.setback_m)]
        else:
            pts = [*_cut_end(pts[::-1], plan.setback_m)[::-1], end]
        out.append(PolylineBorder(tuple(pts)))
    return tuple(out)


@dataclass(frozen=True)
class Sides:
    """The borders UAV 1 follows (``upper``) and those UAV n follows (``lower``); to a middle UAV both
    are just borders. Real borders are sensed within the barrier sensor's range; virtual ones are known."""

    upper_real: tuple[Border, ...]
    upper_virtual: tuple[Border, ...]
    lower_real: tuple[Border, ...]
    lower_virtual: tuple[Border, ...]


def sides(valley: Valley, virtual: tuple[Border, ...], count: int) -> Sides:
    """Who follows what, for ``count`` virtual borders (see the module's docstring)."""
    odd = tuple(w for k, w in enumerate(virtual, start=1) if k % 2 == 1)
    even = tuple(w for k, w in enumerate(virtual, start=1) if k % 2 == 0)
    if count % 2 == 0:
        return Sides((valley.upper,), odd, (valley.lower,), even)
    return Sides((), odd, (valley.lower, valley.upper), even)

"""Virtual borders built from UAV n's border samples, and who follows what (swarm/core/virtual.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm.core import expr, plan, virtual
from swarm.core.geometry import FunctionBorder, PolylineBorder, Valley
from swarm.core.heading import HeadingEpoch
from swarm.core.law import Role
from swarm.core.plan import Beacon, LawStart, Plan
from swarm.core.virtual import BorderSample, VirtualPlan

Q = 15.0


def sample(x: float, border_y: float = -15.0, uav_dy: float = 3.5, epoch: int = 0, step: int = 0) -> BorderSample:
    """UAV n at (x, border + uav_dy) sensing f_n straight below it."""
    return BorderSample(6, step, epoch, x, border_y + uav_dy, x, border_y)


def built(xs: list[float], plan_: VirtualPlan) -> virtual.VirtualState:
    s = virtual.initial_state(0.0)
    for k, x in enumerate(xs):
        s = virtual.ingest(s, sample(x, step=k), plan_)
    return s


def test_the_virtual_border_is_f_n_plus_q_where_uav_n_has_been_and_straight_on_beyond() -> None:
    vp = VirtualPlan(Q)
    s = built([0.0, 0.2, 1.0, 2.0, 2.3, 3.0], vp)
    # Points closer than sample_spacing_m along the lane add nothing.
    assert [p[0] for p in s.points] == [0.0, 1.0, 2.0, 3.0]
    (v1,) = virtual.walls(s, vp)
    near = v1.nearest(np.array([1.5, 50.0, -40.0]), np.array([-2.0, -2.0, -2.0]), math.inf)
    # Above f_n = -15 by q everywhere, also ahead of and behind what UAV n has sensed (open lane).
    np.testing.assert_allclose(near.y_m, -15.0 + Q)
    np.testing.assert_allclose(near.distance_m, 2.0)


def test_points_of_the_end_wall_are_not_f_n() -> None:
    vp = VirtualPlan(Q)
    s = built([0.0, 1.0], vp)
    # UAV n nears the end wall: its nearest border point is ahead of it, not below.
    wall = BorderSample(6, 5, 0, 10.0, -11.5, 13.0, -11.5)
    assert virtual.ingest(s, wall, vp) == s
    # A sample from after the swarm turned (epoch 1) ends the first lane.
    closed = virtual.ingest(s, sample(5.0, epoch=1), vp)
    assert closed.closed and closed.points == s.points


def test_a_closed_border_ends_its_setback_short_of_the_last_point() -> None:
    vp = VirtualPlan(Q, count=2, setback_m=10.0)
    s = virtual.close(built([float(x) for x in range(0, 101)], vp))
    v1, v2 = virtual.walls(s, vp)
    # V_1 keeps its start (straight on backwards) and its tip is 10 m short of the last point (x = 100).
    assert v1.points[-1] == pytest.approx((90.0, -15.0 + Q))
    assert v1.points[0][0] < -1000
    # V_2 = f_n + 2q: its tip is 10 m after the first point, and it runs on through the valley's end.
    assert v2.points[0] == pytest.approx((10.0, -15.0 + 2 * Q))
    assert v2.points[-1][0] > 1000 and v2.points[-1][1] == pytest.approx(-15.0 + 2 * Q)
    # Round the tip, the nearest point is the tip itself.
    near = v1.nearest(np.array([95.0]), np.array([-15.0 + Q]), math.inf)
    assert near.x_m[0] == pytest.approx(90.0) and near.distance_m[0] == pytest.approx(5.0)


def test_before_the_first_lane_ends_only_v1_exists() -> None:
    vp = VirtualPlan(Q, count=3)
    assert len(virtual.walls(built([0.0, 1.0, 2.0], vp), vp)) == 1
    assert len(virtual.walls(virtual.close(built([0.0, 1.0, 2.0], vp)), vp)) == 3


def lines(*ys: float) -> Valley:
    return Valley(FunctionBorder(expr.parse(str(ys[0]))), FunctionBorder(expr.parse(str(ys[1]))))


@pytest.mark.parametrize(
    ("count", "uav1", "uavn"),
    [
        (0, ["upper"], ["lower"]),
        (1, ["v1"], ["lower", "upper"]),
        (2, ["upper", "v1"], ["lower", "v2"]),
        (3, ["v1", "v3"], ["lower", "upper", "v2"]),
    ],
)
def test_who_follows_what(count: int, uav1: list[str], uavn: list[str]) -> None:
    """The last lane's far border is the real upper one: UAV n's after an odd number of lanes turned."""
    valley = lines(40.0, -15.0)
    walls = [PolylineBorder(((0.0, -15.0 + k * Q), (1.0, -15.0 + k * Q))) for k in range(1, count + 1)]
    names = {id(valley.upper): "upper", id(valley.lower): "lower"} | {id(w): f"v{k}" for k, w in enumerate(walls, 1)}
    sd = virtual.sides(valley, tuple(walls), count)
    assert sorted(names[id(b)] for b in (*sd.upper_real, *sd.upper_virtual)) == uav1
    assert sorted(names[id(b)] for b in (*sd.lower_real, *sd.lower_virtual)) == uavn


def test_the_planner_starts_the_law_when_uav_n_senses_its_border_and_tells_the_others() -> None:
    p = Plan(virtual=VirtualPlan(Q), law_start=LawStart.LOWER_SENSES_BORDER)
    n_state, other = plan.initial_state(p), plan.initial_state(p)
    assert not n_state.law_on
    # UAV n without f_n in range: nothing starts, nothing is sampled.
    n_state, beacon = plan.decide(
        n_state, p, uav=6, role=Role.LOWER, step=0, x_m=0, y_m=0, own_border=None, lower_border=None
    )
    assert not beacon.law_on and beacon.sample is None
    n_state, beacon = plan.decide(
        n_state, p, uav=6, role=Role.LOWER, step=1, x_m=0, y_m=-13, own_border=(0, -15), lower_border=(0, -15)
    )
    assert beacon.law_on and beacon.sample == BorderSample(6, 1, 0, 0.0, -13.0, 0.0, -15.0)
    # A middle UAV hears it: it starts flying the law and holds the same virtual border point.
    other = plan.receive(other, p, [beacon], 2)
    assert other.law_on
    assert other.virtual is not None and other.virtual.points == ((0.0, -15.0),)
    (v1,) = plan.virtual_walls(other, p)
    assert v1.nearest(np.array([7.0]), np.array([0.0]), math.inf).y_m[0] == pytest.approx(-15.0 + Q)


def test_a_new_main_heading_ends_the_first_lane_for_every_uav() -> None:
    p = Plan(virtual=VirtualPlan(Q, count=2))
    s = plan.initial_state(p)
    s = plan.receive(
        s,
        p,
        [
            Beacon(6, 0, HeadingEpoch(0, 0.0, 0), True, sample(0.0)),
            Beacon(6, 1, HeadingEpoch(0, 0.0, 0), True, sample(1.0)),
        ],
        2,
    )
    assert s.virtual is not None and not s.virtual.closed
    s = plan.receive(s, p, [Beacon(1, 2, HeadingEpoch(1, math.pi / 2, 1), True)], 3)
    assert s.virtual is not None and s.virtual.closed
    assert len(plan.virtual_walls(s, p)) == 2


def test_the_inner_uav_of_the_coming_turn_trails() -> None:
    p = Plan(virtual=VirtualPlan(Q, count=2, lag_m=12.0))
    s = plan.initial_state(p)
    assert plan.lag_m(s, p, Role.UPPER) == 12.0 and plan.lag_m(s, p, Role.LOWER) == -12.0
    assert plan.lag_m(s, p, Role.MIDDLE) == 0.0
    # After a U-turn (the main heading turned by more than 120 degrees) it is the next lane: UAV n's turn.
    s = plan.receive(s, p, [Beacon(1, 5, HeadingEpoch(1, 2.5, 1), True)], 6)
    assert s.lane == 2
    assert plan.lag_m(s, p, Role.LOWER) == 12.0 and plan.lag_m(s, p, Role.UPPER) == -12.0
    s = plan.receive(s, p, [Beacon(1, 9, HeadingEpoch(2, 0.0, 6), True)], 10)
    assert s.lane == 3 and plan.lag_m(s, p, Role.UPPER) == 0.0  # the last lane ends in no turn

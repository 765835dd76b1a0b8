"""The planned period shared by the engine and the controllers (swarm/node/planned.py): how a controller's
sensed border points are assigned to the borders UAV 1 and UAV n follow, and that one UAV alone gets the
command the engine gives it in a batch."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm.core import plan
from swarm.mission import loader as mission
from swarm.node import planned
from swarm.run import sim
from tests.conftest import MISSIONS


@pytest.fixture(scope="module")
def too_few() -> mission.Mission:
    return mission.load(MISSIONS / "too_few.yaml")


def test_plain_valley_sides_go_by_the_side_of_the_main_heading() -> None:
    m = mission.load(MISSIONS / "u_valley.yaml")
    ps = plan.initial_state(m.plan)  # main heading east
    v = planned.border_view(m, ps, uav=3, x_m=0.0, y_m=0.0, sensed=[(0.0, -4.0), (0.5, 5.0)])
    assert (v.upper_x_m[0], v.upper_y_m[0]) == (0.5, 5.0)  # left: UAV 1's (the hill)
    assert (v.lower_x_m[0], v.lower_y_m[0]) == (0.0, -4.0)
    assert (v.fn_x_m[0], v.fn_y_m[0]) == (0.0, -4.0)
    assert v.seen_x_m.size == 2


def test_a_wall_straight_ahead_is_the_extreme_uavs_own_border() -> None:
    m = mission.load(MISSIONS / "u_valley.yaml")
    ps = plan.initial_state(m.plan)
    ahead = [(4.0, 0.2)]
    lower = planned.border_view(m, ps, uav=m.n, x_m=0.0, y_m=0.0, sensed=ahead)
    assert lower.lower_x_m[0] == 4.0 and math.isnan(lower.upper_x_m[0])
    upper = planned.border_view(m, ps, uav=1, x_m=0.0, y_m=0.0, sensed=ahead)
    assert upper.upper_x_m[0] == 4.0 and math.isnan(upper.lower_x_m[0])
    middle = planned.border_view(m, ps, uav=3, x_m=0.0, y_m=0.0, sensed=ahead)
    assert middle.upper_x_m[0] == 4.0  # by the sign of its (small) side


def test_with_a_virtual_border_uav_1_follows_it_and_real_borders_on_the_left_are_uav_ns(
    too_few: mission.Mission,
) -> None:
    ps = plan.initial_state(too_few.plan)
    # UAV 4 sensed f_n along y = -10 for a while; every UAV that heard it knows V_1 = f_n + q.
    for k in range(40):
        sample = plan.Beacon(4, k, ps.heading.agreed, True, plan.BorderSample(4, k, 0, k, -5.0, float(k), -10.0))
        ps = plan.receive(ps, too_few.plan, [sample], k)
    walls = plan.virtual_walls(ps, too_few.plan)
    assert len(walls) == 1
    q = too_few.plan.virtual.offset_m if too_few.plan.virtual else math.nan
    v = planned.border_view(too_few, ps, uav=1, x_m=20.0, y_m=-10.0 + q - 3.0, sensed=[(20.0, 20.0)])
    assert v.upper_y_m[0] == pytest.approx(-10.0 + q)  # V_1, known without range limit
    assert v.lower_y_m[0] == 20.0  # the real border on the left: the last lane's far border, UAV n's


def test_one_uav_alone_gets_the_command_the_engine_gives_it(too_few: mission.Mission) -> None:
    state = sim.initial_state(too_few)
    for _ in range(30):
        state = sim.transition(state, too_few)
    assert state.planning is not None
    k = state.planning.step
    planners = [
        plan.receive(ps, too_few.plan, [b for b in state.planning.outbox if b.sender != i + 1], k)
        for i, ps in enumerate(state.planning.planners)
    ]
    nxt = sim.transition(state, too_few)
    i = 2  # a middle UAV
    x, y = state.x_m, state.y_m
    r_s = too_few.sensing_radius_m
    feet = []
    for border in (too_few.valley.upper, too_few.valley.lower):
        near = border.nearest(x[i : i + 1], y[i : i + 1], r_s)
        if np.isfinite(near.distance_m[0]):
            feet.append((float(near.x_m[0]), float(near.y_m[0])))
    view = planned.border_view(too_few, planners[i], uav=i + 1, x_m=float(x[i]), y_m=float(y[i]), sensed=feet)
    d = np.hypot(x - x[i], y - y[i])
    others = np.flatnonzero((d <= r_s) & (np.arange(x.size) != i))
    nb = planned.Neighbours(
        x[i - 1 : i],
        y[i - 1 : i],
        x[i + 1 : i + 2],
        y[i + 1 : i + 2],
        np.array([np.nan]),
        np.array([np.nan]),
        np.zeros(others.size, dtype=np.intp),
        x[others],
        y[others],
    )
    _, _, cmd, _ = planned.period(
        [planners[i]],
        too_few,
        step=k,
        uav=[i + 1],
        x_m=x[i : i + 1],
        y_m=y[i : i + 1],
        heading_rad=state.heading_rad[i : i + 1],
        speed_m_s=state.speed_m_s[i : i + 1],
        view=view,
        neighbours=nb,
    )
    assert cmd.heading_rad[0] == pytest.approx(nxt.heading_rad[i], abs=1e-9)
    assert cmd.speed_m_s[0] == pytest.approx(nxt.speed_m_s[i], abs=1e-9)

"""The heading frame and the agreement on a main heading (swarm/core/heading.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm.core import dynamics, heading, law
from swarm.core.geometry import wrap
from swarm.core.heading import HeadingEpoch, HeadingMode, HeadingPlan, ScheduledHeading
from swarm.core.law import Command, Role
from swarm.mission.loader import Mission
from swarm.run import sim


@settings(max_examples=50, deadline=None)
@given(st.floats(-50, 50), st.floats(-50, 50), st.floats(-4 * math.pi, 4 * math.pi))
def test_to_frame_and_back_is_the_identity(x: float, y: float, psi: float) -> None:
    fx, fy = heading.to_frame(x, y, psi)
    bx, by = heading.from_frame(fx, fy, psi)
    assert float(bx) == pytest.approx(x, abs=1e-9) and float(by) == pytest.approx(y, abs=1e-9)
    # The frame's x axis is the main heading: a point ahead along psi has x' > 0 and y' = 0.
    ax, ay = heading.to_frame(math.cos(psi), math.sin(psi), psi)
    assert float(ax) == pytest.approx(1.0) and float(ay) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("psi", [0.3, math.pi / 2, math.pi, -2.4])
def test_the_law_in_a_turned_frame_flies_a_turned_valley_as_the_plain_one(regular: Mission, psi: float) -> None:
    """Turn the whole regular mission's first state by psi: the law in the heading frame psi must give
    the plain command turned by psi (its bearings and distances do not change under a rotation)."""
    state = sim.initial_state(regular)
    for _ in range(60):  # somewhere with borders, neighbours and turns in sight
        state = sim.transition(state, regular)
    plain = law.step(sim.observe(state, regular), regular.law)
    o = sim.observe(state, regular)
    # The sensed absolute positions of the plain observation, rebuilt from its distances and bearings.
    x, y, h = o.x_m, o.y_m, o.heading_rad
    ux, uy = (
        x + o.upper_distance_m * np.cos(h + o.upper_bearing_rad),
        y + o.upper_distance_m * np.sin(h + o.upper_bearing_rad),
    )
    lx, ly = (
        x + o.lower_distance_m * np.cos(h + o.lower_bearing_rad),
        y + o.lower_distance_m * np.sin(h + o.lower_bearing_rad),
    )
    owner = o.uav_owner
    sx = x[owner] + o.uav_distance_m * np.cos(h[owner] + o.uav_bearing_rad)
    sy = y[owner] + o.uav_distance_m * np.sin(h[owner] + o.uav_bearing_rad)

    def turn(ax: np.ndarray, ay: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return heading.from_frame(ax, ay, psi)

    tx, ty = turn(x, y)
    obs = heading.observe_in_frame(
        psi_rad=np.full(x.size, psi),
        x_m=tx,
        y_m=ty,
        heading_rad=h + psi,
        speed_m_s=o.speed_m_s,
        role=o.role,
        upper_x_m=turn(ux, uy)[0],
        upper_y_m=turn(ux, uy)[1],
        lower_x_m=turn(lx, ly)[0],
        lower_y_m=turn(lx, ly)[1],
        prev_x_m=turn(o.prev_x_m, o.prev_y_m)[0],
        prev_y_m=turn(o.prev_x_m, o.prev_y_m)[1],
        next_x_m=turn(o.next_x_m, o.next_y_m)[0],
        next_y_m=turn(o.next_x_m, o.next_y_m)[1],
        uav_owner=owner,
        uav_x_m=turn(sx, sy)[0],
        uav_y_m=turn(sx, sy)[1],
    )
    cmd = heading.command_from_frame(law.step(obs, regular.law), np.full(x.size, psi))
    np.testing.assert_allclose(cmd.speed_m_s, plain.speed_m_s, atol=1e-9)
    np.testing.assert_allclose(wrap(cmd.heading_rad - psi - plain.heading_rad), 0.0, atol=1e-9)


def test_a_higher_epoch_wins_and_a_tie_goes_to_the_lower_uav() -> None:
    a, b, c = HeadingEpoch(1, 1.0, 6), HeadingEpoch(1, 1.1, 1), HeadingEpoch(2, 0.5, 6)
    assert b.beats(a) and not a.beats(b)
    assert c.beats(b) and not b.beats(c)
    s = heading.initial_state(HeadingPlan())
    s = heading.adopt(heading.adopt(heading.adopt(s, a, 3), b, 3), a, 4)
    assert s.agreed == b and s.since_step == 3
    # Whatever order the messages come in, every UAV ends on the same epoch.
    for order in ([a, b, c], [c, b, a], [b, c, a]):
        t = heading.initial_state(HeadingPlan())
        for e in order:
            t = heading.adopt(t, e, 5)
        assert t.agreed == c


def test_a_corrupt_heading_is_never_adopted() -> None:
    s = heading.initial_state(HeadingPlan())
    assert heading.adopt(s, HeadingEpoch(3, math.nan, 2), 1) == s


def test_a_scheduled_heading_takes_effect_past_its_mark() -> None:
    mark = ScheduledHeading(100.0, 0.0, math.pi / 2)
    plan = HeadingPlan(HeadingMode.SCHEDULE, schedule=(mark,), slew_rad=0.1)
    s = heading.initial_state(plan)
    before = heading.decide(s, plan, uav=3, role=Role.MIDDLE, step=1, x_m=99.9, y_m=40.0, own_border=None)
    assert before.agreed.epoch == 0 and before.frame_rad == 0.0
    after = heading.decide(s, plan, uav=3, role=Role.MIDDLE, step=2, x_m=100.0, y_m=-40.0, own_border=None)
    assert after.agreed == HeadingEpoch(1, math.pi / 2, 3)
    assert after.frame_rad == pytest.approx(0.1)  # the frame turns by the slew, not at once


def test_the_frame_slews_to_the_agreed_heading_by_at_most_the_slew() -> None:
    plan = HeadingPlan(slew_rad=0.2)
    s = heading.adopt(heading.initial_state(plan), HeadingEpoch(1, -3.0, 1), 0)
    frames = []
    for k in range(40):
        s = heading.decide(s, plan, uav=1, role=Role.UPPER, step=k, x_m=0.0, y_m=0.0, own_border=None)
        frames.append(s.frame_rad)
    steps = np.abs(np.diff([0.0, *frames]))
    assert steps.max() <= 0.2 + 1e-12
    assert frames[-1] == pytest.approx(-3.0)
    # -3 rad is reached the short way round (clockwise), 3 rad in 15 steps of 0.2.
    assert frames[0] == pytest.approx(-0.2) and frames.index(frames[-1]) == math.ceil(3.0 / 0.2) - 1


def test_valley_direction_from_the_border_that_uav_1_and_uav_n_follow() -> None:
    # UAV 1 keeps its border on its left: a border point straight north means the valley runs east.
    assert heading.valley_direction_rad(Role.UPPER, 0, 0, 0, 5) == pytest.approx(0.0)
    assert heading.valley_direction_rad(Role.LOWER, 0, 0, 0, -5) == pytest.approx(0.0)
    # UAV n with the far wall ahead (east): the valley turns left, north.
    assert heading.valley_direction_rad(Role.LOWER, 0, 0, 3, 0) == pytest.approx(math.pi / 2)
    assert heading.valley_direction_rad(Role.MIDDLE, 0, 0, 0, 5) is None


def run_auto(plan: HeadingPlan, ways: list[float], role: Role = Role.LOWER) -> list[HeadingEpoch]:
    """Feed one extreme UAV border points that show the valley running ``ways[k]`` at step k."""
    s = heading.initial_state(plan)
    out = []
    for k, way in enumerate(ways):
        # The border lies 90 degrees to the right of UAV n's way (to the left of UAV 1's).
        side = way + int(role) * math.pi / 2
        point = (4 * math.cos(side), 4 * math.sin(side))
        s = heading.decide(s, plan, uav=6, role=role, step=k, x_m=0.0, y_m=0.0, own_border=point)
        out.append(s.agreed)
    return out


def test_auto_proposes_a_turn_that_lasts_and_ignores_a_blip() -> None:
    plan = HeadingPlan(HeadingMode.AUTO, turn_threshold_rad=math.radians(40), confirm_steps=4, cooldown_steps=10)
    blip = run_auto(plan, [0.0] * 5 + [math.radians(80)] * 3 + [0.0] * 5)
    assert blip[-1].epoch == 0
    turn = run_auto(plan, [0.0] * 5 + [math.radians(80)] * 6)
    first = next(k for k, e in enumerate(turn) if e.epoch == 1)
    assert first == 5 + plan.confirm_steps - 1
    assert turn[-1] == HeadingEpoch(1, pytest.approx(math.radians(80)), 6)


def test_auto_changes_by_at_most_max_change() -> None:
    plan = HeadingPlan(HeadingMode.AUTO, confirm_steps=1, max_change_rad=math.pi / 4)
    got = run_auto(plan, [math.radians(170)] * 2)
    assert got[-1].heading_rad == pytest.approx(math.pi / 4)


def test_auto_does_not_turn_back_soon_after_a_change() -> None:
    """The outer UAV of a U-turn still reads the last leg after the inner one has turned the swarm."""
    plan = HeadingPlan(HeadingMode.AUTO, confirm_steps=2, cooldown_steps=5, reverse_after_steps=50)
    ahead = [math.radians(90)] * 3  # the swarm turns to 90 degrees
    back = [0.0] * 60  # this UAV reads the old way for a long time
    got = run_auto(plan, ahead + back)
    changes = [k for k in range(1, len(got)) if got[k].epoch != got[k - 1].epoch]
    assert len(changes) == 2
    assert changes[1] - changes[0] >= plan.reverse_after_steps
    # A further turn the same way is allowed after the (short) cooldown.
    same = run_auto(plan, ahead + [math.radians(180)] * 10)
    assert same[-1].epoch == 2 and abs(heading.wrap_angle(same[-1].heading_rad - math.pi)) < 1e-9


def test_a_vehicle_turns_toward_a_heading_by_at_most_its_limit_the_short_way() -> None:
    assert heading.turned_toward(0.0, 0.3, 0.5) == pytest.approx(0.3)
    assert heading.turned_toward(0.0, 1.2, 0.5) == pytest.approx(0.5)
    assert heading.turned_toward(0.0, -1.2, 0.5) == pytest.approx(-0.5)
    # Across +-pi the short way: from 3.0 to -3.0 is +0.28 rad, not -6.
    assert heading.turned_toward(3.0, -3.0, 0.1) == pytest.approx(heading.wrap_angle(3.1))
    assert heading.turned_toward(1.0, 2.0, 0.0) == pytest.approx(1.0)
    # One implementation: the controller's judgement of a turn is the stub's and the engine's flight of it, bit
    # for bit (swarm.core.dynamics.turned).
    rng = np.random.default_rng(7)
    h, d = rng.uniform(-4.0, 4.0, 200), rng.uniform(-4.0, 4.0, 200)
    flown = dynamics.turned(h, d, 0.7)
    assert [heading.turned_toward(float(a), float(b), 0.7) for a, b in zip(h, d, strict=True)] == flown.tolist()


def test_one_wrap_convention_everywhere_minus_pi_in_pi_out() -> None:
    # [-pi, pi): geometry.wrap for arrays, heading.wrap_angle for one float, the same numbers bit for bit.
    angles = np.array([math.pi, -math.pi, 3 * math.pi, -3 * math.pi, 0.0, 1.0, -1.0, 7.5, -7.5, 1e-17])
    wrapped = wrap(angles)
    assert wrapped[0] == -math.pi and wrapped[1] == -math.pi and np.all((wrapped >= -math.pi) & (wrapped < math.pi))
    assert [heading.wrap_angle(float(a)) for a in angles] == wrapped.tolist()
    # The frame's commands too: a heading of pi is flown as -pi.
    cmd = heading.command_from_frame(Command(np.array([math.pi / 2]), np.array([1.0])), np.array([math.pi / 2]))
    assert cmd.heading_rad[0] == -math.pi

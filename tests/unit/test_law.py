from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from swarm.core import law
from swarm.core.law import Command, CruiseDirection, LawParams, OwnBorderTerm, Role, Timing

P = LawParams(
    spacing_m=5.0,
    repulsion_radius_m=3.5,
    speed_min_m_s=0.5,
    speed_max_m_s=2.5,
    cruise_speed_x_m_s=1.2,
    max_turn_rad=math.pi / 4,
)


def one(
    role: Role, heading: float = 0.0, speed: float = 1.0, x: float = 0.0, y: float = 0.0, **kw: object
) -> law.Observation:
    return law.observe(x_m=[x], y_m=[y], heading_rad=[heading], speed_m_s=[speed], role=[int(role)], **kw)


def turn_and_speed(obs: law.Observation, params: LawParams = P) -> tuple[float, float]:
    cmd = law.step(obs, params)
    return float(cmd.heading_rad[0] - obs.heading_rad[0]), float(cmd.speed_m_s[0])


# -- properties -------------------------------------------------------------------------------

anything = st.floats(allow_nan=True, allow_infinity=True, width=64)
sane = st.floats(-1e6, 1e6)


@st.composite
def observations(draw: st.DrawFn) -> tuple[law.Observation, LawParams]:
    n = draw(st.integers(1, 7))
    m = draw(st.integers(0, 12))
    values = st.one_of(anything, sane, sane, sane)
    arr = lambda k: draw(hnp.arrays(np.float64, k, elements=values))  # noqa: E731
    v_min = draw(st.floats(0.0, 3.0))
    params = LawParams(
        spacing_m=draw(st.floats(0.1, 50)),
        repulsion_radius_m=draw(st.floats(0.1, 20)),
        speed_min_m_s=v_min,
        speed_max_m_s=v_min + draw(st.floats(0.01, 10)),
        cruise_speed_x_m_s=draw(st.floats(0.01, 5)),
        max_turn_rad=draw(st.floats(0.01, math.pi / 2 - 0.01)),
        sync_gain_per_s=draw(st.floats(0, 5)),
        spacing_factor=draw(st.floats(0.1, 2)),
        own_border_term=draw(st.sampled_from(OwnBorderTerm)),
        cruise_direction=draw(st.sampled_from(CruiseDirection)),
    )
    obs = law.Observation(
        x_m=arr(n),
        y_m=arr(n),
        heading_rad=arr(n),
        speed_m_s=arr(n),
        role=draw(hnp.arrays(np.int8, n, elements=st.sampled_from([-1, 0, 1]))),
        upper_distance_m=arr(n),
        upper_bearing_rad=arr(n),
        lower_distance_m=arr(n),
        lower_bearing_rad=arr(n),
        prev_x_m=arr(n),
        prev_y_m=arr(n),
        next_x_m=arr(n),
        next_y_m=arr(n),
        partner_x_m=arr(n),
        uav_owner=draw(hnp.arrays(np.intp, m, elements=st.integers(-2, n + 1))),
        uav_distance_m=arr(m),
        uav_bearing_rad=arr(m),
    )
    return obs, params


@settings(max_examples=400, deadline=None)
@given(observations())
def test_command_is_always_within_the_limits(case: tuple[law.Observation, LawParams]) -> None:
    obs, p = case
    cmd = law.step(obs, p)
    assert cmd.speed_m_s.shape == cmd.heading_rad.shape == (obs.size,)
    assert np.all(cmd.speed_m_s >= p.speed_min_m_s) and np.all(cmd.speed_m_s <= p.speed_max_m_s)
    assert np.all(np.abs(cmd.heading_rad) <= math.pi / 2)
    start = obs.heading_rad
    ok = np.isfinite(start) & (np.abs(start) <= math.pi / 2)
    assert np.all(np.abs(cmd.heading_rad[ok] - start[ok]) <= p.max_turn_rad + 1e-12)
    again = law.step(obs, p)
    np.testing.assert_array_equal(again.heading_rad, cmd.heading_rad)
    np.testing.assert_array_equal(again.speed_m_s, cmd.speed_m_s)


@settings(max_examples=200, deadline=None)
@given(st.integers(1, 6), st.integers(0, 2**31 - 1))
def test_a_batch_is_the_same_as_its_uavs_one_by_one(n: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    x, y = rng.uniform(-10, 10, n), rng.uniform(-10, 10, n)
    kw = {
        "heading_rad": rng.uniform(-1.5, 1.5, n),
        "speed_m_s": rng.uniform(0.5, 2.5, n),
        "role": law.roles(n),
        "upper_x_m": x + rng.uniform(-5, 5, n),
        "upper_y_m": y + rng.uniform(0, 6, n),
        "lower_x_m": np.where(rng.random(n) < 0.5, np.nan, x + 1.0),
        "lower_y_m": y - 2.0,
        "prev_x_m": x - 3,
        "prev_y_m": y + 4,
        "next_x_m": x + 1,
        "next_y_m": y - 4,
    }
    batch = law.step(law.observe(x_m=x, y_m=y, **kw), P)
    for i in range(n):
        single = law.step(
            law.observe(x_m=x[i : i + 1], y_m=y[i : i + 1], **{k: v[i : i + 1] for k, v in kw.items()}), P
        )
        assert single.heading_rad[0] == pytest.approx(batch.heading_rad[i], abs=1e-12)
        assert single.speed_m_s[0] == pytest.approx(batch.speed_m_s[i], abs=1e-12)


# -- the operators ------------------------------------------------------------------------------


def test_delta_sums_polar_pairs() -> None:
    ang, mag = law.polar(np.array([1.0 + 0.0]), np.array([1.0]))
    assert ang[0] == pytest.approx(math.pi / 4) and mag[0] == pytest.approx(math.sqrt(2))
    a, m = law.delta(np.array([math.pi]), np.array([2.0]))
    assert abs(a[0]) == pytest.approx(math.pi) and m[0] == pytest.approx(2.0)


def test_a_zero_sum_keeps_the_heading_even_with_negative_zeros() -> None:
    assert math.atan2(-0.0, -0.0) == pytest.approx(-math.pi)  # why the guard exists
    ang, mag = law.polar(np.array([-0.0, 0.0, np.nan]), np.array([-0.0, -0.0, 1.0]))
    assert ang.tolist() == [0.0, 0.0, 0.0] and mag.tolist() == [0.0, 0.0, 0.0]


def test_clamp_is_operator_t() -> None:
    assert law.clamp(np.array([-3.0, 0.2, 9.0]), -1.0, 1.0).tolist() == [-1.0, 0.2, 1.0]


# -- the extreme UAVs (14) -----------------------------------------------------------------------


def border_above(d: float) -> dict[str, object]:
    return {"upper_x_m": [0.0], "upper_y_m": [d]}


def test_extreme_uav_at_r_m_below_a_straight_border_flies_along_it() -> None:
    turn, speed = turn_and_speed(one(Role.UPPER, speed=1.0, **border_above(3.5)))
    assert turn == pytest.approx(0.0, abs=1e-12)
    assert speed == pytest.approx(0.5 * (1.0 + 1.2))


def test_extreme_uav_springs_to_r_m_from_its_border() -> None:
    far, _ = turn_and_speed(one(Role.UPPER, **border_above(6.0)))
    near, _ = turn_and_speed(one(Role.UPPER, **border_above(1.5)))
    assert far > 0.0 > near  # toward the border when far, away when near


def test_lower_extreme_mirrors_the_upper_one() -> None:
    up, _ = turn_and_speed(one(Role.UPPER, **border_above(6.0)))
    low, _ = turn_and_speed(one(Role.LOWER, lower_x_m=[0.0], lower_y_m=[-6.0]))
    assert low == pytest.approx(-up)


def test_literal_own_border_term_pushes_into_the_border() -> None:
    literal = dataclasses.replace(P, own_border_term=OwnBorderTerm.LITERAL)
    turn, _ = turn_and_speed(one(Role.UPPER, **border_above(1.5)), literal)
    assert turn > 0.0


def test_extreme_uav_ignores_its_own_border_in_the_collision_factor_but_not_the_other() -> None:
    only_lower_close = one(Role.UPPER, lower_x_m=[0.0], lower_y_m=[-1.0])
    turn, _ = turn_and_speed(only_lower_close)
    assert turn > 0.0  # pushed away from the lower border, which it does not follow


def test_extreme_uav_without_its_border_keeps_heading_and_cruises() -> None:
    turn, speed = turn_and_speed(one(Role.LOWER, heading=0.3, speed=2.0))
    assert turn == 0.0
    assert speed == pytest.approx(0.5 * (2.0 + 1.2 / math.cos(0.3)))


def test_sync_gain_speeds_up_the_extreme_uav_that_is_behind() -> None:
    synced = dataclasses.replace(P, sync_gain_per_s=0.1)
    _, plain = turn_and_speed(one(Role.UPPER, partner_x_m=[10.0], **border_above(3.5)))
    _, catching_up = turn_and_speed(one(Role.UPPER, partner_x_m=[10.0], **border_above(3.5)), synced)
    assert catching_up == pytest.approx(plain + 1.0)


# -- the middle UAVs (15) ------------------------------------------------------------------------


def middle(y: float, heading: float = 0.0) -> law.Observation:
    # neighbours at (0, +-10): their midpoint is the origin; R_m / sqrt(2) = 3.54
    return one(Role.MIDDLE, heading=heading, y=y, prev_x_m=[0.0], prev_y_m=[10.0], next_x_m=[0.0], next_y_m=[-10.0])


def test_middle_uav_holds_r_m_over_sqrt2_from_its_neighbours_midpoint() -> None:
    pulled, _ = turn_and_speed(middle(6.0))
    pushed, _ = turn_and_speed(middle(2.0))
    resting, speed = turn_and_speed(middle(5.0 / math.sqrt(2)))
    assert pulled < 0.0 < pushed
    assert resting == pytest.approx(0.0, abs=1e-12)
    assert speed == pytest.approx(1.2)


def test_spacing_factor_moves_the_resting_place() -> None:
    wide = dataclasses.replace(P, spacing_factor=1.0)
    turn, _ = turn_and_speed(middle(5.0 / math.sqrt(2)), wide)
    assert turn > 0.0  # 3.54 < 5: pushed further out


def test_cruise_direction_valley_x_steers_back_to_the_valley_axis() -> None:
    along = dataclasses.replace(P, cruise_direction=CruiseDirection.VALLEY_X)
    obs = one(Role.MIDDLE, heading=0.5)
    assert turn_and_speed(obs)[0] == pytest.approx(0.0, abs=1e-12)
    assert turn_and_speed(obs, along)[0] == pytest.approx(-0.5)


def test_collision_factor_turns_away_from_a_close_uav() -> None:
    obs = one(Role.MIDDLE, uav_owner=[0], uav_x_m=[1.5], uav_y_m=[1.5])  # front-left, 2.1 m
    assert turn_and_speed(obs)[0] < 0.0
    far = one(Role.MIDDLE, uav_owner=[0], uav_x_m=[3.0], uav_y_m=[3.0])  # 4.2 m > r_m: no effect
    assert turn_and_speed(far)[0] == 0.0


def test_middle_speed_is_projected_resultant_over_turn_cosine() -> None:
    fast = dataclasses.replace(P, speed_max_m_s=5.0)
    behind = one(Role.MIDDLE, uav_owner=[0], uav_x_m=[-1.0], uav_y_m=[0.0])  # pushed forward by 2.5
    turn, speed = turn_and_speed(behind, fast)
    assert turn == pytest.approx(0.0, abs=1e-12) and speed == pytest.approx(1.2 + 2.5)
    assert turn_and_speed(behind)[1] == P.speed_max_m_s
    # a resultant at 60 degrees, turned by the full 45: speed |d| cos(60) / cos(45)
    side = one(Role.MIDDLE, uav_owner=[0], uav_x_m=[0.0], uav_y_m=[-3.5 + 1.2 * math.sqrt(3)], **{})
    turn, speed = turn_and_speed(side, fast)
    assert turn == pytest.approx(math.pi / 4)
    assert speed == pytest.approx(2.4 * 0.5 / math.cos(math.pi / 4))


def test_timing_picks_the_command_flown() -> None:
    old, new = Command(np.array([0.1]), np.array([1.0])), Command(np.array([0.2]), np.array([2.0]))
    assert law.flown(old, new, P) is new
    assert law.flown(old, new, dataclasses.replace(P, timing=Timing.DELAYED)) is old


def test_roles() -> None:
    assert law.roles(2).tolist() == [1, -1]
    assert law.roles(5).tolist() == [1, 0, 0, 0, -1]


def test_a_resultant_nearly_straight_behind_turns_left_whatever_the_noise() -> None:
    # Pulled back toward the neighbours' midpoint harder than cruise pushes forward: the resultant
    # points backward, a centimetre to either side.
    for dy in (-0.01, 0.0, 0.01):
        obs = one(Role.MIDDLE, prev_x_m=[-5.0], prev_y_m=[5.0 + dy], next_x_m=[-5.0], next_y_m=[-5.0 + dy])
        assert turn_and_speed(obs)[0] == pytest.approx(P.max_turn_rad)
    exact = dataclasses.replace(P, reverse_deadband_rad=0.0)
    obs = one(Role.MIDDLE, prev_x_m=[-5.0], prev_y_m=[4.99], next_x_m=[-5.0], next_y_m=[-5.01])
    assert turn_and_speed(obs, exact)[0] == pytest.approx(-P.max_turn_rad)  # atan2 alone turns right

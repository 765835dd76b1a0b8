"""Wind in the stub: the pure gust and drift functions, the world's seeded gusts (the same seed gives the same
ground truth, byte for byte), and the mission's ``faults.wind`` section."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot_stub.truth import TruthLog
from autopilot_stub.vehicle import CopterMode
from autopilot_stub.world import World, WorldConfig
from swarm.core import dynamics
from swarm.core.wind import Wind, seed_sequence
from swarm.mission import loader as mission
from swarm.mission.loader import Mission, MissionError
from tests.conftest import MISSIONS

M = mavlink


def test_wind_velocity_is_the_mean_plus_a_gaussian_gust_of_sigma_per_axis() -> None:
    rng = np.random.default_rng(1)
    wx, wy = dynamics.wind_velocity(rng, 200_000, 0.3, 1.0, -2.0)
    assert wx.shape == wy.shape == (200_000,)
    assert abs(wx.mean() - 1.0) < 0.003 and abs(wy.mean() + 2.0) < 0.003
    assert abs(wx.std() - 0.3) < 0.003 and abs(wy.std() - 0.3) < 0.003
    assert abs(np.corrcoef(wx, wy)[0, 1]) < 0.01  # independent axes
    # The generator passed in decides everything: the same state, the same gusts.
    a = dynamics.wind_velocity(np.random.default_rng(5), 6, 0.1)
    b = dynamics.wind_velocity(np.random.default_rng(5), 6, 0.1)
    c = dynamics.wind_velocity(np.random.default_rng(6), 6, 0.1)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert not np.array_equal(a[0], c[0])
    # Sigma 0 is the mean exactly, and still draws (the next step's gust does not depend on sigma).
    r0, r1 = np.random.default_rng(9), np.random.default_rng(9)
    still = dynamics.wind_velocity(r0, 3, 0.0, 0.5, 0.0)
    dynamics.wind_velocity(r1, 3, 0.2)
    assert still[0].tolist() == [0.5] * 3 and still[1].tolist() == [0.0] * 3
    assert r0.random() == r1.random()


def test_drift_carries_only_vehicles_in_the_air_flying_velocity_commands() -> None:
    s = dynamics.state_of(
        np.array([0.0, 10.0, 20.0, 30.0]),
        np.array([1.0, 2.0, 3.0, 4.0]),
        np.array([0.1, 0.2, 0.3, 0.4]),
        speed_m_s=np.array([1.0, 0.0, 2.0, 1.0]),
        alt_m=np.array([10.0, 0.0, 0.5, 10.0]),
    )
    carried = np.array([True, True, True, False])
    out = dynamics.drift(s, np.array([0.4, 0.4, -0.2, 1.0]), np.array([0.0, 1.0, 0.6, 1.0]), 0.5, carried)
    assert out.x_m.tolist() == [0.2, 10.0, 19.9, 30.0]  # the second is on the ground, the last holds
    assert out.y_m.tolist() == [1.0, 2.0, 3.3, 4.0]
    for name in ("heading_rad", "speed_m_s", "alt_m", "climb_m_s"):
        assert np.array_equal(getattr(out, name), getattr(s, name))
    assert s.x_m.tolist() == [0.0, 10.0, 20.0, 30.0]  # pure: the input is untouched


def test_only_velocity_commands_are_carried(regular: Mission) -> None:
    p = regular.law
    limits = dynamics.Limits(p.speed_min_m_s, p.speed_max_m_s, p.max_turn_rad, regular.period_s)
    sp = dynamics.velocity_setpoint(np.array([1.0, 0.0, 0.005, math.nan, 1.0]), np.array([0.0, 0.0, 0.0, 0.0, 0.0]))
    sp.motion[4] = dynamics.Motion.HOLD
    # a command, a zero (hold), below 1 cm/s (hold), NaN (hold), a hover
    assert dynamics.velocity_flight(sp, limits).tolist() == [True, False, False, False, False]


def _fly(m: Mission, tmp: Path, wind: Wind | None, seed: int, steps: int = 40, hover: int = 2) -> bytes:
    """One vehicle brought up, hovered for ``hover`` steps, then flown in whole steps (as in lockstep) by a
    deterministic client; the world's truth.csv."""
    truth = TruthLog(tmp / "truth.csv", None)
    world = World(m, WorldConfig(2, {"STUB_READY_S": 0.0}, wind=wind, wind_seed=seed), lambda *_: None, truth)
    client = M.MAVLink(None, srcSystem=255, srcComponent=190)
    opened = False

    def tx(msg: Any) -> None:
        nonlocal opened
        world.receive(0, 1, msg.pack(client), decoder=1, datagram=True, new_link=not opened)
        opened = True

    def cmd(command: int, *p: float) -> None:
        tx(M.MAVLink_command_long_message(1, 1, command, 0, *[*p, *[0.0] * (7 - len(p))]))

    tx(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3))
    cmd(M.MAV_CMD_DO_SET_MODE, 1, CopterMode.GUIDED)
    cmd(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    cmd(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 10)
    for _ in range(round(5.0 / (world.tick_us / 1e6))):  # the climb, in fine ticks
        world.advance(world.tick_us)
    assert world.vehicles[0].landed_state == M.MAV_LANDED_STATE_IN_AIR
    for k in range(-hover, steps):
        vn = 1.0 if 0 <= k < steps // 2 else 0.0  # fly on, then hover (which holds against the wind)
        tx(
            M.MAVLink_set_position_target_local_ned_message(
                world.now_us // 1000, 1, 1, M.MAV_FRAME_LOCAL_NED, 2503, 0, 0, 0, vn, 0, 0, 0, 0, 0, 0, 0
            )
        )
        world.advance(world.period_us)
    world.close("test")
    return (tmp / "truth.csv").read_bytes()


def test_the_same_seed_gives_the_same_truth_byte_for_byte(regular: Mission, tmp_path: Path) -> None:
    dirs = [tmp_path / d for d in ("a", "b", "c", "calm", "zero")]
    gusty = Wind(sigma_m_s=0.2, mean_north_m_s=0.1, mean_east_m_s=-0.05)
    a = _fly(regular, dirs[0], gusty, seed=3)
    b = _fly(regular, dirs[1], gusty, seed=3)
    c = _fly(regular, dirs[2], gusty, seed=4)
    calm = _fly(regular, dirs[3], None, seed=3)
    zero = _fly(regular, dirs[4], Wind(sigma_m_s=0.0), seed=3)
    assert a == b
    assert a != c and a != calm
    assert zero == calm  # sigma 0 (no mean) is no wind at all
    # Only the flown, airborne vehicle drifts; the one on the ground stays where it booted.
    assert len(set(_rows(a, 2))) == 1
    ours, theirs = _rows(a, 1), _rows(calm, 1)
    assert len(set(ours[-10:])) == 1  # hovering: held against the wind
    assert ours[-1] != theirs[-1] and ours[-1][1] != theirs[-1][1]  # carried off model (3)'s path, across it too


def _rows(truth: bytes, uav: int) -> list[tuple[str, ...]]:
    """One UAV's (x, y, heading, speed) at every step, as written."""
    rows = [ln.split(",") for ln in truth.decode().splitlines()[1:]]
    return [tuple(r[3:]) for r in rows if r[2] == str(uav)]


def test_a_flight_that_starts_later_meets_the_same_wind(regular: Mission, tmp_path: Path) -> None:
    """Each vehicle's k-th step of velocity flight gets the same gust whenever it comes: a law that starts
    some steps later (a bring-up's timing follows the wall clock) flies the same path."""
    gusty = Wind(sigma_m_s=0.2)
    early = _rows(_fly(regular, tmp_path / "early", gusty, seed=3, hover=2), 1)
    late = _rows(_fly(regular, tmp_path / "late", gusty, seed=3, hover=7), 1)
    assert len(late) == len(early) + 5
    assert early[-40:] == late[-40:] and early[-41] == late[-41]  # every flown step, and where it began
    assert len(set(early[-41:-19])) == 22  # it did fly


def test_faults_wind_in_the_mission(tmp_path: Path) -> None:
    base = yaml.safe_load((MISSIONS / "regular.yaml").read_text())

    def load(faults: object) -> Mission:
        return mission.from_dict({**base, "faults": faults}, "w.yaml")

    m = load({"seed": 4, "wind": {"sigma_m_s": 0.1, "mean_north_m_s": 0.5}})
    assert m.wind == Wind(0.1, 0.5, 0.0) and m.fault_seed == 4
    assert load({"wind": {"sigma_m_s": 0}}).wind is None  # no wind is no wind
    assert mission.load(MISSIONS / "regular.yaml").wind is None
    for wind, message in (
        ({"sigma_m_s": -1}, "w.yaml: faults.wind.sigma_m_s: expected a speed >= 0 (m/s), got the number -1"),
        ({"sigma_m_s": "strong"}, "w.yaml: faults.wind.sigma_m_s: expected a speed >= 0 (m/s), got the string"),
        ({"mean_north_m_s": True}, "w.yaml: faults.wind.mean_north_m_s: expected a speed (m/s, towards north)"),
        ({"sigma": 0.1}, "w.yaml: faults.wind.sigma: unknown key"),
        ([0.1], "w.yaml: faults.wind: expected a mapping of keys, got a list of 1 items"),
    ):
        with pytest.raises(MissionError) as err:
            load({"wind": wind})
        assert str(err.value).startswith(message), str(err.value)


def test_the_seed_sequence_separates_vehicles_and_wind_from_other_faults() -> None:
    draws = {np.random.default_rng(seed_sequence(s, i)).random() for s in (1, 2) for i in (0, 1)}
    assert len(draws) == 4
    assert np.random.default_rng(seed_sequence(1, 0)).random() != np.random.default_rng(1).random()

"""A copter, not model (3): the velocity loop (dynamics.fly) and its ArduPilot preset, the GPS noise
(swarm.core.gps), their mission keys, the world flying them, and the fit tool on the recorded response."""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot_stub.truth import TruthLog
from autopilot_stub.vehicle import CopterMode
from autopilot_stub.world import World, WorldConfig
from swarm.core import dynamics, frames, gps
from swarm.core.dynamics import ARDUCOPTER, Limits, Motion, Setpoint, State, VelocityLoop
from swarm.core.gps import GpsNoise
from swarm.core.wind import Wind
from swarm.mission import loader as mission
from swarm.mission.loader import Mission, MissionError
from tests.conftest import MISSIONS, ROOT

sys.path.insert(0, str(ROOT / "tools"))
import fit_velocity_loop

M = mavlink
LIM = Limits(speed_min_m_s=0.5, speed_max_m_s=2.5, max_turn_rad=math.pi / 4, period_s=0.5)
DT = 0.05


def hover(n: int = 1, loop: VelocityLoop = ARDUCOPTER) -> State:
    s = dynamics.state_of(np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n), np.full(n, 10.0))
    return dataclasses.replace(s, copter=dynamics.copter_of(s, loop))


def fly(
    s: State,
    vx: float,
    vy: float,
    seconds: float,
    loop: VelocityLoop = ARDUCOPTER,
    wind: tuple[float, float] = (0, 0),
    dt: float = DT,
) -> tuple[State, np.ndarray]:
    """Fly one command for ``seconds`` in ticks of ``dt``; the state and the flown velocity after each tick."""
    n = s.x_m.size
    sp = dynamics.velocity_setpoint(np.full(n, vx), np.full(n, vy))
    vel = []
    for _ in range(round(seconds / dt)):
        s = dynamics.fly(s, sp, np.full(n, wind[0]), np.full(n, wind[1]), dt, LIM, loop)
        assert s.copter is not None
        vel.append(s.copter.vel_m_s.copy())
    return s, np.array(vel)


def test_a_step_is_reached_with_the_acceleration_limit_and_the_fitted_rise_time() -> None:
    _, v = fly(hover(), 1.2, 0.0, 10.0)
    t = DT * np.arange(1, len(v) + 1)
    # ArduPilot 4.5.7 SITL: 63 % after 0.75 s, 90 % after 1.30 s (tools/fit_velocity_loop.py on the recording).
    assert 0.7 <= t[np.argmax(v[:, 0, 0] >= 0.63 * 1.2)] <= 0.8
    assert 1.2 <= t[np.argmax(v[:, 0, 0] >= 0.9 * 1.2)] <= 1.35
    assert abs(v[-1, 0, 0] - 1.2) < 5e-3 and abs(v[-1, 0, 1]) < 1e-12  # a slow tail, as ArduPilot's
    for loop in (ARDUCOPTER, dataclasses.replace(ARDUCOPTER, accel_max_m_s2=1.0)):
        _, v = fly(hover(), 2.5, 0.0, 8.0, loop)
        accel = np.diff(v[:, 0, 0]) / DT
        limit = float(np.asarray(loop.accel_max_m_s2))
        # The shaper's limit binds on a large step; the controller's corrections add a little on top.
        assert limit <= accel.max() <= 1.1 * limit, accel.max()
    # The shaper's own path keeps both limits exactly.
    s, path = hover(), []
    sp = dynamics.velocity_setpoint(np.full(1, 2.5), np.zeros(1))
    for _ in range(100):
        s = dynamics.fly(s, sp, np.zeros(1), np.zeros(1), ARDUCOPTER.substep_s, LIM, ARDUCOPTER)
        assert s.copter is not None
        path.append(s.copter.path_accel_m_s2[0, 0])
    assert max(path) == pytest.approx(float(np.asarray(ARDUCOPTER.accel_max_m_s2)), rel=1e-9)
    jerk = np.diff([0.0, *path]) / ARDUCOPTER.substep_s
    assert jerk.max() == pytest.approx(float(np.asarray(ARDUCOPTER.jerk_max_m_s3)), rel=1e-9)


def test_the_velocity_turns_without_a_turn_limit_and_the_yaw_at_its_rate() -> None:
    s, _ = fly(hover(), 1.0, 0.0, 5.0)
    s, v = fly(s, 0.0, 1.0, 6.0)  # a right angle: model (3) would need two periods at pi/4 and keep the speed
    assert np.allclose(v[-1, 0], [0.0, 1.0], atol=0.01)
    speed = np.hypot(v[:, 0, 0], v[:, 0, 1])
    assert speed.min() < 0.8  # it cuts the corner: the velocity vector moves straight to the new one
    rate = float(np.asarray(ARDUCOPTER.yaw_rate_max_rad_s))
    assert s.heading_rad[0] == math.pi / 2  # the yaw reached the command's direction exactly ...
    t, _ = fly(dataclasses.replace(s, heading_rad=np.zeros(1)), 0.0, 1.0, DT)
    assert math.isclose(t.heading_rad[0], rate * DT, rel_tol=1e-12)  # ... at its rate


def test_a_steady_wind_is_rejected_in_steady_state_and_gusts_only_in_part() -> None:
    calm, _ = fly(hover(), 1.0, 0.0, 40.0, dt=0.5)
    windy, v = fly(hover(), 1.0, 0.0, 40.0, wind=(0.0, 1.0), dt=0.5)  # 1 m/s across: model (3) would drift 40 m
    assert np.allclose(v[-1, 0], [1.0, 0.0], atol=1e-6)
    assert abs(windy.y_m[0] - calm.y_m[0]) < 1e-3 and abs(windy.x_m[0] - calm.x_m[0]) < 1e-3  # back on its track
    assert 0.05 < np.abs(v[:, 0, 1]).max() < 0.5  # it was pushed while the integrator caught up
    # Gusts of 0.3 m/s per period: the flown velocity errs by less than the gusts, but errs.
    rng = np.random.default_rng(1)
    s = fly(hover(), 1.0, 0.0, 5.0)[0]
    errors = []
    for _ in range(200):
        gx, gy = dynamics.wind_velocity(rng, 1, 0.3)
        s = dynamics.fly(s, dynamics.velocity_setpoint(np.ones(1), np.zeros(1)), gx, gy, 0.5, LIM, ARDUCOPTER)
        assert s.copter is not None
        errors.append(s.copter.vel_m_s[0] - [1.0, 0.0])
    rms = float(np.sqrt(np.mean(np.square(errors))))
    assert 0.005 < rms < 0.3 / 2, rms


def test_a_hold_brakes_through_the_loop_and_a_hover_does_not_move() -> None:
    s, _ = fly(hover(), 2.0, 0.0, 5.0)
    x = float(s.x_m[0])
    held, v = fly(s, 0.0, 0.0, 10.0)  # below hold_below_m_s: a zero velocity
    assert np.all(np.diff(np.hypot(v[:5, 0, 0], v[:5, 0, 1])) < 0)  # slowing down, gradually
    assert 0.5 < held.x_m[0] - x < 2.0 and held.speed_m_s[0] < 0.01
    still, _ = fly(hover(), 0.0, 0.0, 5.0)  # the bring-up's hover: not a micrometre
    assert still.x_m[0] == 0.0 and still.y_m[0] == 0.0 and still.speed_m_s[0] == 0.0
    s, _ = fly(s, 0.2, 0.0, 15.0)  # below v_min (the safety filter's): flown as commanded
    assert math.isclose(s.speed_m_s[0], 0.2, rel_tol=0.01)


def test_rtl_and_the_ground_are_model_3_and_the_loop_restarts_from_them() -> None:
    s, _ = fly(hover(), 1.0, 0.0, 3.0)
    go = Setpoint(
        motion=np.array([Motion.GOTO], dtype=np.int8),
        vel_x_m_s=np.zeros(1),
        vel_y_m_s=np.zeros(1),
        climb_m_s=np.zeros(1),
        target_x_m=np.array([-5.0]),
        target_y_m=np.array([3.0]),
        target_alt_m=np.full(1, np.nan),
    )
    for _ in range(400):
        s = dynamics.fly(s, go, np.zeros(1), np.zeros(1), DT, LIM, ARDUCOPTER)
    assert math.hypot(s.x_m[0] + 5.0, s.y_m[0] - 3.0) <= LIM.arrive_m and s.speed_m_s[0] == 0.0  # lands then
    assert s.copter is not None and np.all(s.copter.vel_m_s == 0.0)
    ground = dataclasses.replace(go, motion=np.array([Motion.GROUND], dtype=np.int8))
    s = dynamics.fly(fly(hover(), 1.0, 0.0, 3.0)[0], ground, np.zeros(1), np.zeros(1), DT, LIM, ARDUCOPTER)
    assert s.alt_m[0] == 0.0 and s.speed_m_s[0] == 0.0 and s.copter is not None and np.all(s.copter.integral_m_s2 == 0)


def test_vehicles_and_steps_are_flown_independently() -> None:
    """Per-vehicle parameters fly as each alone, bit for bit; one whole step as its ticks (lockstep = fine ticks)."""
    loops = [ARDUCOPTER, dataclasses.replace(ARDUCOPTER, accel_max_m_s2=1.0, time_constant_s=0.0)]
    both = dataclasses.replace(ARDUCOPTER, accel_max_m_s2=np.array([2.11, 1.0]), time_constant_s=np.array([0.108, 0.0]))
    together = fly(hover(2, both), 1.5, -0.5, 3.0, both)[0]
    for i, loop in enumerate(loops):
        alone = fly(hover(1, loop), 1.5, -0.5, 3.0, loop)[0]
        assert together.x_m[i] == alone.x_m[0] and together.y_m[i] == alone.y_m[0]
    sp = dynamics.velocity_setpoint(np.array([1.2]), np.array([0.3]))
    whole, ticks = hover(), hover()
    for _ in range(4):
        whole = dynamics.fly(whole, sp, np.zeros(1), np.zeros(1), 0.5, LIM, ARDUCOPTER)
        for _ in range(10):
            ticks = dynamics.fly(ticks, sp, np.zeros(1), np.zeros(1), 0.05, LIM, ARDUCOPTER)
    assert whole.x_m[0] == ticks.x_m[0] and whole.y_m[0] == ticks.y_m[0]


wild = st.floats(allow_nan=True, allow_infinity=True, width=64)
FLYING = fly(hover(), 1.0, 0.5, 1.0)[0]


@settings(max_examples=200, deadline=None)
@given(wild, wild, st.sampled_from(list(Motion)), wild, wild, st.floats(0.001, 2.0))
def test_any_setpoint_gives_a_finite_state(
    vx: float, vy: float, motion: Motion, tx: float, wx: float, dt: float
) -> None:
    s = FLYING
    sp = Setpoint(
        motion=np.array([int(motion)], dtype=np.int8),
        vel_x_m_s=np.array([vx]),
        vel_y_m_s=np.array([vy]),
        climb_m_s=np.array([vx]),
        target_x_m=np.array([tx]),
        target_y_m=np.array([0.0]),
        target_alt_m=np.array([tx]),
    )
    wind = np.array([wx if math.isfinite(wx) and abs(wx) < 50 else 0.0])
    out = dynamics.fly(s, sp, wind, np.zeros(1), dt, LIM, ARDUCOPTER)
    assert out.copter is not None
    values = [out.x_m, out.y_m, out.heading_rad, out.speed_m_s, out.alt_m, *dataclasses.astuple(out.copter)]
    assert all(np.all(np.isfinite(a)) for a in values)
    # The loop may overshoot a little, not run away, in a wind it has the lean to fight with room to spare (a
    # drag of at most half the lean angle's acceleration: 11.8 m/s for the fitted copter). Near its authority
    # (24 m/s) a gust carries it off for a while, as it would a real one: Hypothesis found 3.56 m/s at 24 m/s.
    if 2.0 * abs(float(wind[0])) * float(ARDUCOPTER.drag_per_s) <= float(ARDUCOPTER.lean_accel_max_m_s2):
        assert out.speed_m_s[0] <= LIM.speed_max_m_s + 1.0


def test_model_3_flies_a_command_below_v_min() -> None:
    s = dynamics.state_of(np.zeros(1), np.zeros(1), np.zeros(1), np.ones(1), np.full(1, 10.0))
    out = dynamics.step(s, dynamics.velocity_setpoint(np.array([0.2]), np.zeros(1)), LIM.period_s, LIM)
    assert out.speed_m_s[0] == 0.2 and out.x_m[0] == 0.2 * LIM.period_s


# -- GPS noise -----------------------------------------------------------------------------------


def draws(noise: GpsNoise, n: int, periods: int, seed: int = 1) -> np.ndarray:
    rngs = [np.random.default_rng(gps.seed_sequence(seed, i)) for i in range(n)]
    e = gps.no_error(n)
    out = []
    for _ in range(periods):
        e = gps.advance(e, rngs, np.ones(n, dtype=bool), 0.5, noise)
        out.append(np.stack([e.offset_x_m, e.offset_y_m, e.bias_x_m]))
    return np.array(out)  # (periods, 3, n)


def test_gps_noise_has_the_stated_sigmas() -> None:
    white = draws(GpsNoise(sigma_m=0.5), 4000, 3)
    assert abs(white[:, :2].std() - 0.5) < 0.01 and abs(white[:, :2].mean()) < 0.01
    assert abs(np.corrcoef(white[0, 0], white[1, 0])[0, 1]) < 0.05  # white: nothing carries over
    biased = draws(GpsNoise(sigma_m=0.0, bias_sigma_m=2.0, bias_time_constant_s=10.0), 4000, 21)
    # A first-order Gauss-Markov process, stationary from the first draw: sigma 2 m at every period ...
    assert abs(biased[0, 0].std() - 2.0) < 0.1 and abs(biased[20, 1].std() - 2.0) < 0.1
    # ... correlated exp(-dt / tau) from one period to the next, exp(-1) over tau.
    assert abs(np.corrcoef(biased[0, 0], biased[1, 0])[0, 1] - math.exp(-0.05)) < 0.01
    assert abs(np.corrcoef(biased[0, 0], biased[20, 0])[0, 1] - math.exp(-1.0)) < 0.05
    both = draws(GpsNoise(sigma_m=0.5, bias_sigma_m=1.0), 4000, 2)
    assert abs(both[1, 0].std() - math.hypot(0.5, 1.0)) < 0.05


def test_gps_noise_repeats_for_a_seed_and_only_drawn_vehicles_change() -> None:
    noise = GpsNoise(sigma_m=0.5, bias_sigma_m=0.3)
    assert np.array_equal(draws(noise, 3, 5), draws(noise, 3, 5))
    assert not np.array_equal(draws(noise, 3, 5), draws(noise, 3, 5, seed=2))
    rngs = [np.random.default_rng(gps.seed_sequence(1, i)) for i in range(3)]
    e = gps.advance(gps.no_error(3), rngs, np.array([True, False, True]), 0.5, noise)
    assert e.offset_x_m[1] == 0.0 and math.isnan(e.bias_x_m[1]) and e.offset_x_m[0] != 0.0
    # Vehicle 3's draws come from its own stream: the same whether vehicle 2 drew or not.
    assert e.offset_x_m[2] == draws(noise, 3, 1)[0, 0, 2]


# -- mission keys --------------------------------------------------------------------------------


def load(**sections: object) -> Mission:
    base = yaml.safe_load((MISSIONS / "regular.yaml").read_text())
    return mission.from_dict({**base, **sections}, "c.yaml")


def test_vehicle_and_gps_keys_load() -> None:
    plain = mission.load(MISSIONS / "regular.yaml")
    assert plain.vehicle is None and plain.gps is None
    assert load(vehicle={"velocity_loop": "none"}).vehicle is None
    m = load(vehicle={"velocity_loop": "arducopter"}, faults={"seed": 3, "gps": {}})
    assert m.vehicle is not None and m.vehicle.velocity_loop == ARDUCOPTER
    assert m.gps == GpsNoise(0.5, 0.0, 60.0) and m.fault_seed == 3
    slow = load(vehicle={"velocity_loop": {"accel_max_m_s2": 1.0}}).vehicle
    assert slow is not None and slow.velocity_loop == dataclasses.replace(ARDUCOPTER, accel_max_m_s2=1.0)
    own = load(vehicle={"velocity_loop": {"preset": "arducopter", "time_constant_s": 0, "drag_per_s": 0.5}}).vehicle
    assert own is not None and (own.velocity_loop.time_constant_s, own.velocity_loop.drag_per_s) == (0.0, 0.5)
    assert load(faults={"gps": {"sigma_m": 0}}).gps is None  # no noise is no noise
    g = load(faults={"gps": {"sigma_m": 0.2, "bias_sigma_m": 1, "bias_time_constant_s": 30}}).gps
    assert g == GpsNoise(0.2, 1.0, 30.0)


@pytest.mark.parametrize(
    ("sections", "message"),
    [
        ({"vehicle": {"velocity_loop": "px4"}}, "c.yaml: vehicle.velocity_loop: expected 'none', one of 'arducopter'"),
        ({"vehicle": {"velocity_loop": 3}}, "c.yaml: vehicle.velocity_loop: expected 'none', one of 'arducopter', or"),
        ({"vehicle": {"loop": "arducopter"}}, "c.yaml: vehicle.loop: unknown key"),
        ({"vehicle": "arducopter"}, "c.yaml: vehicle: expected a mapping of keys, got the string 'arducopter'"),
        (
            {"vehicle": {"velocity_loop": {"accel_max_m_s2": -1}}},
            "c.yaml: vehicle.velocity_loop.accel_max_m_s2: expected a number > 0, got -1.0",
        ),
        (
            {"vehicle": {"velocity_loop": {"drag_per_s": "high"}}},
            "c.yaml: vehicle.velocity_loop.drag_per_s: expected a number, got the string 'high'",
        ),
        ({"vehicle": {"velocity_loop": {"accel": 1}}}, "c.yaml: vehicle.velocity_loop.accel: unknown key"),
        ({"vehicle": {"velocity_loop": {"preset": "px4"}}}, "c.yaml: vehicle.velocity_loop.preset: expected one of"),
        (
            {"vehicle": {"velocity_loop": {"substep_s": 0.5}}},
            "c.yaml: vehicle.velocity_loop.substep_s: expected at most 0.1 s, got 0.5",
        ),
        (
            {"faults": {"gps": {"sigma_m": -0.5}}},
            "c.yaml: faults.gps.sigma_m: expected metres >= 0, got the number -0.5",
        ),
        (
            {"faults": {"gps": {"bias_time_constant_s": 0}}},
            "c.yaml: faults.gps.bias_time_constant_s: expected seconds > 0",
        ),
        ({"faults": {"gps": {"sigma": 1}}}, "c.yaml: faults.gps.sigma: unknown key"),
        ({"faults": {"gps": 0.5}}, "c.yaml: faults.gps: expected a mapping of keys, got the number 0.5"),
    ],
)
def test_bad_vehicle_and_gps_keys_give_clear_errors(sections: dict[str, Any], message: str) -> None:
    with pytest.raises(MissionError) as err:
        load(**sections)
    assert str(err.value).startswith(message), str(err.value)


# -- the world -----------------------------------------------------------------------------------


def _flight(
    m: Mission, tmp: Path, steps: int = 30, seen: list[tuple[float, float]] | None = None
) -> tuple[bytes, list[tuple[float, float]], World]:
    """One vehicle brought up and flown in whole steps by a deterministic client, as in lockstep: the truth and
    the positions the vehicle reported (valley frame) at each step; with ``seen``, where the vehicle on the
    ground is told by ADSB_VEHICLE that the flying one is, at each step."""
    truth = TruthLog(tmp / "truth.csv", None)
    frames_out: list[bytes] = []
    watched: list[bytes] = []
    world = World(
        m,
        WorldConfig(2, {"STUB_READY_S": 0.0}, wind=m.wind, wind_seed=m.fault_seed),
        lambda v, _link, fr: (frames_out if v == 0 else watched).extend(fr),
        truth,
    )
    client = M.MAVLink(None, srcSystem=255, srcComponent=190)
    client.robust_parsing = True
    opened = False
    if seen is not None:
        interval = M.MAVLink_command_long_message(
            2, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_ADSB_VEHICLE, world.period_us, 0, 0, 0, 0, 0
        )
        world.receive(1, 2, interval.pack(client), decoder=2, datagram=True, new_link=True)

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
    for _ in range(round(5.0 / (world.tick_us / 1e6))):
        world.advance(world.tick_us)
    reported: list[tuple[float, float]] = []
    for k in range(steps):
        vn, ve = frames.velocity_ned(m.site, 0.3 * math.sin(0.2 * k), 1.0)
        frames_out.clear()
        tx(
            M.MAVLink_set_position_target_local_ned_message(
                world.now_us // 1000, 1, 1, M.MAV_FRAME_LOCAL_NED, 2503, 0, 0, 0, float(vn), float(ve), 0, 0, 0, 0, 0, 0
            )
        )
        world.advance(world.period_us)
        msgs = [client.parse_char(f) for f in frames_out]
        local = [x for x in msgs if x is not None and x.get_type() == "LOCAL_POSITION_NED"][-1]
        x, y = frames.ned_to_valley(m.site, local.x, local.y)
        reported.append((float(x), float(y)))
        if seen is not None:
            adsb = [a for a in map(client.parse_char, watched) if a is not None and a.get_type() == "ADSB_VEHICLE"]
            watched.clear()
            north, east = frames.geodetic_to_ned(m.site, adsb[-1].lat * 1e-7, adsb[-1].lon * 1e-7)
            ax, ay = frames.ned_to_valley(m.site, north, east)
            seen.append((float(ax), float(ay)))
    world.close("test")
    return (tmp / "truth.csv").read_bytes(), reported, world


def test_the_world_flies_the_copter_repeatably_and_reports_noise_over_the_truth(tmp_path: Path) -> None:
    m = load(
        vehicle={"velocity_loop": "arducopter"},
        faults={
            "seed": 5,
            "wind": {"sigma_m_s": 0.3, "mean_east_m_s": 0.5},
            "gps": {"sigma_m": 0.5, "bias_sigma_m": 0.2},
        },
    )
    a, rep_a, world = _flight(m, tmp_path / "a")
    b, rep_b, _ = _flight(m, tmp_path / "b")
    assert a == b and rep_a == rep_b  # the same seed: the same flight and the same reports, byte for byte
    other, _, _ = _flight(dataclasses.replace(m, fault_seed=6), tmp_path / "c")
    assert other != a
    rows = [ln.split(",") for ln in a.decode().splitlines()[1:]]
    true = np.array([(float(r[3]), float(r[4])) for r in rows if r[2] == "1"])[-len(rep_a) :]
    error = np.array(rep_a) - true
    # The last report is of the last step's truth plus that period's offset (truth has 6 decimals).
    e = world.gps_error
    assert np.allclose(error[-1], [e.offset_x_m[0], e.offset_y_m[0]], atol=2e-6)
    assert 0.2 < float(np.abs(error).mean()) < 1.5 and len({tuple(x) for x in error.round(6)}) == len(error)
    assert e.offset_x_m[1] == 0.0  # the vehicle on the ground drew nothing
    model3, _, _ = _flight(dataclasses.replace(m, vehicle=None, gps=None, wind=None), tmp_path / "d")
    assert model3 != a


def test_others_see_a_vehicle_where_its_gps_puts_it(tmp_path: Path) -> None:
    spec = yaml.safe_load((MISSIONS / "regular.yaml").read_text())
    spec["uavs"][1] = {"x": 2.0, "y": 21.0, "speed": 0.5}  # beside UAV 1's path, within R_s
    spec["faults"] = {"seed": 2, "gps": {"sigma_m": 0.5}}
    m = mission.from_dict({**spec, "vehicle": {"velocity_loop": "arducopter"}}, "near.yaml")
    seen: list[tuple[float, float]] = []
    truth, reported, _ = _flight(m, tmp_path, steps=6, seen=seen)
    # ADSB_VEHICLE carries the position UAV 1 reports of itself (1e-7 degrees: about a centimetre), not the truth.
    assert np.allclose(seen, reported, atol=0.02)
    rows = [ln.split(",") for ln in truth.decode().splitlines()[1:]]
    true = np.array([(float(r[3]), float(r[4])) for r in rows if r[2] == "1"])[-len(seen) :]
    assert np.all(np.hypot(*(np.array(seen) - true).T) > 0.05)


def test_without_a_vehicle_section_the_world_is_model_3(regular: Mission, tmp_path: Path) -> None:
    a, rep, world = _flight(regular, tmp_path / "a", steps=8)
    b, _, _ = _flight(load(vehicle={"velocity_loop": "none"}), tmp_path / "b", steps=8)
    assert a == b and world.state.copter is None
    rows = [ln.split(",") for ln in a.decode().splitlines()[1:]]
    true = np.array([(float(r[3]), float(r[4])) for r in rows if r[2] == "1"])[-len(rep) :]
    assert np.allclose(np.array(rep), true, atol=1e-5)  # reported as they are (float32 on the wire)


# -- the fit tool --------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def recording() -> fit_velocity_loop.Recording:
    # In the repository (tests/data/), so that every clone checks the fit.
    return fit_velocity_loop.read_recording(fit_velocity_loop.EVIDENCE)


def test_the_preset_flies_the_recorded_ardupilot_response(recording: fit_velocity_loop.Recording) -> None:
    model = fit_velocity_loop.simulate(recording, ARDUCOPTER)[0]
    assert fit_velocity_loop.rms_m_s(recording, model) < 0.02  # the fit's figure: 0.0174 m/s
    naive = dataclasses.replace(ARDUCOPTER, accel_max_m_s2=10.0, jerk_max_m_s3=100.0, time_constant_s=0.0)
    assert fit_velocity_loop.rms_m_s(recording, fit_velocity_loop.simulate(recording, naive)[0]) > 0.05
    data, flown = (
        fit_velocity_loop.rise_times(recording, recording.vel_ned_m_s),
        fit_velocity_loop.rise_times(recording, model),
    )
    assert len(data) == 14
    for d, f in zip(data, flown, strict=True):
        assert abs(d.rise_63_s - f.rise_63_s) <= 0.1 and abs(d.rise_90_s - f.rise_90_s) <= 0.2, (d, f)
    assert math.isclose(fit_velocity_loop.max_yaw_rate_rad_s(recording), math.radians(65), rel_tol=0.05)


def test_the_fit_recovers_known_parameters() -> None:
    """A recording the loop itself made, with other parameters: the fit finds them again."""
    t = np.round(np.arange(0.0, 12.0, 0.05), 3)
    setpoint_t = np.arange(0.0, 12.0, 0.5)
    schedule = [(1.2, 0.0), (0.85, 0.85), (2.5, 0.0), (0.0, 0.0)]
    commands = np.array([schedule[int(x // 3)] for x in setpoint_t])
    blank = fit_velocity_loop.Recording(t, np.zeros((t.size, 2)), setpoint_t, commands, np.zeros(0), np.zeros(0))
    truth = dataclasses.replace(ARDUCOPTER, accel_max_m_s2=1.7, jerk_max_m_s3=3.5, time_constant_s=0.08, drag_per_s=0.3)
    made = dataclasses.replace(blank, vel_ned_m_s=fit_velocity_loop.simulate(blank, truth)[0])
    result = fit_velocity_loop.fit(made, ARDUCOPTER)
    for name in fit_velocity_loop.FITTED:
        assert math.isclose(getattr(result.loop, name), getattr(truth, name), rel_tol=1e-3), name
    assert result.rms_m_s < 1e-5


def test_a_bad_recording_is_refused(tmp_path: Path) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("t_s,kind,vn,ve,yaw_rad,n,e\n1.0,setpoint,fast,0,0,,\n")
    with pytest.raises(fit_velocity_loop.RecordingError, match=r"bad.csv:2: expected numbers"):
        fit_velocity_loop.read_recording(bad)
    bad.write_text("t,kind\n")
    with pytest.raises(fit_velocity_loop.RecordingError, match="no column"):
        fit_velocity_loop.read_recording(bad)
    assert fit_velocity_loop.main(["--csv", str(tmp_path / "missing.csv")]) == 2


def test_wind_section_still_loads_beside_the_loop() -> None:
    m = load(vehicle={"velocity_loop": "arducopter"}, faults={"wind": {"sigma_m_s": 0.1}})
    assert m.wind == Wind(0.1, 0.0, 0.0)

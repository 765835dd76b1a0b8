"""The stub's vehicles and world without sockets: real MAVLink frames in and out (pymavlink's codec),
simulated time advanced by hand, the lockstep scheduler on a fake wall clock."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot_stub import sensors
from autopilot_stub.codec import DistanceSensorPacker
from autopilot_stub.truth import CollisionTracker, TruthLog
from autopilot_stub.vehicle import US, CopterMode
from autopilot_stub.world import Scheduler, World, WorldConfig, tick_for
from swarm.core import frames
from swarm.core.geometry import Valley
from swarm.io import results
from swarm.mission.loader import Mission

M = mavlink
LINK = 7


class Bench:
    """A world, and one client (system 255) on link LINK (+ vehicle index) of every vehicle."""

    def __init__(self, mission: Mission, n: int = 2, params: dict[str, float] | None = None, **kw: Any) -> None:
        self.frames: list[tuple[int, int, bytes]] = []
        truth = kw.pop("truth", None)
        self.world = World(mission, WorldConfig(n, params or {}, **kw), self._send, truth)
        self.client = M.MAVLink(None, srcSystem=255, srcComponent=190)
        self.parser = M.MAVLink(None)
        self.opened: set[int] = set()

    def _send(self, vehicle: int, link: int, frames_out: list[bytes]) -> None:
        self.frames.extend((vehicle, link, f) for f in frames_out)

    def tx(self, vehicle: int, msg: Any, link: int | None = None) -> None:
        link = LINK + vehicle if link is None else link
        data = msg.pack(self.client)
        self.world.receive(vehicle, link, data, decoder=link, datagram=True, new_link=link not in self.opened)
        self.opened.add(link)

    def command(self, vehicle: int, command: int, *p: float, target: int | None = None) -> None:
        params = [*p, *[0.0] * (7 - len(p))]
        self.tx(
            vehicle, M.MAVLink_command_long_message(vehicle + 1 if target is None else target, 1, command, 0, *params)
        )

    def rx(self, vehicle: int | None = None, link: int | None = None, kind: str | None = None) -> list[Any]:
        """Decode (and forget) what was sent."""
        out: list[Any] = []
        keep: list[tuple[int, int, bytes]] = []
        for v, lk, data in self.frames:
            if (vehicle is None or v == vehicle) and (link is None or lk == link):
                out.extend(self.parser.parse_buffer(data) or [])
            else:
                keep.append((v, lk, data))
        self.frames = keep
        return [m for m in out if kind is None or m.get_type() == kind]

    def ack(self, vehicle: int, command: int) -> int:
        acks = [m for m in self.rx(vehicle, kind="COMMAND_ACK") if m.command == command]
        assert len(acks) == 1, acks
        return int(acks[0].result)

    def run(self, seconds: float) -> None:
        for _ in range(round(seconds * US / self.world.tick_us)):
            self.world.advance(self.world.tick_us)

    def fly(self, vehicle: int = 0, alt: float = 10.0) -> None:
        """Ready, GUIDED, armed, taken off and in the air."""
        self.tx(vehicle, M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3))
        self.run(4.0)
        self.command(vehicle, M.MAV_CMD_DO_SET_MODE, 1, CopterMode.GUIDED)
        self.command(vehicle, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        self.command(vehicle, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, alt)
        self.run(alt / 2.5 + 0.1)
        assert self.world.vehicles[vehicle].landed_state == M.MAV_LANDED_STATE_IN_AIR
        self.rx()

    def velocity(self, vehicle: int, vn: float, ve: float, stamp_ms: int = 0, mask: int = 2503) -> None:
        msg = M.MAVLink_set_position_target_local_ned_message(
            stamp_ms, vehicle + 1, 1, M.MAV_FRAME_LOCAL_NED, mask, 0, 0, 0, vn, ve, 0, 0, 0, 0, 0, 0
        )
        self.tx(vehicle, msg)


def test_heartbeat_and_the_ready_delay(regular: Mission) -> None:
    b = Bench(regular)
    b.tx(0, M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3))
    b.run(1.0)  # streams are aligned to multiples of their interval: the first heartbeat at 1 s
    (hb,) = b.rx(0, kind="HEARTBEAT")
    assert (hb.type, hb.autopilot, hb.custom_mode) == (M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, 0)
    assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
    b.command(0, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    msgs = b.rx(0)
    assert [m.result for m in msgs if m.get_type() == "COMMAND_ACK"] == [M.MAV_RESULT_FAILED]
    texts = [m.text for m in msgs if m.get_type() == "STATUSTEXT"]
    assert texts and texts[0].startswith("PreArm")
    b.run(1.0)
    (status,) = b.rx(0, kind="SYS_STATUS")
    assert status.onboard_control_sensors_present & M.MAV_SYS_STATUS_PREARM_CHECK
    assert not status.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK
    b.run(3.0)
    assert b.rx(0, kind="SYS_STATUS")[-1].onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK
    b.command(0, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert b.ack(0, M.MAV_CMD_COMPONENT_ARM_DISARM) == M.MAV_RESULT_ACCEPTED
    b.run(1.0)
    assert b.rx(0, kind="HEARTBEAT")[-1].base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED


def test_takeoff_needs_guided_and_climbs_to_the_altitude(regular: Mission) -> None:
    b = Bench(regular)
    b.tx(0, M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, 0, 0, 0, 4, 3))
    b.run(4.0)
    b.command(0, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    b.command(0, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10)
    acks = b.rx(0, kind="COMMAND_ACK")
    assert [(a.command, a.result) for a in acks] == [(400, M.MAV_RESULT_ACCEPTED), (22, M.MAV_RESULT_FAILED)]
    b.tx(0, M.MAVLink_set_mode_message(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, CopterMode.GUIDED))
    assert b.ack(0, M.MAV_CMD_DO_SET_MODE) == M.MAV_RESULT_ACCEPTED
    b.command(0, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 10)
    assert b.ack(0, M.MAV_CMD_NAV_TAKEOFF) == M.MAV_RESULT_ACCEPTED
    b.run(2.0)
    v = b.world.vehicles[0]
    assert v.landed_state == M.MAV_LANDED_STATE_TAKEOFF and 4.0 < v.physical.alt_m < 6.0
    b.run(2.1)
    assert v.landed_state == M.MAV_LANDED_STATE_IN_AIR and v.physical.alt_m == 10.0
    assert (v.physical.x_m, v.physical.y_m) == (regular.uavs[0].x_m, regular.uavs[0].y_m)
    b.rx()
    b.command(0, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10)
    assert b.ack(0, M.MAV_CMD_NAV_TAKEOFF) == M.MAV_RESULT_FAILED  # already flying
    b.run(1.0)
    gpi = b.rx(0, kind="GLOBAL_POSITION_INT")[-1]
    assert gpi.relative_alt == 10000
    north, east = frames.valley_to_ned(regular.site, regular.uavs[0].x_m, regular.uavs[0].y_m)
    lat, lon = frames.ned_to_geodetic(regular.site, north, east)
    assert (gpi.lat, gpi.lon) == (round(float(lat) * 1e7), round(float(lon) * 1e7))


def test_velocity_setpoints_fly_model_3_and_time_out_to_a_hover(regular: Mission) -> None:
    b = Bench(regular, 1)
    b.velocity(0, 1.0, 0.0)  # on the ground: ignored
    assert b.world.vehicles[0].counters["setpoint_not_guided"] == 1
    b.fly(0)
    v = b.world.vehicles[0]
    x0, y0 = v.physical.x_m, v.physical.y_m
    heading = 0.5  # valley frame; the command turns less than dtheta_max
    vn, ve = frames.velocity_ned(regular.site, heading, 2.0)
    for k in range(4):
        b.velocity(0, float(vn), float(ve), stamp_ms=k)
        b.world.advance(b.world.period_us)
    assert math.isclose(v.physical.heading_rad, heading, abs_tol=1e-6)
    assert math.isclose(v.physical.x_m, x0 + 4 * 2.0 * 0.5 * math.cos(heading), abs_tol=1e-5)
    assert math.isclose(v.physical.y_m, y0 + 4 * 2.0 * 0.5 * math.sin(heading), abs_tol=1e-5)
    assert v.lockstepped
    # A command slower than v_min (the safety filter's) is flown as it is, too fast v_max.
    b.velocity(0, 0.1 * float(vn) / 2.0, 0.1 * float(ve) / 2.0)
    b.world.advance(b.world.period_us)
    assert math.isclose(v.physical.speed_m_s, 0.1, rel_tol=1e-6) and regular.law.speed_min_m_s > 0.1
    b.velocity(0, 10 * float(vn), 10 * float(ve))
    b.world.advance(b.world.period_us)
    assert v.physical.speed_m_s == regular.law.speed_max_m_s
    # No setpoint for GUID_TIMEOUT (3 s): brake to a hover, leave the lockstep.
    b.run(2.4)
    assert v.physical.speed_m_s > 0.0 and v.lockstepped
    b.run(1.5)
    assert v.physical.speed_m_s == 0.0 and not v.lockstepped
    assert v.counters["guid_timeouts"] == 1
    assert v.landed_state == M.MAV_LANDED_STATE_IN_AIR and v.physical.alt_m == 10.0
    # A zero velocity is a hover too, and keeps the vehicle in the lockstep.
    b.velocity(0, 0.0, 0.0)
    b.run(1.0)
    assert v.physical.speed_m_s == 0.0 and v.lockstepped


def test_a_setpoint_before_liftoff_loses_the_takeoff_as_in_ardupilot(regular: Mission) -> None:
    b = Bench(regular, 1)
    b.run(4.0)
    b.command(0, M.MAV_CMD_DO_SET_MODE, 1, CopterMode.GUIDED)
    b.command(0, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    b.command(0, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10)
    b.velocity(0, 0.0, 0.0)  # in the same tick as the takeoff
    b.run(5.0)
    v = b.world.vehicles[0]
    assert v.landed_state == M.MAV_LANDED_STATE_ON_GROUND and v.physical.alt_m == 0.0
    assert v.counters["takeoffs_aborted"] == 1 and v.armed
    # In the climb, a setpoint ends the climb where it is.
    b.command(0, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10)
    b.run(1.0)
    b.velocity(0, 0.0, 0.0)
    b.run(2.0)
    assert v.landed_state == M.MAV_LANDED_STATE_IN_AIR and math.isclose(v.physical.alt_m, 2.5)


def test_commands_nan_unknown_and_for_other_systems(regular: Mission) -> None:
    b = Bench(regular)
    b.command(0, M.MAV_CMD_COMPONENT_ARM_DISARM, math.nan)
    assert b.ack(0, M.MAV_CMD_COMPONENT_ARM_DISARM) == M.MAV_RESULT_DENIED
    b.command(0, M.MAV_CMD_DO_SET_MODE, 1, math.inf)
    assert b.ack(0, M.MAV_CMD_DO_SET_MODE) == M.MAV_RESULT_DENIED
    assert b.world.vehicles[0].counters["nan_params"] == 2
    b.command(0, M.MAV_CMD_DO_SET_MODE, 1, 99)
    assert b.ack(0, M.MAV_CMD_DO_SET_MODE) == M.MAV_RESULT_FAILED  # no such mode
    b.command(0, M.MAV_CMD_DO_SET_MODE, 0, CopterMode.GUIDED)
    assert b.ack(0, M.MAV_CMD_DO_SET_MODE) == M.MAV_RESULT_UNSUPPORTED  # not a custom mode
    b.command(0, M.MAV_CMD_DO_FLIGHTTERMINATION, 1)
    assert b.ack(0, M.MAV_CMD_DO_FLIGHTTERMINATION) == M.MAV_RESULT_UNSUPPORTED
    b.command(0, M.MAV_CMD_COMPONENT_ARM_DISARM, 1, target=2)  # for vehicle 2, on vehicle 1's link
    assert b.rx(0) == [] and b.world.vehicles[0].counters["other_target"] == 1
    b.command(0, M.MAV_CMD_DO_SET_MODE, 1, CopterMode.LOITER, target=0)  # broadcast
    assert b.ack(0, M.MAV_CMD_DO_SET_MODE) == M.MAV_RESULT_ACCEPTED
    b.tx(0, M.MAVLink_command_int_message(1, 1, 0, M.MAV_CMD_DO_SET_MODE, 0, 0, 1, CopterMode.GUIDED, 0, 0, 0, 0, 0))
    assert b.ack(0, M.MAV_CMD_DO_SET_MODE) == M.MAV_RESULT_ACCEPTED
    assert b.world.vehicles[0].mode is CopterMode.GUIDED


def close_pair(mission: Mission) -> Mission:
    """Vehicle 2 within R_s of vehicle 1."""
    u = mission.uavs
    return dataclasses.replace(mission, uavs=(u[0], dataclasses.replace(u[1], x_m=3.0, y_m=22.0), *u[2:]))


def test_message_intervals_are_per_link_and_aligned_to_the_period(regular: Mission) -> None:
    b = Bench(close_pair(regular))
    b.run(0.35)  # off the 0.5 s grid
    b.command(0, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_DISTANCE_SENSOR, 500_000)
    b.command(0, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ADSB_VEHICLE, 500_000)
    b.command(0, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, -1)
    b.command(0, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0xFFFF, 500_000)
    results_ = [m.result for m in b.rx(0, kind="COMMAND_ACK")]
    assert results_ == [M.MAV_RESULT_ACCEPTED] * 3 + [M.MAV_RESULT_UNSUPPORTED]
    b.tx(0, M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, 0, 0, 0, 4, 3), link=99)  # a second link, defaults
    b.run(1.0)
    mine = b.rx(0, LINK)
    times = sorted({m.time_boot_ms for m in mine if m.get_type() == "DISTANCE_SENSOR"})
    assert times == [500, 1000]
    ring = [m for m in mine if m.get_type() == "DISTANCE_SENSOR" and m.time_boot_ms == 1000]
    assert [m.id for m in ring] == list(range(regular.beams))
    assert all(m.max_distance == 700 and m.min_distance == 1 and m.orientation == 100 for m in ring)
    kinds = [m.get_type() for m in mine if getattr(m, "time_boot_ms", None) == 1000 or m.get_type() == "ADSB_VEHICLE"]
    assert "ATTITUDE" not in kinds and kinds[-1] == "GLOBAL_POSITION_INT"  # closes the burst
    (adsb, *_) = [m for m in mine if m.get_type() == "ADSB_VEHICLE"]
    assert adsb.ICAO_address == 2 and adsb.callsign == "UAV2" and adsb.flags & M.ADSB_FLAGS_VALID_COORDS
    other = b.rx(0, 99)
    assert not [m for m in other if m.get_type() == "DISTANCE_SENSOR"]
    assert [m for m in other if m.get_type() == "ATTITUDE"]
    b.command(0, M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_DISTANCE_SENSOR)
    (iv,) = b.rx(0, kind="MESSAGE_INTERVAL")
    assert iv.interval_us == 500_000


def test_adsb_reports_the_other_vehicle_where_it_is(regular: Mission) -> None:
    regular = close_pair(regular)
    b = Bench(regular)
    b.command(0, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_ADSB_VEHICLE)
    msgs = b.rx(0)
    assert [m.get_type() for m in msgs] == ["COMMAND_ACK", "ADSB_VEHICLE"]
    a = msgs[1]
    north, east = frames.geodetic_to_ned(regular.site, a.lat * 1e-7, a.lon * 1e-7)
    x, y = frames.ned_to_valley(regular.site, north, east)
    u = regular.uavs[1]
    assert math.hypot(float(x) - u.x_m, float(y) - u.y_m) < 0.02  # degE7 is about 1 cm
    assert a.altitude_type == M.ADSB_ALTITUDE_TYPE_GEOMETRIC and a.emitter_type == M.ADSB_EMITTER_TYPE_UAV


def test_requests_params_and_data_streams(regular: Mission) -> None:
    b = Bench(regular)
    for msg_id in (M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, M.MAVLINK_MSG_ID_HOME_POSITION, 12345):
        b.command(0, M.MAV_CMD_REQUEST_MESSAGE, msg_id)
    msgs = b.rx(0)
    assert [m.get_type() for m in msgs] == [
        "COMMAND_ACK",
        "AUTOPILOT_VERSION",
        "COMMAND_ACK",
        "HOME_POSITION",
        "COMMAND_ACK",
    ]
    assert msgs[1].capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 and msgs[1].uid == 1
    assert msgs[4].result == M.MAV_RESULT_UNSUPPORTED
    b.tx(0, M.MAVLink_param_request_list_message(1, 1))
    values = b.rx(0, kind="PARAM_VALUE")
    names = [p.param_id for p in values]
    assert "GUID_TIMEOUT" in names and "SYSID_THISMAV" in names and {p.param_count for p in values} == {len(values)}
    b.tx(0, M.MAVLink_param_set_message(1, 1, b"GUID_TIMEOUT", 1.5, M.MAV_PARAM_TYPE_REAL32))
    (pv,) = b.rx(0, kind="PARAM_VALUE")
    assert (pv.param_id, pv.param_value) == ("GUID_TIMEOUT", 1.5)
    b.tx(0, M.MAVLink_param_set_message(1, 1, b"SYSID_THISMAV", 9, M.MAV_PARAM_TYPE_INT16))
    assert b.rx(0, kind="PARAM_VALUE")[0].param_value == 1  # read-only: unchanged
    b.tx(0, M.MAVLink_param_set_message(1, 1, b"GUID_TIMEOUT", 99, M.MAV_PARAM_TYPE_REAL32))
    assert b.rx(0, kind="PARAM_VALUE")[0].param_value == 1.5  # out of range: refused
    b.tx(0, M.MAVLink_param_set_message(1, 1, b"NO_SUCH", 1, M.MAV_PARAM_TYPE_REAL32))
    b.tx(0, M.MAVLink_param_request_read_message(1, 1, b"LAND_SPEED", -1))
    assert [p.param_id for p in b.rx(0, kind="PARAM_VALUE")] == ["LAND_SPEED"]
    b.run(0.1)
    b.tx(0, M.MAVLink_request_data_stream_message(1, 1, M.MAV_DATA_STREAM_POSITION, 4, 1))
    b.rx()
    b.run(1.0)
    times = [m.time_boot_ms for m in b.rx(0, kind="GLOBAL_POSITION_INT")]
    assert len(times) >= 4 and set(np.diff(times).tolist()) == {250}


def test_land_rtl_brake_and_disarming(regular: Mission) -> None:
    b = Bench(regular, 1)
    b.fly(0)
    v = b.world.vehicles[0]
    b.command(0, M.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    assert b.ack(0, M.MAV_CMD_COMPONENT_ARM_DISARM) == M.MAV_RESULT_FAILED  # flying
    vn, ve = frames.velocity_ned(regular.site, 0.0, 2.0)
    for _ in range(6):
        b.velocity(0, float(vn), float(ve))
        b.run(0.5)
    away = v.physical.x_m
    b.command(0, M.MAV_CMD_DO_SET_MODE, 1, CopterMode.RTL)
    b.run(30.0)
    assert not v.armed and v.landed_state == M.MAV_LANDED_STATE_ON_GROUND
    assert math.hypot(v.physical.x_m - regular.uavs[0].x_m, v.physical.y_m - regular.uavs[0].y_m) < 0.05
    assert away > 5.0
    b.fly(0)
    b.command(0, M.MAV_CMD_DO_SET_MODE, 1, CopterMode.LAND)
    b.run(21.0)
    assert not v.armed and v.physical.alt_m == 0.0
    b.fly(0)
    b.command(0, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196)  # forced: it drops where it is
    assert b.ack(0, M.MAV_CMD_COMPONENT_ARM_DISARM) == M.MAV_RESULT_ACCEPTED
    b.run(0.1)
    assert v.physical.alt_m == 0.0 and not v.armed
    # Armed on the ground and never taken off: disarmed after DISARM_DELAY.
    b.command(0, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    b.run(9.9)
    assert v.armed
    b.run(0.2)
    assert not v.armed


def test_lockstep_waits_for_every_flying_vehicle_or_times_out(regular: Mission) -> None:
    b = Bench(regular, 2)
    wall = [0.0]
    sched = Scheduler(b.world, lockstep=True, speedup=20.0, lockstep_timeout_s=1.0)
    b.fly(0)
    b.fly(1)
    w = b.world
    while not w.at_boundary:
        w.advance(w.tick_us)
    for i in (0, 1):
        b.velocity(i, 1.0, 0.0, stamp_ms=0)
    assert [v.lockstepped for v in w.vehicles] == [True, True]
    # Both answered (stamps >= now are needed): the step waits for the stamp of now.
    t0 = w.now_us
    assert sched.run_due(wall[0]) == pytest.approx(1.0)
    assert w.now_us == t0
    b.velocity(0, 1.0, 0.0, stamp_ms=t0 // 1000)
    assert sched.run_due(wall[0]) == pytest.approx(1.0) and w.now_us == t0
    b.velocity(1, 1.0, 0.0, stamp_ms=t0 // 1000)
    sched.run_due(wall[0])
    assert w.now_us == t0 + w.period_us  # one whole step, then waiting again
    assert w.counters["lockstep_timeouts"] == 0
    # Vehicle 2's controller dies: each step waits the timeout, then flies on, counted.
    for k in range(1, 4):
        b.velocity(0, 1.0, 0.0, stamp_ms=w.now_us // 1000)
        wall[0] += 0.5
        sched.run_due(wall[0])
        assert w.now_us == t0 + k * w.period_us
        wall[0] += 0.6
        sched.run_due(wall[0])
    assert w.counters["lockstep_timeouts"] == 3 and w.vehicles[1].counters["lockstep_late"] == 3


def test_a_first_setpoint_between_step_boundaries_acts_from_the_next_one(regular: Mission) -> None:
    # The bring-up runs paced: a controller's first setpoint lands at whatever tick the wall clock brought it to.
    # It flies from the step boundary on, so the first step is whole and the run is the same however it was timed.
    paths = []
    for late_ticks in (1, 4):
        b = Bench(regular, 1)
        w = b.world
        b.fly(0)
        while not w.at_boundary:
            w.advance(w.tick_us)
        for _ in range(late_ticks):
            w.advance(w.tick_us)
        before = (w.vehicles[0].physical.x_m, w.vehicles[0].physical.y_m)
        b.velocity(0, 1.0, 0.0, stamp_ms=w.now_us // 1000)
        assert w.vehicles[0].lockstepped
        while not w.at_boundary:
            w.advance(w.tick_us)
        assert (w.vehicles[0].physical.x_m, w.vehicles[0].physical.y_m) == before  # nothing flown yet
        path = []
        for _ in range(3):
            b.velocity(0, 1.0, 0.0, stamp_ms=w.now_us // 1000)
            w.advance(w.period_us)
            path.append((w.vehicles[0].physical.x_m - before[0], w.vehicles[0].physical.y_m - before[1]))
        paths.append(path)
    assert paths[0] == paths[1] and math.hypot(*paths[0][0]) == pytest.approx(regular.period_s * 1.0, rel=1e-6)


def test_paced_ticks_follow_the_speedup(regular: Mission) -> None:
    b = Bench(regular, 1)
    sched = Scheduler(b.world, lockstep=False, speedup=10.0, lockstep_timeout_s=1.0)
    assert b.world.tick_us == 50_000 and tick_for(300_000) == 50_000 and tick_for(70_000) == 35_000
    wall = 0.0
    while wall < 1.0:
        wall += sched.run_due(wall) or 0.001
    assert b.world.now_us == pytest.approx(10 * US, abs=b.world.tick_us)


def test_ground_truth_files_are_what_swarm_reads(regular: Mission, tmp_path: Path) -> None:
    truth = TruthLog(tmp_path / "truth.csv", tmp_path / "events.jsonl")
    b = Bench(regular, 6, truth=truth)
    b.fly(0)
    b.run(2.0)
    b.world.close("test")
    traj = results.read_trajectory_csv(tmp_path / "truth.csv")
    assert traj.n == 6 and traj.steps == b.world.step_index + 1
    np.testing.assert_allclose(traj.t_s, np.arange(traj.steps) * regular.period_s)
    assert traj.x_m[0].tolist() == [u.x_m for u in regular.uavs]
    lines = (tmp_path / "events.jsonl").read_text().splitlines()
    assert '"event": "arm"' in lines[0] or any('"arm"' in ln for ln in lines)
    assert '"event": "end"' in lines[-1]


def test_collision_episodes(regular: Mission) -> None:
    valley: Valley = regular.valley
    tracker = CollisionTracker(valley, 1.0)
    x = np.array([10.0, 11.0, 10.0])
    y = np.array([0.0, 0.5, -30.0])  # 1 and 2 within 2 R_p; 3 outside
    first = tracker.update(0, x, y)
    kinds = sorted((e["kind"], tuple(e["uavs"])) for e in first)
    assert kinds == [("border", (3,)), ("pair", (1, 2))]
    assert next(e for e in first if e["kind"] == "border")["outside"] is True
    assert tracker.update(1, x, y) == []
    ends = tracker.update(2, np.array([10.0, 20.0, 30.0]), np.array([0.0, 0.0, 0.0]))
    assert sorted(e["event"] for e in ends) == ["collision_end", "collision_end"]
    assert {e["last_step"] for e in ends} == {1}


def test_the_ring_packer_packs_what_pymavlink_packs() -> None:
    packer = DistanceSensorPacker()
    ours = M.MAVLink(None, srcSystem=7, srcComponent=1)
    theirs = M.MAVLink(None, srcSystem=7, srcComponent=1)
    ours.seq = theirs.seq = 250  # wraps around within the ring
    rng = np.random.default_rng(5)
    for beams in (8, 36):
        current = [0, 1, 700, 701, *rng.integers(0, 702, beams - 4).tolist()]
        orientation = [sensors.beam_orientation(beams, j)[0] for j in range(beams)]
        quats = [sensors.beam_orientation(beams, j)[1] for j in range(beams)]
        for time_ms, quality, fov in ((0, 0, 0.0), (123_456, 100, 2 * math.pi / beams)):
            frames_out = packer.ring(ours, time_ms, 1, 700, current, 0, orientation, fov, quats, quality)
            expected = []
            for j in range(beams):
                msg = M.MAVLink_distance_sensor_message(
                    time_ms, 1, 700, current[j], 0, j, orientation[j], 0, fov, 0.0, list(quats[j]), quality
                )
                expected.append(msg.pack(theirs))
                theirs.seq = (theirs.seq + 1) % 256
            assert frames_out == expected
            assert ours.seq == theirs.seq


def test_lockstep_steps_are_paced_while_a_vehicle_is_armed_on_the_ground(regular: Mission) -> None:
    b = Bench(regular, 2)
    sched = Scheduler(b.world, lockstep=True, speedup=5.0, lockstep_timeout_s=10.0)
    b.fly(0)
    w = b.world
    while not w.at_boundary:
        w.advance(w.tick_us)
    b.command(1, M.MAV_CMD_DO_SET_MODE, 1, CopterMode.GUIDED)
    b.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert w.armed_on_ground()
    wall = 100.0
    for _ in range(3):
        b.velocity(0, 0.0, 0.0, stamp_ms=w.now_us // 1000)
        t = w.now_us
        sched.run_due(wall)
        assert w.now_us == t + w.period_us  # answered: one step...
        b.velocity(0, 0.0, 0.0, stamp_ms=w.now_us // 1000)
        assert sched.run_due(wall) == pytest.approx(0.1)  # ...then the next no sooner than T / 5 later
        assert w.now_us == t + w.period_us
        wall += 0.1
    b.command(1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10)
    b.velocity(0, 0.0, 0.0, stamp_ms=w.now_us // 1000)
    sched.run_due(wall)
    t = w.now_us
    b.velocity(0, 0.0, 0.0, stamp_ms=w.now_us // 1000)
    sched.run_due(wall)  # taking off: as fast as the answers again
    assert w.now_us == t + w.period_us


# -- the PX4 personality -------------------------------------------------------------------------


def _px4_setpoint(b: Bench, vn: float = 0.0, ve: float = 0.0, vd: float = 0.0) -> None:
    stamp = b.world.now_us // 1000
    b.tx(0, M.MAVLink_set_position_target_local_ned_message(stamp, 1, 1, 1, 2503, 0, 0, 0, vn, ve, vd, 0, 0, 0, 0, 0))


def _px4_mode(b: Bench) -> tuple[int, int, int]:
    hb = b.world.vehicles[0].heartbeat()
    return hb.autopilot, (hb.custom_mode >> 16) & 0xFF, (hb.custom_mode >> 24) & 0xFF


def test_px4_offboard_needs_a_stream_then_arms_climbs_and_holds_on_loss(regular: Mission) -> None:
    b = Bench(regular, 1, autopilot="px4")
    v = b.world.vehicles[0]
    b.tx(0, M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3))
    b.run(4.0)
    (hb,) = b.rx(0, kind="HEARTBEAT")[-1:]
    assert (hb.type, hb.autopilot, hb.custom_mode) == (M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 3 << 16)  # POSCTL
    assert hb.base_mode == M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    # OFFBOARD before any setpoint, and after only 0.6 s of them: denied, with a reason.
    b.command(0, M.MAV_CMD_DO_SET_MODE, 1, 6, math.nan)
    msgs = b.rx(0)
    assert [m.result for m in msgs if m.get_type() == "COMMAND_ACK"] == [M.MAV_RESULT_DENIED]
    assert any("Offboard" in m.text for m in msgs if m.get_type() == "STATUSTEXT")
    for _ in range(6):
        _px4_setpoint(b)
        b.run(0.1)
    b.command(0, M.MAV_CMD_DO_SET_MODE, 1, 6, math.nan)
    assert b.ack(0, M.MAV_CMD_DO_SET_MODE) == M.MAV_RESULT_DENIED
    assert not v.lockstepped  # setpoints before OFFBOARD do not hold the world
    for _ in range(6):
        _px4_setpoint(b)
        b.run(0.1)
    _px4_setpoint(b)  # 1.2 s at 10 Hz
    b.command(0, M.MAV_CMD_DO_SET_MODE, 129, 6, 0)
    assert b.ack(0, M.MAV_CMD_DO_SET_MODE) == M.MAV_RESULT_ACCEPTED
    assert _px4_mode(b) == (M.MAV_AUTOPILOT_PX4, 6, 0)
    # In OFFBOARD a setpoint answers the step, on the ground too; disarmed or vz >= 0 it stays landed.
    _px4_setpoint(b, vd=-1.0)
    assert v.lockstepped and v.answered(b.world.now_us // 1000)
    b.command(0, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert b.ack(0, M.MAV_CMD_COMPONENT_ARM_DISARM) == M.MAV_RESULT_ACCEPTED
    assert v.heartbeat().base_mode == M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_SAFETY_ARMED
    for _ in range(3):
        _px4_setpoint(b, vd=0.0)
        b.run(0.1)
    assert v.landed_state == M.MAV_LANDED_STATE_ON_GROUND and v.physical.alt_m == 0.0
    # vz < 0 climbs from the ground: airborne above a small height.
    for _ in range(10):
        _px4_setpoint(b, vd=-2.0)
        b.run(0.1)
    assert v.landed_state == M.MAV_LANDED_STATE_IN_AIR and v.physical.alt_m == pytest.approx(2.0)
    x0, y0 = v.physical.x_m, v.physical.y_m
    for _ in range(10):
        _px4_setpoint(b, vn=1.0)
        b.run(0.1)
    assert math.hypot(v.physical.x_m - x0, v.physical.y_m - y0) == pytest.approx(1.0, abs=0.05)
    assert v.physical.alt_m == pytest.approx(2.0)
    # The stream stops: after COM_OF_LOSS_T (1 s) AUTO.LOITER, out of lockstep, holding the altitude.
    b.rx()
    b.run(0.9)
    assert _px4_mode(b)[1:] == (6, 0) and v.lockstepped
    b.run(0.3)
    assert _px4_mode(b)[1:] == (4, 3)
    assert not v.lockstepped and v.counters["offboard_losses"] == 1
    assert any("Offboard control lost" in m.text for m in b.rx(0, kind="STATUSTEXT"))
    b.run(3.0)
    assert v.landed_state == M.MAV_LANDED_STATE_IN_AIR and v.physical.alt_m == pytest.approx(2.0)
    assert v.physical.speed_m_s == 0.0


def test_px4_modes_on_the_wire_and_its_parameters(regular: Mission) -> None:
    b = Bench(regular, 1, autopilot="px4")
    b.run(4.0)
    b.command(0, M.MAV_CMD_DO_SET_MODE, 1, 4, 6)  # AUTO.LAND
    assert b.ack(0, M.MAV_CMD_DO_SET_MODE) == M.MAV_RESULT_ACCEPTED
    assert _px4_mode(b)[1:] == (4, 6)
    b.tx(0, M.MAVLink_set_mode_message(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, (4 << 16) | (3 << 24)))
    assert b.ack(0, M.MAV_CMD_DO_SET_MODE) == M.MAV_RESULT_ACCEPTED
    assert _px4_mode(b)[1:] == (4, 3)
    b.command(0, M.MAV_CMD_DO_SET_MODE, 1, 17, 0)  # ArduPilot's BRAKE means nothing here
    assert b.ack(0, M.MAV_CMD_DO_SET_MODE) == M.MAV_RESULT_FAILED
    b.command(0, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 10)
    assert b.ack(0, M.MAV_CMD_NAV_TAKEOFF) == M.MAV_RESULT_UNSUPPORTED
    b.tx(0, M.MAVLink_param_request_list_message(1, 1))
    names = {_name(m.param_id) for m in b.rx(0, kind="PARAM_VALUE")}
    assert "COM_OF_LOSS_T" in names and "GUID_TIMEOUT" not in names


def _name(param_id: Any) -> str:
    return param_id.decode() if isinstance(param_id, bytes) else str(param_id)


def test_px4_stream_at_one_setpoint_a_step_counts_only_while_the_world_steps_whole_steps(regular: Mission) -> None:
    b = Bench(regular, 2, autopilot="px4")
    b.run(4.0)
    v0, v1 = b.world.vehicles
    period = b.world.period_us

    def one_per_step(vehicles: tuple[int, ...], steps: int) -> None:
        for _ in range(steps):
            stamp = b.world.now_us // 1000
            for i in vehicles:
                msg = M.MAVLink_set_position_target_local_ned_message(
                    stamp, i + 1, 1, 1, 2503, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0
                )
                b.tx(i, msg)
            b.world.advance(period)

    # 2 Hz on fine ticks: not "more than 2 Hz".
    one_per_step((1,), 4)
    b.command(1, M.MAV_CMD_DO_SET_MODE, 1, 6, 0)
    assert b.ack(1, M.MAV_CMD_DO_SET_MODE) == M.MAV_RESULT_DENIED
    # Vehicle 0 streams at 10 Hz, takes OFFBOARD and locksteps the world: whole steps from then on.
    for _ in range(12):
        _px4_setpoint(b)
        b.run(0.1)
    b.command(0, M.MAV_CMD_DO_SET_MODE, 1, 6, 0)
    assert b.ack(0, M.MAV_CMD_DO_SET_MODE) == M.MAV_RESULT_ACCEPTED
    _px4_setpoint(b)
    assert v0.lockstepped
    # Now a setpoint every step is the stream a lockstepped controller can give: vehicle 1 gets OFFBOARD.
    one_per_step((0, 1), 4)  # vehicle 0 answers every step too
    b.command(1, M.MAV_CMD_DO_SET_MODE, 1, 6, 0)
    assert b.ack(1, M.MAV_CMD_DO_SET_MODE) == M.MAV_RESULT_ACCEPTED
    assert v1.mode is CopterMode.GUIDED

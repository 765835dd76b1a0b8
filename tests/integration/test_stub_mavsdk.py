"""MAVSDK 4.1 (its asyncio API over the C library) flies the stub as it flies ArduPilot: discovery,
position and mode, arming refused before the EKF is ready, a parameter set, GUIDED takeoff, offboard
velocity control that moves the vehicle as model (3) says, and BRAKE on offboard stop."""

from __future__ import annotations

import asyncio
import math
from pathlib import Path

import pytest
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.action import ActionError, ActionResult
from mavsdk.plugins.offboard import VelocityNedYaw
from mavsdk.plugins.telemetry import FlightMode, LandedState

from swarm.core import frames
from swarm.mission import loader as mission
from tests.integration.test_stub import REGULAR, free_port, stub


async def _until(gen_factory, pred, timeout_s: float = 10.0):  # type: ignore[no-untyped-def]
    async def first():  # type: ignore[no-untyped-def]
        async for value in gen_factory():
            if pred(value):
                return value
        return None

    return await asyncio.wait_for(first(), timeout_s)


async def fly(port: int) -> dict[str, object]:
    seen: dict[str, object] = {}
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as sdk:
        await sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await sdk.first_autopilot(timeout_s=10.0)
        assert system is not None
        tel, action, offboard, param = (
            TelemetryAsync(system),
            ActionAsync(system),
            OffboardAsync(system),
            ParamAsync(system),
        )
        seen["position"] = await _until(tel.subscribe_position, lambda p: math.isfinite(p.latitude_deg))
        seen["mode"] = await _until(tel.subscribe_flight_mode, lambda m: True)
        try:
            await action.arm()
            seen["early_arm"] = "accepted"
        except ActionError as exc:
            seen["early_arm"] = exc.result
        await param.set_param_float("STUB_READY_S", 0.0)
        await _until(tel.subscribe_health, lambda h: h.is_armable)
        await action.arm()
        await action.set_takeoff_altitude(10.0)
        await action.takeoff()
        await _until(tel.subscribe_landed_state, lambda s: s == LandedState.IN_AIR, 30.0)
        # Offboard: 1.5 m/s north-east, then far faster than v_max due east.
        await offboard.set_velocity_ned(VelocityNedYaw(1.5 / math.sqrt(2), 1.5 / math.sqrt(2), 0.0, 45.0))
        await offboard.start()
        seen["offboard_mode"] = await _until(tel.subscribe_flight_mode, lambda m: m == FlightMode.OFFBOARD)
        seen["ne"] = await _until(
            tel.subscribe_velocity_ned, lambda v: math.isclose(math.hypot(v.north_m_s, v.east_m_s), 1.5, abs_tol=0.01)
        )
        seen["heading_ne"] = await _until(tel.subscribe_heading, lambda h: abs(h.heading_deg - 45.0) < 0.1)
        await offboard.set_velocity_ned(VelocityNedYaw(0.0, 20.0, 0.0, 90.0))
        seen["fast"] = await _until(tel.subscribe_velocity_ned, lambda v: v.east_m_s > 2.0 and abs(v.north_m_s) < 0.01)
        start = await tel.position_velocity_ned()
        later = await _until(
            tel.subscribe_position_velocity_ned, lambda p: p.position.east_m > start.position.east_m + 1
        )
        seen["moved_north_m"] = later.position.north_m - start.position.north_m
        await offboard.stop()  # BRAKE: the vehicle stops and hovers
        seen["stopped"] = await _until(
            tel.subscribe_velocity_ned, lambda v: math.hypot(v.north_m_s, v.east_m_s) < 1e-3, 20.0
        )
        seen["final_mode"] = await tel.flight_mode()
    return seen


def test_mavsdk_discovers_arms_takes_off_and_flies_offboard(tmp_path: Path) -> None:
    m = mission.load(REGULAR)
    port = free_port()
    with stub(
        tmp_path, "--speedup", "10", "--vehicles", "1", "--udp-out-base-port", str(port), "--param", "STUB_READY_S=3000"
    ) as s:
        seen = asyncio.run(fly(port))
    assert s.popen.returncode == 0
    position = seen["position"]
    north, east = frames.geodetic_to_ned(m.site, position.latitude_deg, position.longitude_deg)
    x, y = frames.ned_to_valley(m.site, north, east)
    assert math.hypot(float(x) - m.uavs[0].x_m, float(y) - m.uavs[0].y_m) < 0.05
    assert seen["mode"] == FlightMode.STABILIZED  # ArduPilot's STABILIZE, as MAVSDK names it
    assert seen["early_arm"] == ActionResult.FAILED  # MAV_RESULT_FAILED, as ArduPilot answers
    assert seen["offboard_mode"] == FlightMode.OFFBOARD
    # Model (3): v_max (2.5 m/s in the mission) at most, in the commanded direction.
    fast = seen["fast"]
    assert fast.east_m_s == pytest.approx(m.law.speed_max_m_s, abs=0.01)
    assert seen["moved_north_m"] == pytest.approx(0.0, abs=1e-3)  # due east, as commanded
    events = s.read_events()
    kinds = [e["event"] for e in events]
    assert kinds.count("arm") == 1 and "takeoff_complete" in kinds
    modes = [e["mode"] for e in events if e["event"] == "mode"]
    assert modes[-1] == "BRAKE" and "GUIDED" in modes
    counters = events[-1]["counters"]["uav"]["1"]
    assert counters["arm_refused"] >= 1 and counters["setpoints"] >= 2 and counters["malformed"] == 0

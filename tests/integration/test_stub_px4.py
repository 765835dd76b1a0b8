"""Our controller's PX4 bring-up (setpoint stream, OFFBOARD, arm, climb on setpoints) against the
autopilot stub's PX4 personality: two real processes over real MAVLink/UDP sockets, in lockstep and on
the wall clock at 5x."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from swarm.run.runner import free_udp_ports
from tests.integration import one_vehicle


@pytest.mark.parametrize("clock", ["lockstep", pytest.param("realtime-x5", marks=pytest.mark.wall_clock)])
def test_our_controller_brings_up_and_flies_a_px4_vehicle(tmp_path: Path, clock: str) -> None:
    timing = ["--lockstep"] if clock == "lockstep" else ["--speedup", "5"]
    path = one_vehicle.short_mission(tmp_path)
    port = free_udp_ports(1, contiguous=True)[0]
    with one_vehicle.stub(path, tmp_path, "--autopilot", "px4", *timing, "--base-port", str(port)):
        events = one_vehicle.fly_one(path, f"udpout:127.0.0.1:{port}", *timing)
    (connected,) = [e for e in events if e["event"] == "connected"]
    assert connected["autopilot"] == "px4"
    phases = [e["phase"] for e in events if e["event"] == "phase"]
    assert phases[:6] == ["connecting", "configuring", "streaming", "arming", "climbing", "hover"]
    (done,) = [e for e in events if e["event"] == "done"]
    stub_events = [json.loads(x) for x in (tmp_path / "events.jsonl").read_text().splitlines()]
    # What the stub saw while our controller flew it (after its last step the stub outlives it: the
    # stream stops, and PX4 holds in AUTO.LOITER; that is not the bring-up's doing).
    (law_start,) = [e for e in events if e["event"] == "law_start"]
    last_step = law_start["step"] + done["flown"]
    during = [e for e in stub_events if e["event"] not in ("start", "param", "end") and e["step"] <= last_step]
    # OFFBOARD once the stream stood, then lockstepped from the ground; never lost, never waited for.
    expected = ["mode", "lockstep_join", "arm", "takeoff", "liftoff"]
    if clock != "lockstep":
        expected.remove("lockstep_join")  # not logged on the wall clock
    assert [e["event"] for e in during] == expected, during
    assert during[0]["mode"] == "OFFBOARD"
    assert 8.0 < one_vehicle.moved_along_x_m(tmp_path) < 20 * 0.5 * 2.5

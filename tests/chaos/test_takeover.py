"""The pilot always wins (issue 11): a vehicle taken from its controller mid-flight during a real `swarm run`
(stub + six controllers in lockstep), by a ground station holding the run's keys (a second MAVLink system,
sysid 255, signing with the run's signing.key) and by the stub's RC stand-in. The run ends `vehicle_lost`
with exit 1, result.json says who was lost, why and when, the controller commanded its vehicle no more, and
the others flew on without a collision with it."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
import yaml

from swarm.io import results
from swarm.mavlink.link import connection, mavlink
from swarm.net import keys
from tests.conftest import MISSIONS

SWARM = str(Path(sys.executable).with_name("swarm"))
LOST_UAV = 3
DURATION_S = 40  # 80 steps: about 5 s of wall time in lockstep
QUICK = ("--timeout", "60")


def mission(tmp_path: Path) -> Path:
    d = yaml.safe_load((MISSIONS / "regular.yaml").read_text())
    d["duration_s"] = DURATION_S
    path = tmp_path / "short.yaml"
    path.write_text(yaml.safe_dump(d))
    return path


def swarm_run(tmp_path: Path, *args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [
            SWARM,
            "run",
            str(mission(tmp_path)),
            "--out",
            str(tmp_path / "run"),
            "--no-figure",
            "--no-recording",
            *QUICK,
            *args,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def finish(proc: subprocess.Popen[str], out: Path) -> tuple[int, dict[str, Any]]:
    stdout, _ = proc.communicate(timeout=90)
    res = json.loads((out / "result.json").read_text())
    assert res["ended"] != "running", stdout[-2000:]
    return proc.returncode, res


def wait_for_law(out: Path, uav: int, flown: int, proc: subprocess.Popen[str]) -> None:
    """Until UAV ``uav``'s controller reports ``flown`` steps of the law (it reports every 20)."""
    events = out / f"controller-{uav}.jsonl"
    deadline = time.monotonic() + 40
    while True:
        assert proc.poll() is None and time.monotonic() < deadline, "the run ended before the takeover"
        if events.exists():
            for line in events.read_text().splitlines():
                ev = json.loads(line)
                if ev["event"] == "progress" and ev["flown"] >= flown:
                    return
        time.sleep(0.02)


def ground_station(out: Path, uav: int) -> Any:
    """A ground station on UAV ``uav``'s vehicle: system 255 (not the controller's component), signing with the
    run's key, heard by the stub (a heartbeat makes it a link of its own)."""
    while not (out / "join.json").exists():
        time.sleep(0.02)
    join = json.loads((out / "join.json").read_text())
    conn = connection(join["mavlink"][str(uav)], source_system=255, source_component=mavlink.MAV_COMP_ID_MISSIONPLANNER)
    assert join["signed"] and join["signing_key_file"] == "signing.key"
    assert (out / "signing.key").stat().st_mode & 0o777 == 0o600 and (out / "peer.key").stat().st_mode & 0o777 == 0o600
    conn.setup_signing(keys.read_signing_key(out / join["signing_key_file"]), sign_outgoing=True)
    conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE)
    return conn


def acked(conn: Any, command: int) -> int:
    """The vehicle's answer to our command (its COMMAND_ACK comes to our link only)."""
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline:
        msg = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.5)
        if msg is not None and msg.command == command:
            return int(msg.result)
    raise AssertionError("no COMMAND_ACK")


def stub_counters(out: Path, uav: int) -> dict[str, int]:
    lines = (out / "stub-events.jsonl").read_text().splitlines()
    (end,) = [ev for ev in map(json.loads, lines) if ev["event"] == "end"]
    counters: dict[str, int] = end["counters"]["uav"][str(uav)]
    return counters


def check_lost(code: int, res: dict[str, Any], out: Path, reason: str) -> dict[str, Any]:
    assert code == 1 and res["ended"] == "vehicle_lost", res["ended"]
    (lost,) = res["lost_vehicles"]
    assert lost["uav"] == LOST_UAV and lost["reason"] == reason
    assert 0 < lost["time_s"] < DURATION_S and math.isfinite(lost["north"]) and math.isfinite(lost["x"])
    # The others flew on: no collision at all, the lost vehicle avoided; they went on well past where it stopped.
    assert res["collisions"] == 0, res["collision_episodes"]
    traj = results.read_trajectory_csv(out / "trajectory.csv")
    assert traj.steps == DURATION_S * 2 + 1
    others = [i for i in range(traj.n) if i != LOST_UAV - 1]
    assert min(traj.x_m[-1, i] for i in others) > lost["x"] + 3.0
    # The coverage window ends where the UAVs still under control got to, not where the lost one stopped.
    assert res["coverage_x"][1] > traj.x_m[-1, LOST_UAV - 1] + 3.0
    # The controller let go at once and for good: it flew the law no more, and said so to its peers.
    events = [json.loads(line) for line in (out / f"controller-{LOST_UAV}.jsonl").read_text().splitlines()]
    kinds = [e["event"] for e in events]
    assert kinds.count(reason) == 1 and {"event": "phase", "uav": LOST_UAV, "phase": "released"} in events
    done = events[kinds.index("done")]
    assert done["released"] == reason and done["flown"] == DURATION_S * 2
    return lost


@pytest.mark.wall_clock
def test_a_ground_station_disarms_a_vehicle_in_flight(tmp_path: Path) -> None:
    out = tmp_path / "run"
    proc = swarm_run(tmp_path)
    try:
        wait_for_law(out, LOST_UAV, 20, proc)
        gcs = ground_station(out, LOST_UAV)
        gcs.mav.command_long_send(
            LOST_UAV, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196, 0, 0, 0, 0, 0
        )  # ArduPilot disarms a flying copter only when forced
        assert acked(gcs, mavlink.MAV_CMD_COMPONENT_ARM_DISARM) == mavlink.MAV_RESULT_ACCEPTED
        gcs.close()
    finally:
        code, res = finish(proc, out)
    lost = check_lost(code, res, out, "disarmed")
    assert lost["armed"] is False
    counters = stub_counters(out, LOST_UAV)
    # Setpoints after the disarm: at most the one already on its way (the step's answer to telemetry that still
    # said armed); after the controller saw it, none.
    assert counters.get("setpoint_on_ground", 0) <= 1 and counters.get("setpoint_not_guided", 0) == 0


@pytest.mark.wall_clock
def test_a_ground_station_switches_a_vehicle_to_land(tmp_path: Path) -> None:
    out = tmp_path / "run"
    proc = swarm_run(tmp_path)
    try:
        wait_for_law(out, LOST_UAV, 20, proc)
        gcs = ground_station(out, LOST_UAV)
        gcs.mav.set_mode_send(LOST_UAV, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 9)  # LAND
        assert acked(gcs, mavlink.MAV_CMD_DO_SET_MODE) == mavlink.MAV_RESULT_ACCEPTED
        gcs.close()
    finally:
        code, res = finish(proc, out)
    lost = check_lost(code, res, out, "pilot_takeover")
    assert lost["mode"] == "LAND"
    counters = stub_counters(out, LOST_UAV)
    assert counters.get("setpoint_not_guided", 0) + counters.get("setpoint_on_ground", 0) <= 1
    # It landed and disarmed where the pilot put it down (the controller asked for nothing afterwards).
    stub_events = [json.loads(line) for line in (out / "stub-events.jsonl").read_text().splitlines()]
    assert any(e["event"] == "disarm" and e["uav"] == LOST_UAV and e["reason"] == "landed" for e in stub_events)
    landed = next(i for i, e in enumerate(stub_events) if e.get("mode") == "LAND")
    assert not any(e["event"] == "mode" and e["uav"] == LOST_UAV for e in stub_events[landed + 1 :])


@pytest.mark.wall_clock
def test_the_rc_stand_in_switches_a_vehicle_to_loiter(tmp_path: Path) -> None:
    out = tmp_path / "run"
    code, res = finish(swarm_run(tmp_path, "--rc-switch", f"{LOST_UAV}@12:LOITER"), out)
    lost = check_lost(code, res, out, "pilot_takeover")
    assert lost["mode"] == "LOITER"
    counters = stub_counters(out, LOST_UAV)
    # Flipped at a step boundary: the step's telemetry shows it, so not one setpoint came after it.
    assert counters["rc_switches"] == 1 and counters.get("setpoint_not_guided", 0) == 0
    traj = results.read_trajectory_csv(out / "trajectory.csv")
    k = round(lost["time_s"] / 0.5)
    # LOITER holds where the pilot took it.
    moved = math.hypot(
        traj.x_m[-1, LOST_UAV - 1] - traj.x_m[k, LOST_UAV - 1], traj.y_m[-1, LOST_UAV - 1] - traj.y_m[k, LOST_UAV - 1]
    )
    assert moved < 1.0

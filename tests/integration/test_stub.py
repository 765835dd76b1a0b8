"""The autopilot stub as a real process on real sockets, flown by real pymavlink clients.

Each test starts `python -m autopilot_stub` on ports the system picks (``--base-port 0``) and parses
the lines it prints. Lockstep or a high speedup keeps simulated seconds cheap; nothing is timed.
"""

from __future__ import annotations

import json
import math
import os
import random
import selectors
import signal
import socket
import struct
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink is imported: it picks the protocol then

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from swarm.core import dynamics, frames
from swarm.io import results
from swarm.mission import loader as mission
from swarm.run import sim
from swarm.run.runner import free_udp_ports
from tests.conftest import MISSIONS

M = mavlink

REGULAR = MISSIONS / "regular.yaml"
GUIDED = 4
VELOCITY_YAW = 2503


@dataclass
class StubProcess:
    popen: subprocess.Popen[bytes]
    urls: dict[int, dict[str, str]]
    truth: Path
    events: Path
    lines: list[str] = field(default_factory=list)

    def stop(self, sig: int = signal.SIGTERM) -> int:
        if self.popen.poll() is None:
            self.popen.send_signal(sig)
        return self.popen.wait(timeout=20)

    def read_events(self) -> list[dict[str, Any]]:
        return [json.loads(line) for line in self.events.read_text().splitlines()]


def free_port(count: int = 1) -> int:
    """The first of ``count`` consecutive free ports, below the ephemeral range: tests run beside each other."""
    return free_udp_ports(count, contiguous=True)[0]


@contextmanager
def stub(tmp_path: Path, *args: str, mission_file: Path = REGULAR) -> Iterator[StubProcess]:
    """Run the stub; yield once it printed ``ready``; stop it (SIGTERM) afterwards."""
    truth, events = tmp_path / "truth.csv", tmp_path / "events.jsonl"
    argv = [sys.executable, "-m", "autopilot_stub", str(mission_file), "--truth", str(truth), "--events", str(events)]
    if "--base-port" not in args:
        argv += ["--base-port", "0"]
    popen = subprocess.Popen(
        [*argv, *args], stdout=subprocess.PIPE, stderr=(tmp_path / "stub.log").open("wb"), cwd=tmp_path
    )
    proc = StubProcess(popen, {}, truth, events)
    try:
        assert popen.stdout is not None
        sel = selectors.DefaultSelector()
        sel.register(popen.stdout, selectors.EVENT_READ)
        deadline = time.monotonic() + 30
        pending = b""
        while not proc.lines or not proc.lines[-1].startswith("ready"):
            assert time.monotonic() < deadline and popen.poll() is None, (tmp_path / "stub.log").read_text()
            if sel.select(0.5):
                pending += os.read(popen.stdout.fileno(), 65536)
                *done, pending = pending.split(b"\n")
                proc.lines += [ln.decode() for ln in done]
        sel.close()
        for line in proc.lines:
            parts = line.split()
            if parts[0] == "vehicle":
                proc.urls[int(parts[1])] = dict(zip(parts[2::2], parts[3::2], strict=True))
        yield proc
    finally:
        proc.stop()


def connect(url: str) -> Any:
    conn = mavutil.mavlink_connection(url, source_system=255, source_component=190, dialect="ardupilotmega")
    conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE)
    return conn


def wait(conn: Any, kind: str | list[str], until: Callable[[Any], bool] = lambda m: True, timeout: float = 10) -> Any:
    deadline = time.monotonic() + timeout
    while True:
        left = deadline - time.monotonic()
        assert left > 0, f"no {kind} within {timeout} s"
        msg = conn.recv_match(type=kind, blocking=True, timeout=left)
        if msg is not None and until(msg):
            return msg


def command(conn: Any, sysid: int, cmd: int, *p: float) -> int:
    params = [*p, *[0.0] * (7 - len(p))]
    conn.mav.command_long_send(sysid, 1, cmd, 0, *params)
    return int(wait(conn, "COMMAND_ACK", lambda m: m.command == cmd).result)


def bring_up(conn: Any, sysid: int, alt: float = 10.0, intervals_s: float = 0.5) -> None:
    """What a controller does on ArduPilot: streams, GUIDED, arm, take off, wait until in the air."""
    for msg_id in (
        M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
        M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
        M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    ):
        assert command(conn, sysid, M.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, intervals_s * 1e6) == M.MAV_RESULT_ACCEPTED
    assert command(conn, sysid, M.MAV_CMD_DO_SET_MODE, 1, GUIDED) == M.MAV_RESULT_ACCEPTED
    wait(conn, "SYS_STATUS", lambda m: bool(m.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK))
    assert command(conn, sysid, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert command(conn, sysid, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, alt) == 0
    wait(conn, "EXTENDED_SYS_STATE", lambda m: m.landed_state == M.MAV_LANDED_STATE_IN_AIR)


def setpoint(conn: Any, sysid: int, stamp_ms: int, vn: float, ve: float, yaw: float = 0.0) -> None:
    conn.mav.set_position_target_local_ned_send(
        stamp_ms, sysid, 1, M.MAV_FRAME_LOCAL_NED, VELOCITY_YAW, 0, 0, 0, vn, ve, 0, 0, 0, 0, yaw, 0
    )


def test_a_pymavlink_client_flies_a_vehicle_in_lockstep(tmp_path: Path) -> None:
    m = mission.load(REGULAR)
    site = m.site
    with stub(tmp_path, "--lockstep", "--lockstep-timeout", "0.05", "--param", "STUB_READY_S=600") as s:
        line = s.lines[0].split()
        assert line[:4] == ["vehicle", "1", "sysid", "1"] and line[5].startswith("udpout:127.0.0.1:")
        assert len(s.urls) == 6 and s.lines[-1].startswith("ready 6 vehicles, lockstep")
        conn = connect(s.urls[1]["url"])
        hb = wait(conn, "HEARTBEAT", lambda h: h.get_srcSystem() == 1)
        assert (hb.type, hb.autopilot, hb.custom_mode) == (M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, 0)
        gpi = wait(conn, "GLOBAL_POSITION_INT")
        north, east = frames.geodetic_to_ned(site, gpi.lat * 1e-7, gpi.lon * 1e-7)
        x, y = frames.ned_to_valley(site, north, east)
        assert math.hypot(float(x) - m.uavs[0].x_m, float(y) - m.uavs[0].y_m) < 0.02
        # Not ready yet (the EKF needs STUB_READY_S): arming is refused, with a reason.
        conn.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        text = wait(conn, "STATUSTEXT")  # the reason comes first, as ArduPilot sends it
        ack = wait(conn, "COMMAND_ACK")
        assert text.text.startswith("PreArm") and ack.result == M.MAV_RESULT_FAILED
        conn.mav.param_set_send(1, 1, b"STUB_READY_S", 0.0, M.MAV_PARAM_TYPE_REAL32)
        assert wait(conn, "PARAM_VALUE", lambda p: p.param_id == "STUB_READY_S").param_value == 0.0
        bring_up(conn, 1)
        # Fly: each step answers the telemetry of its time, echoing time_boot_ms.
        wanted = [(0.0, 1.0), (0.0, 1.0), (math.pi / 2, 1.0), (math.pi / 2, 1.0), (0.7, 10.0), (0.7, 0.1)]
        flown_from: int | None = None
        stamps: list[int] = []

        def new_step(g: Any) -> bool:
            return g.time_boot_ms % 500 == 0 and g.time_boot_ms not in stamps

        for heading, speed in wanted:
            pos = wait(
                conn, "GLOBAL_POSITION_INT", lambda g: g.time_boot_ms % 500 == 0 and g.time_boot_ms not in stamps
            )
            stamps.append(pos.time_boot_ms)
            flown_from = flown_from or pos.time_boot_ms // 500
            vn, ve = frames.velocity_ned(site, heading, speed)
            setpoint(conn, 1, pos.time_boot_ms, float(vn), float(ve), float(frames.heading_to_yaw(site, heading)))
        assert np.all(np.diff(stamps) == 500)  # lockstep: every step, none skipped
        # Then silence: after GUID_TIMEOUT the vehicle brakes to a hover.
        wait(conn, "LOCAL_POSITION_NED", lambda p: p.time_boot_ms > stamps[-1] + 4000 and p.vx == 0 and p.vy == 0)
        conn.close()
    assert s.popen.returncode == 0
    traj = results.read_trajectory_csv(s.truth)
    assert flown_from is not None
    k = flown_from
    p = m.law
    px, py, h = float(traj.x_m[k, 0]), float(traj.y_m[k, 0]), float(traj.heading_rad[k, 0])
    expected_heading = [0.0, 0.0, p.max_turn_rad, 2 * p.max_turn_rad, 2 * p.max_turn_rad - p.max_turn_rad, 0.7]
    expected_speed = [1.0, 1.0, 1.0, 1.0, p.speed_max_m_s, 0.1]  # below v_min: flown (the safety filter slows)
    assert h == 0.0
    for j, (eh, ev) in enumerate(zip(expected_heading, expected_speed, strict=True)):
        nx, ny = dynamics.advance(np.array([px]), np.array([py]), np.array([eh]), np.array([ev]), m.period_s)
        px, py = float(nx[0]), float(ny[0])
        assert math.isclose(traj.heading_rad[k + j + 1, 0], eh, abs_tol=1e-5), j
        assert math.isclose(traj.speed_m_s[k + j + 1, 0], ev, rel_tol=1e-5), j
        assert math.hypot(traj.x_m[k + j + 1, 0] - px, traj.y_m[k + j + 1, 0] - py) < 1e-4, j
    end = traj.steps - 1
    assert traj.speed_m_s[end, 0] == 0.0
    events = s.read_events()
    kinds = [e["event"] for e in events]
    assert kinds[0] == "start" and kinds[-1] == "end" and events[-1]["reason"] == "SIGTERM"
    assert "lockstep_join" in kinds and "guid_timeout" in kinds and "lockstep_timeout" in kinds
    counters = events[-1]["counters"]["uav"]["1"]
    assert counters["arm_refused"] == 1 and counters["setpoints"] == len(wanted) and counters["malformed"] == 0


def test_lockstep_reproduces_the_in_process_engine(tmp_path: Path) -> None:
    """Six pymavlink clients hover their vehicles until all are up, then each flies the commands that
    swarm.run.sim computed for its UAV: the stub's ground truth is swarm.run.sim's trajectory."""
    m = mission.load(REGULAR)
    steps = 40
    ref = sim.run(m, steps=steps).trajectory
    with stub(tmp_path, "--lockstep", "--lockstep-timeout", "10") as s:
        conns = {i: connect(s.urls[i]["url"]) for i in range(1, 7)}
        for i, c in conns.items():
            bring_up(c, i)
        start_ms: int | None = None
        done: set[int] = set()
        answered: dict[int, int] = {}
        sel = selectors.DefaultSelector()
        for i, c in conns.items():
            sel.register(c.port, selectors.EVENT_READ, i)
        deadline = time.monotonic() + 60
        while len(done) < 6:
            assert time.monotonic() < deadline
            for key, _ in sel.select(1.0):
                i = key.data
                while (msg := conns[i].recv_match(blocking=False)) is not None:
                    if msg.get_type() != "GLOBAL_POSITION_INT" or msg.time_boot_ms % 500:
                        continue
                    t = msg.time_boot_ms
                    if answered.get(i) == t:
                        continue
                    answered[i] = t
                    if start_ms is None and len(answered) == 6:
                        start_ms = max(answered.values()) + 1000  # every vehicle hovers in the lockstep by then
                    if start_ms is None or t < start_ms:
                        setpoint(conns[i], i, t, 0.0, 0.0)  # hold
                        continue
                    j = (t - start_ms) // 500
                    if j >= steps:
                        done.add(i)
                        setpoint(conns[i], i, t, 0.0, 0.0)
                        continue
                    vn, ve = frames.velocity_ned(m.site, ref.heading_rad[j + 1, i - 1], ref.speed_m_s[j + 1, i - 1])
                    setpoint(conns[i], i, t, float(vn), float(ve))
        for c in conns.values():
            c.close()
    assert start_ms is not None
    traj = results.read_trajectory_csv(s.truth)
    k0 = start_ms // 500
    got_x, got_y = traj.x_m[k0 : k0 + steps + 1], traj.y_m[k0 : k0 + steps + 1]
    # float32 velocities on the wire: below a micrometre over the flight
    np.testing.assert_allclose(got_x, ref.x_m, atol=1e-5)
    np.testing.assert_allclose(got_y, ref.y_m, atol=1e-5)
    assert "lockstep_timeout" not in [e["event"] for e in s.read_events()]


def _frame(mav: Any, msg: Any) -> bytes:
    return bytes(msg.pack(mav))


def test_malformed_input_is_counted_and_dropped(tmp_path: Path) -> None:
    rnd = random.Random(3)
    mav = M.MAVLink(None, srcSystem=255, srcComponent=190)
    good = _frame(mav, M.MAVLink_command_long_message(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0))
    kinds: dict[str, int] = {"bad_prefix": 0, "bad_crc": 0, "truncated": 0, "unknown_id": 0, "nan_params": 0}
    datagrams: list[bytes] = []
    for k in range(10_000):
        kind = list(kinds)[k % 5]
        kinds[kind] += 1
        if kind == "bad_prefix":  # random bytes that never start a frame
            datagrams.append(bytes(rnd.choice([b for b in range(256) if b not in (0xFD, 0xFE)]) for _ in range(40)))
        elif kind == "bad_crc":
            f = bytearray(good)
            f[-1] ^= 0x5A
            datagrams.append(bytes(f))
        elif kind == "truncated":
            datagrams.append(good[: rnd.randrange(3, len(good) - 1)])
        elif kind == "unknown_id":
            payload = bytes(rnd.randrange(256) for _ in range(8))
            msgid = 0xBEEF0 + rnd.randrange(16)  # no such message in any dialect
            header = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, 0, 255, 190, msgid & 0xFFFF, msgid >> 16)
            datagrams.append(header + payload + b"\x00\x00")
        else:  # a command with NaN where a number is needed (as MAVSDK sends for PX4)
            nan = math.nan
            datagrams.append(
                _frame(
                    mav,
                    M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, nan, nan, 0, 0, 0, 0, 0),
                )
            )
    with stub(tmp_path, "--speedup", "1", "--vehicles", "1") as s:
        port = int(s.urls[1]["url"].rsplit(":", 1)[1])
        raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        raw.settimeout(5)
        acks = 0
        for start in range(0, len(datagrams), 200):
            for d in datagrams[start : start + 200]:
                raw.sendto(d, ("127.0.0.1", port))
            # In step with the stub, so no datagram is lost in a full socket buffer: wait for its answer.
            raw.sendto(good, ("127.0.0.1", port))
            parser = M.MAVLink(None)
            while True:
                data = raw.recv(65535)
                msgs = parser.parse_buffer(data) or []
                acks += sum(
                    1 for x in msgs if x.get_type() == "COMMAND_ACK" and x.command == M.MAV_CMD_COMPONENT_ARM_DISARM
                )
                if any(x.get_type() == "AUTOPILOT_VERSION" for x in msgs):
                    break
        # Still answering, and SYS_STATUS counts the errors (errors_comm).
        conn = connect(s.urls[1]["url"])
        status = wait(conn, "SYS_STATUS")
        assert status.errors_comm == 10_000
        assert command(conn, 1, M.MAV_CMD_DO_SET_MODE, 1, GUIDED) == M.MAV_RESULT_ACCEPTED
        conn.close()
        raw.close()
    assert acks == kinds["nan_params"]  # each refused with MAV_RESULT_DENIED, never silently
    counters = s.read_events()[-1]["counters"]["uav"]["1"]
    for kind, n in kinds.items():
        assert counters[kind] == n, (kind, counters)
    assert counters["malformed"] == 10_000


def test_tcp_endpoints_and_a_ground_station_output(tmp_path: Path) -> None:
    gcs = free_port(2)
    with stub(tmp_path, "--tcp", "--speedup", "20", "--vehicles", "2", "--gcs-base-port", str(gcs)) as s:
        assert s.urls[1]["url"].startswith("tcp:127.0.0.1:") and s.urls[1]["gcs"] == f"udpin:127.0.0.1:{gcs}"
        # The ground station listens; the vehicle sends to it first.
        station = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs + 1}", source_system=254, dialect="ardupilotmega")
        assert wait(station, "HEARTBEAT").get_srcSystem() == 2
        conn = mavutil.mavlink_connection(s.urls[2]["url"], source_system=255, dialect="ardupilotmega")
        conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE)
        assert wait(conn, "HEARTBEAT").get_srcSystem() == 2
        assert command(conn, 2, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 50_000) == 0
        first = wait(conn, "ATTITUDE")
        second = wait(conn, "ATTITUDE")
        assert second.time_boot_ms - first.time_boot_ms == 50
        # The ground station's link keeps its own (default, 2 Hz) rate.
        a = wait(station, "ATTITUDE")
        b = wait(station, "ATTITUDE")
        assert b.time_boot_ms - a.time_boot_ms == 500
        conn.mav.param_request_read_send(2, 1, b"SYSID_THISMAV", -1)
        assert wait(conn, "PARAM_VALUE").param_value == 2
        conn.close()
        station.close()


def test_udp_out_for_clients_that_listen(tmp_path: Path) -> None:
    out = free_port()
    with stub(tmp_path, "--speedup", "20", "--vehicles", "1", "--udp-out-base-port", str(out)) as s:
        assert s.urls[1]["out"] == f"udpin:127.0.0.1:{out}"
        conn = mavutil.mavlink_connection(s.urls[1]["out"], source_system=255, dialect="ardupilotmega")
        wait(conn, "HEARTBEAT")
        assert command(conn, 1, M.MAV_CMD_DO_SET_MODE, 1, GUIDED) == M.MAV_RESULT_ACCEPTED
        assert wait(conn, "HEARTBEAT", lambda h: h.custom_mode == GUIDED).base_mode & M.MAV_MODE_FLAG_GUIDED_ENABLED
        conn.close()


def test_the_command_line_fails_clearly(tmp_path: Path) -> None:
    def run(*args: str) -> subprocess.CompletedProcess[str]:
        cmd = [sys.executable, "-m", "autopilot_stub", *args, "--no-truth"]
        return subprocess.run(cmd, capture_output=True, text=True, timeout=60, check=False, cwd=tmp_path)

    bad = tmp_path / "bad.yaml"
    bad.write_text(REGULAR.read_text().replace("speed_max: 2.5", "speed_max: fast"))
    proc = run(str(bad))
    assert proc.returncode == 2 and proc.stderr.startswith(f"error: {bad}: law.speed_max: expected")
    assert proc.stderr.count("\n") == 1 and proc.stdout == ""
    assert run(str(REGULAR), "--vehicles", "7").returncode == 2
    assert "GUID_TIMEOUT: expected a value in" in run(str(REGULAR), "--param", "GUID_TIMEOUT=100").stderr
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        port = taken.getsockname()[1]
        proc = run(str(REGULAR), "--base-port", str(port - 2))  # vehicle 3 would need it
        assert proc.returncode == 1
        assert f"cannot bind UDP 127.0.0.1:{port} for vehicle 3" in proc.stderr and "Traceback" not in proc.stderr

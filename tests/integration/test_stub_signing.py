"""MAVLink 2 signing end to end, on real processes and sockets: a signed stub flies for a pymavlink client
with the key and for nobody else; unsigned, wrongly signed, replayed and stale setpoints change nothing and
are counted; `swarm run` with a secrets file flies on signed links only."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import yaml

from swarm.core import frames
from swarm.mavlink.link import connection, mavlink
from swarm.mission import loader as mission
from swarm.net import signing
from tests.conftest import MISSIONS
from tests.integration.test_stub import REGULAR, bring_up, stub, wait

M = mavlink
KEY = bytes(range(7, 39))
SWARM = str(Path(sys.executable).with_name("swarm"))


def signed_client(url: str, key: bytes) -> Any:
    """A pymavlink ground station that signs with ``key`` and, as pymavlink does with a key, takes only
    frames signed with it."""
    conn = connection(url, source_system=255, source_component=190)
    conn.setup_signing(key, sign_outgoing=True)
    conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE)
    return conn


def setpoint_msg(stamp_ms: int, vn: float, ve: float) -> Any:
    return M.MAVLink_set_position_target_local_ned_message(
        stamp_ms, 1, 1, M.MAV_FRAME_LOCAL_NED, 2503, 0, 0, 0, vn, ve, 0, 0, 0, 0, 0, 0
    )


def forger(key: bytes | None, timestamp: int, component: int = 190) -> Any:
    mav = M.MAVLink(None, srcSystem=255, srcComponent=component)
    if key is not None:
        mav.signing.secret_key, mav.signing.sign_outgoing, mav.signing.timestamp = key, True, timestamp
    return mav


def key_file(tmp_path: Path, key: bytes = KEY) -> Path:
    path = tmp_path / "signing.key"
    path.write_text(key.hex() + "\n")
    path.chmod(0o600)  # key files readable by others are refused
    return path


def _next_step(conn: Any, seen: list[int]) -> Any:
    """The LOCAL_POSITION_NED of the next step boundary (a lockstep burst) not seen yet."""
    msg = wait(conn, "LOCAL_POSITION_NED", lambda p: p.time_boot_ms % 500 == 0 and p.time_boot_ms not in seen)
    seen.append(msg.time_boot_ms)
    return msg


def test_a_signed_stub_flies_for_a_client_with_the_key(tmp_path: Path) -> None:
    m = mission.load(REGULAR)
    args = ("--vehicles", "1", "--lockstep", "--param", "STUB_READY_S=1", "--signing-key-file")
    with stub(tmp_path, *args, str(key_file(tmp_path))) as s:
        assert ", signed" in s.lines[-1]
        # A client without the key gets nothing at all back: its frames open no link.
        port = int(s.urls[1]["url"].rsplit(":", 1)[1])
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as stranger:
            stranger.settimeout(0.5)
            hb = M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3)
            stranger.sendto(bytes(hb.pack(forger(None, 0))), ("127.0.0.1", port))
            try:
                got: bytes | None = stranger.recv(65535)
            except TimeoutError:
                got = None
            assert got is None
        conn = signed_client(s.urls[1]["url"], KEY)
        bring_up(conn, 1)  # arm and take off: every command acknowledged over signed frames
        seen: list[int] = []
        _next_step(conn, seen)
        conn.mav.send(setpoint_msg(seen[-1], 0.0, 0.0))  # hover: lockstepped from here, whole steps
        start = _next_step(conn, seen)
        vn, ve = (float(v) for v in frames.velocity_ned(m.site, 0.0, 2.0))
        for _ in range(6):
            conn.mav.send(setpoint_msg(seen[-1], vn, ve))
            last = _next_step(conn, seen)
        assert abs(last.vx - vn) < 1e-3 and abs(last.vy - ve) < 1e-3
        assert abs((last.x - start.x) - 6 * 0.5 * vn) < 1e-3 and abs((last.y - start.y) - 6 * 0.5 * ve) < 1e-3
        assert conn.mav.signing.goodsig_count > 50 and conn.mav.signing.badsig_count == 0
        conn.close()
    end = s.read_events()[-1]
    assert s.read_events()[0]["signing"] is True and KEY.hex() not in s.events.read_text()
    counters = end["counters"]["uav"]["1"]
    assert counters["signing_unsigned"] == 1 and counters["signing_rejected"] == 1  # the stranger's heartbeat
    assert counters["setpoints"] == 7 and counters["malformed"] == 0


def test_unsigned_wrongly_signed_replayed_and_stale_setpoints_change_nothing(tmp_path: Path) -> None:
    args = ("--vehicles", "1", "--lockstep", "--lockstep-timeout", "20", "--param", "STUB_READY_S=1")
    with stub(tmp_path, *args, "--signing-key-file", str(key_file(tmp_path))) as s:
        port = int(s.urls[1]["url"].rsplit(":", 1)[1])
        conn = signed_client(s.urls[1]["url"], KEY)
        bring_up(conn, 1)
        seen: list[int] = []
        _next_step(conn, seen)
        conn.mav.send(setpoint_msg(seen[-1], 0.0, 0.0))  # hover, lockstepped: each step waits for its answer
        here = _next_step(conn, seen)
        now = signing.timestamp_now()
        fast = setpoint_msg(seen[-1], 2.0, 0.0)
        attacks = [
            bytes(fast.pack(forger(None, 0))),  # unsigned
            # wrongly signed, on the client's own stream and far in the future: must not lock the client out
            bytes(fast.pack(forger(bytes(32 * [9]), now + 10**9))),
            bytes(fast.pack(forger(KEY, now - 120 * 100_000, component=192))),  # a new stream 2 minutes old
        ]
        genuine = bytes(setpoint_msg(seen[-1], 0.0, 0.0).pack(forger(KEY, now + 500, component=193)))
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as raw:
            for frame in attacks:
                raw.sendto(frame, ("127.0.0.1", port))
            # None of them answers the step: the lockstepped world still waits (it would fly 2 m/s otherwise).
            early = conn.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.5)
            assert early is None or early.time_boot_ms == here.time_boot_ms, early
            raw.sendto(genuine, ("127.0.0.1", port))  # a hold signed with the key answers it
            after = _next_step(conn, seen)
            raw.sendto(genuine, ("127.0.0.1", port))  # the same bytes again: a replay
            time.sleep(0.2)
        assert (after.vx, after.vy) == (0.0, 0.0)
        assert abs(after.x - here.x) < 1e-6 and abs(after.y - here.y) < 1e-6
        # The genuine client is still obeyed: the forged future timestamp did not poison its stream.
        conn.mav.send(setpoint_msg(seen[-1], 1.0, 0.0))
        flown = _next_step(conn, seen)
        assert abs(flown.vx - 1.0) < 1e-3
        conn.close()
    counters = s.read_events()[-1]["counters"]["uav"]["1"]
    assert counters["signing_unsigned"] == 1 and counters["signing_bad_signature"] == 1
    assert counters["signing_stale_timestamp"] == 1 and counters["signing_replayed"] == 1
    assert counters["signing_rejected"] == 4 and counters["malformed"] == 0
    assert "lockstep_timeout" not in [e["event"] for e in s.read_events()]


def test_a_bad_signing_key_file_is_refused(tmp_path: Path) -> None:
    short = tmp_path / "short.key"
    short.write_text("abcd\n")
    short.chmod(0o600)
    cmd = [sys.executable, "-m", "autopilot_stub", str(REGULAR), "--no-truth", "--signing-key-file", str(short)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=60, check=False, cwd=tmp_path)
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr == (
        f"error: {short}: expected a MAVLink signing key: 32 raw bytes or 64 hex digits, got 5 bytes (4 hex digits)\n"
    )


def _tlog_frames(path: Path) -> list[bytes]:
    """The raw frames of a .tlog (an 8-byte timestamp before each)."""
    data, out, i = path.read_bytes(), [], 0
    while i + 10 <= len(data):
        frame_start = i + 8
        length = data[frame_start + 1]
        size = 10 + length + 2 + (13 if data[frame_start + 2] & 1 else 0)
        out.append(data[frame_start : frame_start + size])
        i = frame_start + size
    return out


def test_swarm_run_with_a_secrets_file_flies_on_signed_links(tmp_path: Path) -> None:
    keys_dir = tmp_path / "keys"
    keys_dir.mkdir()
    (keys_dir / "signing.key").write_bytes(KEY)
    (keys_dir / "peer.key").write_text("a swarm secret\n")
    (keys_dir / "run.yaml").write_text("mavlink_signing_key_file: signing.key\npeer_key_file: peer.key\n")
    for f in keys_dir.iterdir():
        f.chmod(0o600)  # key and secrets files readable by others are refused
    d = yaml.safe_load((MISSIONS / "regular.yaml").read_text())
    d["duration_s"] = 20
    d["secrets"] = "keys/run.yaml"
    path = tmp_path / "signed.yaml"
    path.write_text(yaml.safe_dump(d))
    out = tmp_path / "run"
    proc = subprocess.run(
        [SWARM, "run", str(path), "--out", str(out), "--no-figure", "--no-recording", "--wind", "0.05"],
        capture_output=True,
        text=True,
        timeout=180,
        check=False,
    )
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    res = json.loads((out / "result.json").read_text())
    assert res["ended"] == "completed" and res["collisions"] == 0 and res["steps"] == 40
    events = [json.loads(x) for x in (out / "stub-events.jsonl").read_text().splitlines()]
    assert events[0]["signing"] is True and events[0]["wind"]["sigma_m_s"] == 0.05
    for uav, c in events[-1]["counters"]["uav"].items():
        assert c["signing_rejected"] == 0 and c["setpoints"] > 40, (uav, c)
    for i in range(1, 7):
        tlog = _tlog_frames(out / f"uav-{i}.tlog")
        assert len(tlog) > 1000
        assert all(f[0] == signing.MAGIC_V2 and f[2] & signing.INCOMPAT_SIGNED for f in tlog)  # signed, each
        verifier = signing.Verifier(KEY, 0)
        assert all(verifier.check(f) is None for f in tlog)  # with our key, each newer than the last
        done = [json.loads(x) for x in (out / f"controller-{i}.jsonl").read_text().splitlines()]
        (last,) = [e for e in done if e["event"] == "done"]
        assert last["flown"] == 40 and last["link"].get("signing_rejected", 0) == 0
        assert not any(k.startswith("mac") or "mac" in k for k in last["counts"]), last["counts"]
    # Keys stay off every command line: the processes were given file paths.
    logs = " ".join(p.read_text() for p in out.glob("*.log")) + proc.stdout + proc.stderr
    assert KEY.hex() not in logs and "a swarm secret" not in logs


def test_swarm_run_refuses_a_bad_secrets_file_before_it_starts_anything(tmp_path: Path) -> None:
    d = yaml.safe_load((MISSIONS / "regular.yaml").read_text())
    d["secrets"] = "missing.yaml"
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump(d))
    out = tmp_path / "run"
    proc = subprocess.run([SWARM, "run", str(path), "--out", str(out)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and not out.exists()
    assert (
        proc.stderr == f"error: {tmp_path / 'missing.yaml'}: cannot read the secrets file: No such file or directory\n"
    )
    bad = tmp_path / "bad.key"
    bad.write_text("not a key")
    bad.chmod(0o600)
    controller = [SWARM, "controller", str(MISSIONS / "regular.yaml"), "--uav", "1", "--mavlink", "udpout:127.0.0.1:9"]
    proc = subprocess.run(
        [*controller, "--signing-key-file", str(bad)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2 and proc.stderr.startswith(f"error: {bad}: expected a MAVLink signing key")

"""`swarm keys` end to end, on real processes and sockets: a key made by `swarm keys new` is put on the autopilot
stub's vehicles with SETUP_SIGNING and checked; before, the vehicles take unsigned frames; after, only frames
signed with the key; an armed vehicle is left alone (and the stub itself refuses a key while armed); keys are
rotated and taken off; every command refuses a key or secrets file that others can read."""

from __future__ import annotations

import socket
import subprocess
import sys
from pathlib import Path
from typing import Any

import yaml

from swarm.mavlink.link import mavlink
from swarm.net import keys, signing
from tests.conftest import MISSIONS
from tests.integration.test_stub import REGULAR, bring_up, command, connect, stub, wait

M = mavlink
SWARM = str(Path(sys.executable).with_name("swarm"))
STUB = [sys.executable, "-m", "autopilot_stub"]
READY = ("--lockstep", "--param", "STUB_READY_S=1")


def swarm(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run([SWARM, *args], capture_output=True, text=True, timeout=timeout, check=False)


def keys_cmd(*args: str) -> subprocess.CompletedProcess[str]:
    """`swarm keys ARGS` with room per vehicle for a machine under load (the default is 5 s); a test that
    expects a vehicle to answer nothing gives its own --timeout."""
    return swarm("keys", *args, *(() if "--timeout" in args else ("--timeout", "30")))


def new_key(path: Path) -> bytes:
    proc = swarm("keys", "new", str(path))
    assert (
        proc.returncode == 0
        and proc.stdout == f"new signing key in {path} (mode 0600; it serves as a peer key file too)\n"
    )
    assert path.stat().st_mode & 0o777 == 0o600
    return keys.read_signing_key(path)


def port_of(url: str) -> int:
    return int(url.rsplit(":", 1)[1])


def request(command_id: int, key: bytes | None, component: int) -> bytes:
    """A COMMAND_LONG to vehicle 1 as raw bytes: unsigned, or signed with ``key`` on a stream of its own."""
    mav = M.MAVLink(None, srcSystem=255, srcComponent=component)
    if key is not None:
        sign = mav.signing
        sign.secret_key, sign.sign_outgoing, sign.timestamp = key, True, signing.timestamp_now()
    return bytes(M.MAVLink_command_long_message(1, 1, command_id, 0, 148, 0, 0, 0, 0, 0, 0).pack(mav))


def acks_until(port: int, frames: list[bytes], last_command: int) -> list[tuple[Any, bytes]]:
    """Send ``frames`` from one socket, in order; every COMMAND_ACK (and its frame) that comes back, up to the
    one answering ``last_command``. The stub takes one socket's datagrams in order, so an ACK for an earlier
    frame would come first."""
    parser = M.MAVLink(None)
    parser.robust_parsing = True
    got: list[tuple[Any, bytes]] = []
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.settimeout(30)
        for frame in frames:
            sock.sendto(frame, ("127.0.0.1", port))
        while not got or got[-1][0].command != last_command:
            for msg in parser.parse_buffer(sock.recv(65535)) or []:
                if msg.get_type() == "COMMAND_ACK":
                    got.append((msg, bytes(msg.get_msgbuf())))
    return got


def test_swarm_keys_sets_the_key_on_every_vehicle_of_a_mission_and_they_take_only_signed_frames(
    tmp_path: Path,
) -> None:
    with stub(tmp_path, *READY) as s:
        urls = [s.urls[i]["url"] for i in range(1, 7)]
        # Before: a vehicle without a key takes an unsigned request and answers unsigned.
        first = [request(M.MAV_CMD_REQUEST_MESSAGE, None, 190)]
        ((ack, frame),) = acks_until(port_of(urls[0]), first, M.MAV_CMD_REQUEST_MESSAGE)
        assert ack.result == M.MAV_RESULT_ACCEPTED and not signing.is_signed(frame)
        (tmp_path / "keys").mkdir()
        key = new_key(tmp_path / "keys" / "signing.key")
        secrets = tmp_path / "keys" / "run.yaml"
        secrets.write_text("mavlink_signing_key_file: signing.key\n")
        secrets.chmod(0o600)
        d = yaml.safe_load(REGULAR.read_text())
        d["vehicles"], d["secrets"] = urls, "keys/run.yaml"
        path = tmp_path / "field.yaml"
        path.write_text(yaml.safe_dump(d))

        proc = keys_cmd("setup", str(path))
        assert proc.returncode == 0, proc.stdout + proc.stderr
        lines = proc.stdout.splitlines()
        assert lines[:6] == [
            f"UAV {i} {url} (system {i}): signing on: a request signed with the key was answered signed with it "
            "(before: unsigned)"
            for i, url in enumerate(urls, start=1)
        ]
        assert lines[6:] == ["signing on on 6 of 6 vehicles"] and proc.stderr == ""

        # After: unsigned and wrongly signed requests are dropped; the one signed with the key is answered, and
        # the answer is signed with it.
        wrong = bytes(range(2, 34))
        frames = [
            request(M.MAV_CMD_REQUEST_MESSAGE, None, 190),
            request(M.MAV_CMD_GET_HOME_POSITION, wrong, 191),
            request(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, key, 192),
        ]
        ((ack, frame),) = acks_until(port_of(urls[0]), frames, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        assert signing.Verifier(key, 0).check(frame) is None
        # Provisioning again with the same key is harmless.
        again = keys_cmd("setup", str(path), "--vehicle", urls[1])
        assert again.returncode == 0 and "(before: signed with the key)" in again.stdout
    events = s.read_events()
    counters = events[-1]["counters"]["uav"]
    assert counters["1"]["signing_unsigned"] == 1 and counters["1"]["signing_bad_signature"] == 1
    assert all(counters[str(i)]["setup_signing"] >= 1 for i in range(1, 7))
    assert {e["uav"] for e in events if e["event"] == "setup_signing" and e["signing"]} == set(range(1, 7))
    assert key.hex() not in s.events.read_text()


def test_an_armed_vehicle_is_left_alone_and_the_stub_refuses_a_key_while_armed(tmp_path: Path) -> None:
    with stub(tmp_path, "--vehicles", "1", *READY) as s:
        url = s.urls[1]["url"]
        conn = connect(url)
        bring_up(conn, 1)  # armed, in the air
        key_file = tmp_path / "signing.key"
        key = new_key(key_file)
        proc = keys_cmd("setup", "--vehicle", url, "--key-file", str(key_file))
        assert proc.returncode == 1
        assert proc.stdout.splitlines() == [
            f"vehicle 1 {url} (system 1): FAILED: armed (HEARTBEAT's SAFETY_ARMED bit): keys are set on the ground, "
            "disarmed; land and disarm it first",
            "signing on on 0 of 1 vehicles",
        ]
        # Sent all the same (another ground station), SETUP_SIGNING is refused, with a STATUSTEXT saying why.
        conn.mav.send(M.MAVLink_setup_signing_message(1, 1, list(key), signing.timestamp_now()))
        text = wait(conn, "STATUSTEXT", lambda m: "signing" in m.text)
        assert text.severity == M.MAV_SEVERITY_ERROR and "armed" in text.text
        assert command(conn, 1, M.MAV_CMD_REQUEST_MESSAGE, 148) == M.MAV_RESULT_ACCEPTED  # still unsigned
        conn.close()
    counters = s.read_events()[-1]["counters"]["uav"]["1"]
    assert counters["setup_signing_refused"] == 1 and "setup_signing" not in counters
    assert counters["signing_rejected"] == 0


def test_keys_are_rotated_with_the_current_key_and_taken_off(tmp_path: Path) -> None:
    with stub(tmp_path, "--vehicles", "1", *READY) as s:
        url = s.urls[1]["url"]
        first, second = tmp_path / "first.key", tmp_path / "second.key"
        new_key(first)
        key2 = new_key(second)
        assert keys_cmd("setup", "--vehicle", url, "--key-file", str(first)).returncode == 0
        # A vehicle that holds a key takes nothing signed with another: it answers nothing at all.
        proc = keys_cmd("setup", "--vehicle", url, "--key-file", str(second), "--timeout", "1")
        assert proc.returncode == 1
        assert proc.stdout.splitlines()[0] == (
            f"vehicle 1 {url}: FAILED: no autopilot HEARTBEAT within 1 s (a vehicle that holds another key takes "
            "SETUP_SIGNING only signed with it: --current-key-file; or a wrong URL)"
        )
        proc = keys_cmd("setup", "--vehicle", url, "--key-file", str(second), "--current-key-file", str(first))
        assert proc.returncode == 0 and "(before: signed with another key)" in proc.stdout, proc.stdout
        client = connect(url)
        client.setup_signing(key2, sign_outgoing=True)
        assert command(client, 1, M.MAV_CMD_REQUEST_MESSAGE, 148) == M.MAV_RESULT_ACCEPTED
        client.close()
        # Off: SETUP_SIGNING with the zero key, signed with the key held; then unsigned frames are taken again.
        proc = keys_cmd("off", "--vehicle", url, "--key-file", str(second))
        assert proc.returncode == 0, proc.stdout
        assert proc.stdout.splitlines() == [
            f"vehicle 1 {url} (system 1): signing off: an unsigned request was answered unsigned "
            "(before: signed with the key)",
            "signing off on 1 of 1 vehicles",
        ]
        plain = connect(url)
        assert command(plain, 1, M.MAV_CMD_REQUEST_MESSAGE, 148) == M.MAV_RESULT_ACCEPTED
        plain.close()
    on_off = [e["signing"] for e in s.read_events() if e["event"] == "setup_signing"]
    assert on_off[0] is True and on_off[-1] is False


def test_swarm_keys_fails_clearly_on_bad_input(tmp_path: Path) -> None:
    key_file = tmp_path / "signing.key"
    new_key(key_file)
    again = swarm("keys", "new", str(key_file))
    assert again.returncode == 2 and again.stdout == ""
    assert again.stderr == f"error: {key_file}: already exists: not overwritten (a vehicle may hold that key)\n"
    regular = str(MISSIONS / "regular.yaml")
    for args, message in (
        (
            ["setup", regular, "--key-file", str(key_file)],
            f"{regular} has no vehicles: list (it flies the stub): give --vehicle URL (repeatable) or a mission "
            "with vehicles:",
        ),
        (["setup", "--key-file", str(key_file)], "no vehicles: give --vehicle URL (repeatable) or a mission with"),
        (["setup", "--vehicle", "udpout:localhost", "--key-file", str(key_file)], "udpout:HOST:PORT"),
        (["setup", "--vehicle", "/dev/nothing-here", "--key-file", str(key_file)], "a serial device that exists"),
        (["setup", "--vehicle", "udpout:127.0.0.1:9"], "no signing key: give --key-file FILE"),
        (["off", "--vehicle", "udpout:127.0.0.1:9", "--key-file", str(tmp_path / "no.key")], "cannot read"),
        (["setup", "--vehicle", "udpout:127.0.0.1:9", "--key-file", str(key_file), "--timeout", "0"], "--timeout"),
    ):
        proc = swarm("keys", *args)
        assert proc.returncode == 2 and proc.stdout == "", (args, proc.stdout)
        assert proc.stderr.startswith("error: ") and message in proc.stderr, (args, proc.stderr)
    usage = swarm("keys")
    assert usage.returncode == 2 and "new,setup,off" in usage.stderr


def test_every_command_refuses_a_key_or_secrets_file_others_can_read(tmp_path: Path) -> None:
    keys_dir = tmp_path / "keys"
    keys_dir.mkdir()
    key_file = keys_dir / "signing.key"
    new_key(key_file)
    secrets = keys_dir / "run.yaml"
    secrets.write_text("mavlink_signing_key_file: signing.key\n")
    secrets.chmod(0o644)  # as a plain `echo ... > run.yaml` leaves it
    d = yaml.safe_load(REGULAR.read_text())
    d["secrets"] = "keys/run.yaml"
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump(d))
    fix = (
        f"error: {secrets}: permissions 0644 are too open: a secrets file must be readable by its owner only (as "
        f"ssh requires of private keys); fix it with: chmod 600 {secrets}\n"
    )
    commands = {
        "swarm run": [SWARM, "run", str(path), "--out", str(tmp_path / "run")],
        "swarm controller": [SWARM, "controller", str(path), "--uav", "1", "--mavlink", "udpout:127.0.0.1:9"],
        "autopilot-stub": [*STUB, str(path), "--no-truth", "--base-port", "0"],
        "swarm keys": [SWARM, "keys", "setup", str(path), "--vehicle", "udpout:127.0.0.1:9"],
    }
    for name, argv in commands.items():
        proc = subprocess.run(argv, capture_output=True, text=True, timeout=60, check=False, cwd=tmp_path)
        assert (proc.returncode, proc.stdout, proc.stderr) == (2, "", fix), name
    assert not (tmp_path / "run").exists()
    # A key file others can read, named on a command line or by the secrets file, is refused the same way.
    secrets.chmod(0o600)
    key_file.chmod(0o640)
    key_fix = f"error: {key_file}: permissions 0640 are too open: a signing key file must be readable"
    for argv in (
        [*STUB, str(REGULAR), "--no-truth", "--signing-key-file", str(key_file)],
        [*commands["swarm keys"]],
        [SWARM, "keys", "setup", "--vehicle", "udpout:127.0.0.1:9", "--key-file", str(key_file)],
    ):
        proc = subprocess.run(argv, capture_output=True, text=True, timeout=60, check=False, cwd=tmp_path)
        assert proc.returncode == 2 and proc.stderr.startswith(key_fix), (argv, proc.stderr)

"""100,000 fuzzed datagrams into a running stub's MAVLink socket: it never stops, counts what it drops, and
still answers afterwards.

The inputs are seeded (reproducible): valid frames of the messages a vehicle handles with random field values
(NaN, infinities, out-of-range enums, random targets, known parameter names with wild values), the same
frames with bytes flipped, cut short or run together, bad lengths and flags, MAVLink 1 frames, and noise.
"""

from __future__ import annotations

import math
import random
import socket
import struct
import time
from pathlib import Path
from typing import Any

import pytest

from tests.integration.test_stub import M, command, connect, stub, wait

N = 100_000
BATCH = 50  # datagrams between two probes: the stub's socket buffer (~90 of them at 300 bytes) never overflows

# What a vehicle acts on, and a few it should ignore.
MESSAGES = [
    M.MAVLink_command_long_message,
    M.MAVLink_command_int_message,
    M.MAVLink_set_position_target_local_ned_message,
    M.MAVLink_set_position_target_global_int_message,
    M.MAVLink_set_mode_message,
    M.MAVLink_param_request_list_message,
    M.MAVLink_param_request_read_message,
    M.MAVLink_param_set_message,
    M.MAVLink_request_data_stream_message,
    M.MAVLink_ping_message,
    M.MAVLink_timesync_message,
    M.MAVLink_heartbeat_message,
    M.MAVLink_manual_control_message,
    M.MAVLink_mission_request_list_message,
]
COMMANDS = [
    M.MAV_CMD_COMPONENT_ARM_DISARM,
    M.MAV_CMD_DO_SET_MODE,
    M.MAV_CMD_NAV_TAKEOFF,
    M.MAV_CMD_NAV_LAND,
    M.MAV_CMD_NAV_RETURN_TO_LAUNCH,
    M.MAV_CMD_SET_MESSAGE_INTERVAL,
    M.MAV_CMD_GET_MESSAGE_INTERVAL,
    M.MAV_CMD_REQUEST_MESSAGE,
    M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
    M.MAV_CMD_GET_HOME_POSITION,
    M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN,
]
PARAMS = [b"GUID_TIMEOUT", b"LOIT_BRK_ACCEL", b"WPNAV_SPEED_UP", b"DISARM_DELAY", b"SYSID_THISMAV", b"STUB_BEAMS"]
FLOATS = [0.0, -0.0, 1.0, -1.0, 21196.0, 1e-45, 3.4e38, -3.4e38, math.nan, math.inf, -math.inf, 4.0, 1e9]
INT_BITS = {"int8_t": 8, "uint8_t": 8, "int16_t": 16, "uint16_t": 16, "int32_t": 32, "uint32_t": 32}
INT_BITS |= {"int64_t": 64, "uint64_t": 64}


def _number(kind: str, rnd: random.Random) -> Any:
    if kind in ("float", "double"):
        return rnd.choice(FLOATS) if rnd.random() < 0.5 else rnd.uniform(-1e6, 1e6)
    bits = INT_BITS[kind]
    lo, hi = (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1) if kind.startswith("int") else (0, 2**bits - 1)
    return rnd.choice([lo, hi, 0, 1, rnd.randint(lo, hi)])


def random_message(rnd: random.Random) -> Any:
    """One message a vehicle might get, every field random within its wire type (some chosen to matter)."""
    cls = rnd.choice(MESSAGES)
    args = []
    for name, kind in zip(cls.fieldnames, cls.fieldtypes, strict=True):
        length = cls.array_lengths[cls.ordered_fieldnames.index(name)]  # 0: not an array
        if kind == "char":
            chars = rnd.randbytes(rnd.randint(0, max(1, length)))
            args.append(rnd.choice(PARAMS) if name == "param_id" and rnd.random() < 0.5 else chars)
        elif length:
            args.append([_number(kind, rnd) for _ in range(length)])
        elif name == "target_system":
            args.append(rnd.choice([1, 1, 1, 0, 2, 255]))
        elif name == "target_component":
            args.append(rnd.choice([1, 1, 0, 190, 255]))
        elif name == "command":
            args.append(rnd.choice(COMMANDS) if rnd.random() < 0.8 else rnd.randint(0, 65535))
        else:
            args.append(_number(kind, rnd))
    return cls(*args)


def datagrams(n: int, seed: int) -> list[bytes]:
    rnd = random.Random(seed)
    mav = M.MAVLink(None, srcSystem=255, srcComponent=190)
    out: list[bytes] = []
    pool: list[bytes] = []
    while len(out) < n:
        msg = random_message(rnd)
        mav.srcSystem, mav.srcComponent = rnd.choice([(255, 190), (254, 1), (1, 1), (0, 0)])
        try:
            frame = bytes(msg.pack(mav))
        except (struct.error, OverflowError, ValueError):
            continue
        pool = [*pool[-15:], frame]
        kind = len(out) % 10
        if kind <= 3:  # valid frames, one to three in a datagram
            out.append(b"".join([frame, *rnd.sample(pool, min(len(pool), rnd.randint(0, 2)))]))
        elif kind <= 5:  # bytes flipped (mostly a bad CRC, sometimes a bad header)
            b = bytearray(frame)
            for _ in range(rnd.randint(1, 3)):
                b[rnd.randrange(len(b))] = rnd.randrange(256)
            out.append(bytes(b))
        elif kind == 6:  # cut short, or two frames run together with the first cut
            cut = frame[: rnd.randrange(1, len(frame))]
            out.append(cut + rnd.choice(pool) if rnd.random() < 0.5 else cut)
        elif kind == 7:  # a good CRC is not enough: wrong length byte, unknown incompat flags, a fake signature
            b = bytearray(frame)
            which = rnd.randrange(3)
            if which == 0:
                b[1] = rnd.randrange(256)
            elif which == 1:
                b[2] = rnd.choice([0x02, 0x80, 0xFF])
            else:
                b[2] |= 0x01
                b += rnd.randbytes(13)
            out.append(bytes(b))
        elif kind == 8:  # MAVLink 1 frames and bad magic
            payload = rnd.randbytes(rnd.randint(0, 40))
            head = bytes([rnd.choice([0xFE, 0x55, 0x00]), len(payload), 0, 255, 190, rnd.randrange(256)])
            out.append(head + payload + rnd.randbytes(2))
        else:  # noise
            out.append(rnd.randbytes(rnd.randint(0, 300)))
    return out


@pytest.mark.wall_clock
def test_the_stub_takes_100k_fuzzed_datagrams_and_still_answers(tmp_path: Path) -> None:
    inputs = datagrams(N, seed=2026)
    probe_mav = M.MAVLink(None, srcSystem=255, srcComponent=190)
    probe = bytes(
        M.MAVLink_command_long_message(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0).pack(probe_mav)
    )
    started = time.monotonic()
    with stub(tmp_path, "--speedup", "1", "--vehicles", "1") as s:
        port = int(s.urls[1]["url"].rsplit(":", 1)[1])
        raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        raw.settimeout(10)
        raw.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        probes = 0
        for start in range(0, N, BATCH):
            for d in inputs[start : start + BATCH]:
                raw.sendto(d, ("127.0.0.1", port))
            # In step with the stub: the answer to a probe comes after everything sent before it.
            raw.sendto(probe, ("127.0.0.1", port))
            probes += 1
            parser = M.MAVLink(None)
            parser.robust_parsing = True
            while not any(x.get_type() == "AUTOPILOT_VERSION" for x in parser.parse_buffer(raw.recv(65535)) or []):
                pass
        assert s.popen.poll() is None
        # Still answering a fresh client: its heartbeat, and a command acknowledged.
        conn = connect(s.urls[1]["url"])
        assert wait(conn, "HEARTBEAT").get_srcSystem() == 1
        assert command(conn, 1, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == M.MAV_RESULT_ACCEPTED
        conn.close()
        raw.close()
        assert s.stop() == 0
    elapsed = time.monotonic() - started
    end = s.read_events()[-1]
    assert end["event"] == "end"
    world, uav = end["counters"]["world"], end["counters"]["uav"]["1"]
    # Every datagram reached the vehicle (none lost in a buffer), and it sorted them.
    assert world["rx_datagrams"] >= N + probes
    assert uav["malformed"] > N // 4 and uav["rx"] > N // 4
    assert uav["bad_crc"] > 0 and uav["truncated"] > 0 and uav["bad_prefix"] > 0
    assert elapsed < 60, f"{elapsed:.1f} s"


@pytest.mark.parametrize(
    ("commands", "expected"),
    [
        ([(M.MAV_CMD_GET_MESSAGE_INTERVAL, 70_000.0, 0.0)], [M.MAV_RESULT_DENIED]),  # a message id beyond uint16
        (  # an interval beyond int32 is refused, and the stream keeps the interval it had
            [(M.MAV_CMD_SET_MESSAGE_INTERVAL, 33.0, 3e9), (M.MAV_CMD_GET_MESSAGE_INTERVAL, 33.0, 0.0)],
            [M.MAV_RESULT_DENIED, M.MAV_RESULT_ACCEPTED],
        ),
    ],
)
def test_message_intervals_beyond_the_wire_range_are_refused(
    tmp_path: Path, commands: list[tuple[int, float, float]], expected: list[int]
) -> None:
    """Found by the fuzzer above: a MESSAGE_INTERVAL answer that could not be packed stopped the stub. Now
    the command is refused (DENIED) and the stub goes on answering."""
    with stub(tmp_path, "--speedup", "1", "--vehicles", "1") as s:
        conn = connect(s.urls[1]["url"])
        wait(conn, "HEARTBEAT")
        results_ = [command(conn, 1, cmd, p1, p2) for cmd, p1, p2 in commands]
        assert results_ == expected
        assert s.popen.poll() is None, "the stub died"
        assert command(conn, 1, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == M.MAV_RESULT_ACCEPTED
        conn.close()

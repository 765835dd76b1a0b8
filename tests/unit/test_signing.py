"""MAVLink 2 signing: our signature block is pymavlink's, the verifier keeps the specification's rules (and is
not locked out by a forged frame), the stub's world signs all it sends and takes only signed frames, and the
controller's link does the same over a real socket."""

from __future__ import annotations

import math
import socket
import time
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot_stub import sensors
from autopilot_stub.codec import DistanceSensorPacker
from autopilot_stub.vehicle import CopterMode
from autopilot_stub.world import World, WorldConfig
from swarm.mavlink import link
from swarm.mission.loader import Mission
from swarm.net import signing
from swarm.net.signing import BAD_SIGNATURE, REPLAYED, STALE, UNSIGNED, Verifier

M = mavlink
KEY = bytes(range(32))
WRONG = bytes(range(1, 33))


def sender(key: bytes | None, timestamp: int, system: int = 255, component: int = 190, link_id: int = 0) -> Any:
    mav = M.MAVLink(None, srcSystem=system, srcComponent=component)
    if key is not None:
        mav.signing.secret_key, mav.signing.sign_outgoing = key, True
        mav.signing.timestamp, mav.signing.link_id = timestamp, link_id
    return mav


def heartbeat(mav: Any, kind: int = M.MAV_TYPE_GCS) -> bytes:
    return bytes(M.MAVLink_heartbeat_message(kind, M.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3).pack(mav))


def test_the_signature_block_is_what_pymavlink_signs() -> None:
    mav = sender(KEY, 123_456_789, link_id=3)
    frame = heartbeat(mav)
    assert signing.is_signed(frame) and frame[2] == signing.INCOMPAT_SIGNED
    assert frame[-13:] == signing.signature_block(KEY, frame[:-13], 3, 123_456_789)
    assert mav.signing.timestamp == 123_456_790
    # and pymavlink, given the key, accepts ours
    rx = M.MAVLink(None)
    rx.signing.secret_key = KEY
    rx.signing.timestamp = 123_456_000
    assert [m.get_type() for m in rx.parse_buffer(frame)] == ["HEARTBEAT"]


def test_the_ring_packer_signs_as_pymavlink_does() -> None:
    ours, theirs = sender(KEY, 5_000, 7, 1), sender(KEY, 5_000, 7, 1)
    orientation = [sensors.beam_orientation(8, j)[0] for j in range(8)]
    quats = [sensors.beam_orientation(8, j)[1] for j in range(8)]
    frames = DistanceSensorPacker().ring(ours, 1000, 1, 700, list(range(8)), 0, orientation, 0.7, quats, 100)
    expected = []
    for j in range(8):
        msg = M.MAVLink_distance_sensor_message(1000, 1, 700, j, 0, j, orientation[j], 0, 0.7, 0.0, list(quats[j]), 100)
        expected.append(bytes(msg.pack(theirs)))
        theirs.seq = (theirs.seq + 1) % 256
    assert frames == expected and ours.signing.timestamp == theirs.signing.timestamp == 5_008


def test_the_verifier_keeps_the_rules_of_mavlink_signing() -> None:
    now = signing.timestamp_now()
    v = Verifier(KEY, now)
    good = sender(KEY, now + 10)
    first = heartbeat(good)
    assert v.check(first) is None
    assert v.check(first) == REPLAYED  # the same frame again
    assert v.check(heartbeat(sender(None, 0))) == UNSIGNED
    v1 = bytes(M.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(sender(None, 0), force_mavlink1=True))
    assert v.check(v1) == UNSIGNED  # MAVLink 1 cannot be signed
    assert v.check(heartbeat(sender(WRONG, now + 20))) == BAD_SIGNATURE
    tampered = bytearray(heartbeat(good))
    tampered[-7] ^= 1  # one bit of the timestamp
    assert v.check(bytes(tampered)) == BAD_SIGNATURE
    # A new stream more than a minute behind the newest time known is stale; within it, fine.
    assert v.check(heartbeat(sender(KEY, now - 61 * 100_000, component=191))) == STALE
    assert v.check(heartbeat(sender(KEY, now - 59 * 100_000, component=192))) is None
    # Streams are (link, system, component): another link id of the same sender is its own stream.
    assert v.check(heartbeat(sender(KEY, now + 5, link_id=1))) is None
    # A forged frame with a far-future timestamp on the genuine stream changes nothing (pymavlink's own check
    # would record the timestamp first and reject every genuine frame after it as replayed).
    assert v.check(heartbeat(sender(WRONG, now + 10**9))) == BAD_SIGNATURE
    assert v.check(heartbeat(good)) is None


class _Bench:
    """A signed world with one vehicle; frames in from any sender, out decoded with the key."""

    def __init__(self, mission: Mission) -> None:
        self.out: list[bytes] = []
        boot_us = time.time_ns() // 1000
        cfg = WorldConfig(1, {"STUB_READY_S": 0.0}, boot_unix_us=boot_us, signing_key=KEY)
        self.world = World(mission, cfg, lambda _v, _l, frames: self.out.extend(frames))
        self.now = signing.timestamp_now(boot_us / 1e6)
        self.client = sender(KEY, self.now + 1)
        self.parser = M.MAVLink(None)

    def tx(self, mav: Any, msg: Any, link: int = 1) -> bool:
        new = link not in self.world.vehicles[0].links
        return self.world.receive(0, link, bytes(msg.pack(mav)), decoder=link, datagram=True, new_link=new)

    def cmd(self, mav: Any, command: int, *p: float) -> bool:
        return self.tx(mav, M.MAVLink_command_long_message(1, 1, command, 0, *[*p, *[0.0] * (7 - len(p))]))

    def rx(self) -> list[Any]:
        data, self.out = b"".join(self.out), []
        return self.parser.parse_buffer(data) or []


def test_a_signed_world_takes_only_signed_frames_and_signs_all_it_sends(regular: Mission) -> None:
    b = _Bench(regular)
    v = b.world.vehicles[0]
    # Unsigned and wrongly signed commands change nothing and open no link (nothing is sent back).
    assert not b.cmd(sender(None, 0), M.MAV_CMD_DO_SET_MODE, 1, CopterMode.GUIDED)
    assert not b.cmd(sender(WRONG, b.now + 5), M.MAV_CMD_DO_SET_MODE, 1, CopterMode.GUIDED)
    assert v.mode is CopterMode.STABILIZE and not v.links and b.rx() == []
    # The key's holder is obeyed; everything the vehicle sends is signed, ring and telemetry included.
    assert b.cmd(b.client, M.MAV_CMD_DO_SET_MODE, 1, CopterMode.GUIDED)
    assert v.mode is CopterMode.GUIDED
    assert b.cmd(b.client, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_DISTANCE_SENSOR, 500_000)
    assert b.cmd(b.client, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert b.cmd(b.client, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 10)
    for _ in range(100):
        b.world.advance(b.world.tick_us)
    raw = b"".join(b.out)
    got = b.rx()
    kinds = {m.get_type() for m in got}
    assert {"COMMAND_ACK", "HEARTBEAT", "DISTANCE_SENSOR", "GLOBAL_POSITION_INT"} <= kinds
    verifier = Verifier(KEY, b.now)
    assert all(verifier.check(bytes(m.get_msgbuf())) is None for m in got)
    assert len(raw) == sum(len(m.get_msgbuf()) for m in got)  # every byte sent is in a signed frame
    # A replayed signed command is refused too.
    replay = M.MAVLink_command_long_message(1, 1, M.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0)
    frame = bytes(replay.pack(b.client))
    assert b.world.receive(0, 1, frame, decoder=1, datagram=True, new_link=False)
    v.mode = CopterMode.GUIDED
    assert not b.world.receive(0, 1, frame, decoder=1, datagram=True, new_link=False)
    assert v.mode is CopterMode.GUIDED
    counters = b.world.summary()["uav"][1]
    assert counters["signing_unsigned"] == 1 and counters["signing_bad_signature"] == 1
    assert counters["signing_replayed"] == 1 and counters["signing_rejected"] == 3
    assert counters["malformed"] == 0


@pytest.fixture
def udp_pair() -> Any:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    yield port, raw
    raw.close()


def _poll_until(mav: link.MavLink, done: Any, timeout_s: float = 5.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not done() and time.monotonic() < deadline:
        mav.poll(time.monotonic())
        time.sleep(0.01)


def test_the_controller_link_signs_and_takes_only_signed_frames(udp_pair: Any) -> None:
    port, raw = udp_pair
    mav = link.MavLink(f"udpin:127.0.0.1:{port}", signing_key=KEY)
    try:
        now = signing.timestamp_now()
        autopilot = sender(KEY, now + 100, system=1, component=1)
        t = mav.telemetry
        quad = M.MAV_TYPE_QUADROTOR
        raw.sendto(heartbeat(sender(None, 0, 1, 1), quad), ("127.0.0.1", port))
        raw.sendto(heartbeat(sender(WRONG, now + 50, 1, 1), quad), ("127.0.0.1", port))
        _poll_until(mav, lambda: t.counts["signing_rejected"] >= 2)
        assert t.system_id is None and t.heartbeat_s is None  # neither was taken as our vehicle
        raw.sendto(heartbeat(autopilot, quad), ("127.0.0.1", port))
        _poll_until(mav, lambda: t.system_id is not None)
        assert t.system_id == 1 and t.counts["HEARTBEAT"] == 1
        assert t.counts["signing_unsigned"] == 1 and t.counts["signing_bad_signature"] == 1
        # What the controller sends is signed with the key.
        mav.heartbeat()
        raw.settimeout(5)
        data, _ = raw.recvfrom(65535)
        assert signing.is_signed(data) and Verifier(KEY, now).check(data) is None
    finally:
        mav.close()

"""100,000 random and mutated inputs to each decoder of the controller's side: nothing but the typed
errors (or a counted drop) comes out, and what does decode is well formed."""

from __future__ import annotations

import numpy as np

from swarm import protocol
from swarm.link import Telemetry, mavlink
from swarm.protocol import DecodeError, PeerState, StateFlags

N = 100_000
KEY = bytes(range(32))


def inputs(valid: bytes, rng: np.random.Generator, n: int) -> list[bytes]:
    """A mix: random bytes of random lengths, valid messages with bytes flipped, cut or extended."""
    out: list[bytes] = []
    for k in range(n):
        kind = k % 4
        if kind == 0:
            out.append(rng.bytes(int(rng.integers(0, 80))))
        elif kind == 1:
            b = bytearray(valid)
            for pos in rng.integers(0, len(b), int(rng.integers(1, 4))):
                b[pos] = int(rng.integers(0, 256))
            out.append(bytes(b))
        elif kind == 2:
            out.append(valid[: int(rng.integers(0, len(valid)))])
        else:
            out.append(valid + rng.bytes(int(rng.integers(1, 20))))
    return out


def test_peer_decoder_takes_100k_fuzzed_datagrams() -> None:
    rng = np.random.default_rng(2026)
    valid = PeerState(3, 9, 25, 12.5, 1.0, 2.0, 0.1, 1.2, StateFlags.AIRBORNE).to_bytes(KEY)
    reasons: dict[str, int] = {}
    accepted = 0
    for i, data in enumerate(inputs(valid, rng, N)):
        try:
            msg = protocol.decode(data, KEY if i % 2 else None)
        except DecodeError as exc:
            reasons[exc.reason] = reasons.get(exc.reason, 0) + 1
            continue
        accepted += 1
        assert isinstance(msg, PeerState) and 1 <= msg.sender <= 0xFFFF
    assert sum(reasons.values()) + accepted == N
    assert {"short", "magic", "length", "mac"} <= reasons.keys()


def test_controller_mavlink_input_takes_100k_fuzzed_frames() -> None:
    rng = np.random.default_rng(7)
    sender = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    frames = [
        mavlink.MAVLink_global_position_int_message(1000, -353632610, 1491652300, 10000, 10000, 0, 0, 0, 0),
        mavlink.MAVLink_distance_sensor_message(1000, 10, 700, 350, 0, 3, 100, 255, 0, 0, [1, 0, 0, 0], 0),
        mavlink.MAVLink_adsb_vehicle_message(2, 0, 0, 0, 0, 0, 0, 0, b"UAV2", 0, 1, 1, 0),
        mavlink.MAVLink_heartbeat_message(2, 3, 217, 4, 4, 3),
    ]
    valid = [f.pack(sender) for f in frames]
    tel = Telemetry(system_id=1)
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    ingested = bad = 0
    for k, data in enumerate(inputs(valid[0], rng, N // 2) + inputs(valid[1] + valid[2] + valid[3], rng, N // 2)):
        try:
            msgs = parser.parse_buffer(data) or []
        except mavlink.MAVError:
            bad += 1
            continue
        for msg in msgs:
            if msg.get_type() == "BAD_DATA":
                bad += 1
                continue
            tel.ingest(msg, float(k))
            ingested += 1
    assert ingested > 1000 and bad > 1000
    for beam in tel.beams.values():
        assert beam.distance_m is None or 0.0 <= beam.distance_m <= beam.max_m

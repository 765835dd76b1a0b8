"""The MAVLink edge: decoding untrusted bytes into pymavlink messages, counting what is malformed.

Only the generated ``pymavlink.dialects.v20.ardupilotmega`` classes are used (no ``mavutil``): its
``MAVLink`` object parses (with robust parsing, so bad input comes back as BAD_DATA instead of an
exception) and packs. A datagram is self-contained: whatever is left of it unparsed is a truncated
frame, counted and dropped, never glued to the next datagram (which may come from another sender).

With a signing key (``--signing-key-file``) every well-formed frame must also carry a valid MAVLink 2
signature (swarm.net.signing.Verifier, one per vehicle): unsigned, wrongly signed, replayed and stale frames are
dropped and counted by reason (``signing_unsigned``, ``signing_bad_signature``, ``signing_replayed``,
``signing_stale_timestamp``). pymavlink itself is given no key: it would check signatures in a way one
forged frame can turn against the real sender (see swarm.net.signing). The key can change while the stub runs
(SETUP_SIGNING), so a decoder asks its vehicle for the verifier in force at each frame.
"""

from __future__ import annotations

import struct
from collections import Counter
from collections.abc import Sequence
from typing import Any, Protocol

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from swarm.net.signing import REJECT_REASONS, Verifier, signature_block

# Malformed-input counters (each also counts towards "malformed").
BAD_CRC = "bad_crc"
BAD_PREFIX = "bad_prefix"  # bytes that do not start a frame (random bytes)
BAD_LENGTH = "bad_length"
BAD_FRAME = "bad_frame"  # any other frame pymavlink refuses (bad flags, signature, payload)
TRUNCATED = "truncated"
UNKNOWN_ID = "unknown_id"
NAN_PARAMS = "nan_params"  # counted by the vehicle: NaN or inf where it needs a number
MALFORMED = (BAD_CRC, BAD_PREFIX, BAD_LENGTH, BAD_FRAME, TRUNCATED, UNKNOWN_ID, NAN_PARAMS)

SIGNING_REJECTED = tuple(f"signing_{reason}" for reason in REJECT_REASONS)

MAX_BUFFER = 1 << 16  # a stream parser never holds more than this undecoded


def malformed(counters: Counter[str]) -> int:
    return sum(counters[k] for k in MALFORMED)


def signing_rejected(counters: Counter[str]) -> int:
    return sum(counters[k] for k in SIGNING_REJECTED)


class Keyholder(Protocol):
    """Whoever holds a vehicle's signing state (the vehicle): None while signing is off."""

    @property
    def verifier(self) -> Verifier | None: ...


class Decoder:
    """Turns the bytes of one input (a vehicle's UDP socket, or one TCP connection) into messages."""

    def __init__(self, counters: Counter[str], keys: Keyholder | None = None) -> None:
        self.counters = counters
        self.keys = keys  # one per vehicle, shared by all its inputs: its streams' timestamps are one set
        self._mav = mavlink.MAVLink(None)
        self._mav.robust_parsing = True

    def _reset(self) -> None:
        mav = self._mav
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = mavlink.HEADER_LEN_V1 + 2
        mav.have_prefix_error = False

    def feed(self, data: bytes, *, datagram: bool) -> list[Any]:
        """The good messages in ``data``; everything else is counted."""
        out: list[Any] = []
        try:
            msgs = self._mav.parse_buffer(data) or []
        except Exception:  # pymavlink must never take the world down, whatever the bytes
            self.counters[BAD_FRAME] += 1
            self._reset()
            return out
        verifier = self.keys.verifier if self.keys is not None else None
        for m in msgs:
            kind = m.get_type()
            if kind != "BAD_DATA" and verifier is not None:
                reason = verifier.check(bytes(m.get_msgbuf()))
                if reason is not None:
                    self.counters[f"signing_{reason}"] += 1
                    continue
            if kind == "BAD_DATA":
                reason = str(getattr(m, "reason", ""))
                if "CRC" in reason:
                    self.counters[BAD_CRC] += 1
                elif "prefix" in reason:
                    self.counters[BAD_PREFIX] += 1
                elif "length" in reason:
                    self.counters[BAD_LENGTH] += 1
                else:
                    self.counters[BAD_FRAME] += 1
            elif m.get_msgId() == mavlink.MAVLINK_MSG_ID_UNKNOWN:
                self.counters[UNKNOWN_ID] += 1
            else:
                out.append(m)
        left = self._mav.buf_len()
        if left and (datagram or left > MAX_BUFFER):
            self.counters[TRUNCATED] += 1
            self._reset()
        return out


_V2_HEADER = struct.Struct("<BBBBBBBHB")  # magic, length, incompat, compat, seq, system, component, msgid


def _crc(data: bytes) -> int:
    fast = getattr(mavlink, "mcrf4xx", None)
    if fast is not None:
        return int(fast(data, 0xFFFF))
    return int(mavlink.x25crc(data).crc)


class DistanceSensorPacker:
    """DISTANCE_SENSOR frames of a whole ring, byte for byte what pymavlink's ``pack`` makes (MAVLink 2,
    trailing zeros of the payload trimmed, signed when ``mav`` signs), from the generated class's own layout
    and CRC extra, without a message object per beam: the ring is most of what the stub sends."""

    def __init__(self) -> None:
        cls = mavlink.MAVLink_distance_sensor_message
        self._payload = cls.unpacker  # the wire layout, fields in wire order
        self._crc_extra = bytes([cls.crc_extra])
        self._msgid = int(cls.id)

    def ring(
        self,
        mav: Any,
        time_boot_ms: int,
        min_cm: int,
        max_cm: int,
        current_cm: Sequence[int],
        sensor_type: int,
        orientations: Sequence[int],
        horizontal_fov_rad: float,
        quaternions: Sequence[Sequence[float]],
        signal_quality: int,
    ) -> list[bytes]:
        """One frame per beam (id = index), consuming the sequence numbers (and signing timestamps) of ``mav``."""
        out = []
        signing = mav.signing
        signed = bool(signing.sign_outgoing)
        seq = int(mav.seq)
        system, component = int(mav.srcSystem), int(mav.srcComponent)
        lo, hi = self._msgid & 0xFFFF, self._msgid >> 16
        for j, cm in enumerate(current_cm):
            q = quaternions[j]
            payload = (
                self._payload.pack(
                    time_boot_ms,
                    min_cm,
                    max_cm,
                    cm,
                    sensor_type,
                    j,
                    orientations[j],
                    0,
                    horizontal_fov_rad,
                    0.0,
                    q[0],
                    q[1],
                    q[2],
                    q[3],
                    signal_quality,
                ).rstrip(b"\0")
                or b"\0"
            )
            frame = _V2_HEADER.pack(253, len(payload), int(signed), 0, seq, system, component, lo, hi) + payload
            frame += _crc(frame[1:] + self._crc_extra).to_bytes(2, "little")
            if signed:
                frame += signature_block(signing.secret_key, frame, int(signing.link_id), int(signing.timestamp))
                signing.timestamp += 1
            out.append(frame)
            seq = (seq + 1) % 256
        mav.seq = seq
        return out

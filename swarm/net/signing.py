"""MAVLink 2 message signing: the signature block, and a verifier that keeps the specification's rules.

A signed frame (incompat flag 0x01) ends with a 13-byte block: ``link_id`` (1 byte), ``timestamp`` (6 bytes,
little-endian, units of 10 us since 2015-01-01 00:00 UTC) and the first 6 bytes of
SHA-256(key + the frame up to and including link_id and timestamp). A receiver accepts a frame when the
signature is right and its timestamp is newer than the last one accepted from the same (link_id, system,
component) stream; a stream it has not heard yet must not be more than a minute behind the newest
timestamp it knows.

pymavlink signs outgoing frames (``setup_signing``) and can check incoming ones, but its check records a
stream's timestamp *before* it compares the signature: a single forged frame with a far-future timestamp
then makes every genuine frame of that stream look replayed. :class:`Verifier` checks the signature first
and remembers only what it accepted. It is pure (no clock: the caller gives it a starting time).
"""

from __future__ import annotations

import hashlib
import hmac
import time
from dataclasses import dataclass, field

MAGIC_V2 = 0xFD
INCOMPAT_SIGNED = 0x01
SIGNATURE_LEN = 13  # link_id, 6-byte timestamp, 6-byte signature
KEY_LEN = 32
EPOCH_UNIX_S = 1_420_070_400  # 2015-01-01 00:00:00 UTC
NEW_STREAM_WINDOW = 60 * 100_000  # a new stream may be at most one minute (in 10 us units) behind

# Why a frame was rejected (counter names).
UNSIGNED = "unsigned"
BAD_SIGNATURE = "bad_signature"
REPLAYED = "replayed"  # not newer than the last accepted timestamp of its stream
STALE = "stale_timestamp"  # a new stream more than a minute behind the newest timestamp known
REJECT_REASONS = (UNSIGNED, BAD_SIGNATURE, REPLAYED, STALE)


def timestamp_now(unix_s: float | None = None) -> int:
    """A signing timestamp (10 us units since 2015) for a wall time (default: now)."""
    now = time.time() if unix_s is None else unix_s
    return max(0, int((now - EPOCH_UNIX_S) * 100_000))


def is_signed(frame: bytes) -> bool:
    return len(frame) > SIGNATURE_LEN + 12 and frame[0] == MAGIC_V2 and bool(frame[2] & INCOMPAT_SIGNED)


def signature_block(key: bytes, frame: bytes, link_id: int, timestamp: int) -> bytes:
    """The 13 bytes that sign ``frame`` (a whole MAVLink 2 frame with the signed flag set, CRC included)."""
    head = bytes([link_id & 0xFF]) + (timestamp & 0xFFFF_FFFF_FFFF).to_bytes(6, "little")
    return head + hashlib.sha256(key + frame + head).digest()[:6]


@dataclass
class Verifier:
    """Accepts the signed frames of one receiver (all the links of one vehicle, or one client's link)."""

    key: bytes
    timestamp: int  # the newest timestamp known: start it at the wall time (timestamp_now())
    streams: dict[tuple[int, int, int], int] = field(default_factory=dict)

    def check(self, frame: bytes) -> str | None:
        """None if ``frame`` (one whole frame as received) is to be accepted, else why not (REJECT_REASONS)."""
        if not is_signed(frame):
            return UNSIGNED
        body, block = frame[:-SIGNATURE_LEN], frame[-SIGNATURE_LEN:]
        link_id = block[0]
        stamp = int.from_bytes(block[1:7], "little")
        expected = hashlib.sha256(self.key + body + block[:7]).digest()[:6]
        if not hmac.compare_digest(expected, block[7:]):
            return BAD_SIGNATURE
        stream = (link_id, frame[5], frame[6])  # link, system, component
        last = self.streams.get(stream)
        if last is not None and stamp <= last:
            return REPLAYED
        if last is None and stamp + NEW_STREAM_WINDOW < self.timestamp:
            return STALE
        self.streams[stream] = stamp
        self.timestamp = max(self.timestamp, stamp)
        return None

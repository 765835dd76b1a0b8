"""The peer wire format: how UAVs tell each other where they are.

One datagram is one message: a fixed header, a body whose layout the kind fixes, and an optional
message authentication code (MAC). All integers little-endian.

    offset size field
    0      2    magic b"VS"
    2      1    version (1)
    3      1    kind (1 = STATE, 2 = STATE + PLAN)
    4      1    header flags (bit 0: a MAC follows the body)
    5      1    reserved (0)
    6      2    sender: the UAV number, 1-based as in the paper
    8      4    sequence number (per sender, +1 per message)
    12     ...  body
    ...    16   MAC (HMAC-SHA256 of everything before it, truncated), when flag bit 0 is set

STATE body (40 bytes): step u32, time_s f64 (when the position was measured: simulated time in lockstep;
in the field the autopilot's GPS time, SYSTEM_TIME.time_unix_usec, with state flag GPS_TIME, else the
sender's wall clock), x_m f64, y_m f64 (valley frame), heading_rad f32, speed_m_s f32, state flags u16,
autopilot system id u16 (0: unknown; what the sender's autopilot is called on MAVLink, so that a peer can
tell it among its barrier sensor's ADSB_VEHICLE reports).

PLAN body (60 bytes, after the STATE body, kind 2 only; missions with a plan: main-heading changes,
virtual borders, a law start rule): the sender's :class:`~swarm.core.plan.Beacon` of its last period.
beacon step u32, heading epoch u32, main heading rad f64 (valley frame), proposer u16, plan flags u16
(bit 0: flying the law, bit 1: a border sample follows), then the border sample (zeros without one): step
u32, epoch u32, UAV x_m, y_m, border point x_m, y_m f64 (valley frame; the sample's sender is the
message's).

Decoding never raises anything but :class:`DecodeError`, whose ``reason`` is a short stable word for
counters. A receiver without a key accepts messages with or without a MAC; one with a key requires a
valid MAC (see :func:`decode`).
"""

from __future__ import annotations

import enum
import hashlib
import hmac
import math
import struct
from dataclasses import dataclass

from swarm.core.heading import HeadingEpoch
from swarm.core.plan import Beacon
from swarm.core.virtual import BorderSample

MAGIC = b"VS"
VERSION = 1
MAC_SIZE = 16
MAX_DATAGRAM = 512

_HEADER = struct.Struct("<2sBBBBHI")
_STATE = struct.Struct("<IdddffHH")
_PLAN = struct.Struct("<IIdHHIIdddd")
_FLAG_MAC = 0x01
_PLAN_LAW_ON = 0x01
_PLAN_SAMPLE = 0x02
_MAX_EPOCH = 1_000_000  # far beyond any mission's main-heading changes; more is corrupt


class Kind(enum.IntEnum):
    STATE = 1
    STATE_PLAN = 2  # a STATE followed by the sender's plan beacon


class StateFlags(enum.IntFlag):
    """What a UAV says about itself."""

    NONE = 0
    AIRBORNE = 0x01  # taken off and holding the mission altitude
    FLYING_LAW = 0x02  # its controller is flying the law (not waiting, not braking)
    AUTOPILOT_LOST = 0x04  # its controller has lost its autopilot's heartbeat
    SENSES_OWN_BORDER = 0x08  # an extreme UAV that sees the border it follows
    GPS_TIME = 0x10  # time_s is the autopilot's GPS time (one clock for the swarm), not the sender's wall clock
    # Its controller has let go of its vehicle for good (a pilot took it over, or it was disarmed:
    # swarm.mavlink.takeover): still where it says, but not flying the law nor the filter, and out of the chain.
    NOT_COOPERATING = 0x20


class DecodeError(ValueError):
    """A datagram we do not accept; ``reason`` is a short word for counters."""

    def __init__(self, reason: str, detail: str = "") -> None:
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


@dataclass(frozen=True)
class PeerState:
    sender: int  # UAV number, 1..65535
    seq: int  # 0..2**32-1
    step: int
    time_s: float
    x_m: float
    y_m: float
    heading_rad: float
    speed_m_s: float
    flags: StateFlags = StateFlags.NONE
    autopilot_sysid: int = 0  # the sender's vehicle on MAVLink (the ICAO of its traffic reports), 0 unknown
    beacon: Beacon | None = None  # missions with a plan: what the sender decided in its last period

    def to_bytes(self, key: bytes | None = None) -> bytes:
        """The datagram; with ``key``, followed by its MAC."""
        if not 1 <= self.sender <= 0xFFFF:
            raise ValueError(f"sender {self.sender} out of 1..65535")
        kind = Kind.STATE if self.beacon is None else Kind.STATE_PLAN
        head = _HEADER.pack(MAGIC, VERSION, kind, _FLAG_MAC if key else 0, 0, self.sender, self.seq & 0xFFFFFFFF)
        body = _STATE.pack(
            self.step & 0xFFFFFFFF,
            self.time_s,
            self.x_m,
            self.y_m,
            self.heading_rad,
            self.speed_m_s,
            int(self.flags) & 0xFFFF,
            self.autopilot_sysid & 0xFFFF,
        )
        data = head + body + (b"" if self.beacon is None else _plan_bytes(self.beacon))
        return data + mac(key, data) if key else data

    @classmethod
    def from_bytes(cls, data: bytes, key: bytes | None = None) -> PeerState:
        return decode(data, key)


def _plan_bytes(b: Beacon) -> bytes:
    flags = (_PLAN_LAW_ON if b.law_on else 0) | (_PLAN_SAMPLE if b.sample is not None else 0)
    s = b.sample
    return _PLAN.pack(
        b.step & 0xFFFFFFFF,
        b.heading.epoch & 0xFFFFFFFF,
        b.heading.heading_rad,
        b.heading.proposer & 0xFFFF,
        flags,
        0 if s is None else s.step & 0xFFFFFFFF,
        0 if s is None else s.epoch & 0xFFFFFFFF,
        *((0.0,) * 4 if s is None else (s.uav_x_m, s.uav_y_m, s.border_x_m, s.border_y_m)),
    )


def _plan_from(data: bytes, offset: int, sender: int) -> Beacon:
    step, epoch, heading_rad, proposer, flags, s_step, s_epoch, *xy = _PLAN.unpack_from(data, offset)
    if flags & ~(_PLAN_LAW_ON | _PLAN_SAMPLE):
        raise DecodeError("plan", f"flags {flags:#x}")
    if not math.isfinite(heading_rad) or abs(heading_rad) > 4 * math.pi or epoch > _MAX_EPOCH:
        raise DecodeError("plan", "main heading")
    if epoch > 0 and proposer == 0:
        raise DecodeError("plan", "a changed main heading without a proposer")
    sample = None
    if flags & _PLAN_SAMPLE:
        if not all(math.isfinite(v) and abs(v) <= 1e9 for v in xy) or s_epoch > _MAX_EPOCH:
            raise DecodeError("plan", "border sample")
        sample = BorderSample(sender, s_step, s_epoch, *xy)
    return Beacon(sender, step, HeadingEpoch(epoch, heading_rad, proposer), bool(flags & _PLAN_LAW_ON), sample)


def mac(key: bytes, data: bytes) -> bytes:
    return hmac.new(key, data, hashlib.sha256).digest()[:MAC_SIZE]


def decode(data: bytes, key: bytes | None = None) -> PeerState:
    """Parse and check one datagram. With ``key`` the MAC must be present and right."""
    if not isinstance(data, bytes | bytearray | memoryview):
        raise DecodeError("type", type(data).__name__)
    data = bytes(data)
    if len(data) > MAX_DATAGRAM:
        raise DecodeError("size", f"{len(data)} bytes")
    if len(data) < _HEADER.size:
        raise DecodeError("short", f"{len(data)} bytes")
    magic, version, kind, hflags, _reserved, sender, seq = _HEADER.unpack_from(data)
    if magic != MAGIC:
        raise DecodeError("magic")
    if version != VERSION:
        raise DecodeError("version", str(version))
    if kind not in (Kind.STATE, Kind.STATE_PLAN):
        raise DecodeError("kind", str(kind))
    if hflags & ~_FLAG_MAC:
        raise DecodeError("flags", f"{hflags:#x}")
    has_mac = bool(hflags & _FLAG_MAC)
    body_end = _HEADER.size + _STATE.size + (_PLAN.size if kind == Kind.STATE_PLAN else 0)
    want = body_end + (MAC_SIZE if has_mac else 0)
    if len(data) != want:
        raise DecodeError("length", f"{len(data)} bytes, expected {want}")
    if key is not None:
        if not has_mac:
            raise DecodeError("unsigned")
        if not hmac.compare_digest(mac(key, data[:body_end]), data[body_end:]):
            raise DecodeError("mac")
    if sender == 0:
        raise DecodeError("sender", "0")
    step, time_s, x, y, heading, speed, flags, sysid = _STATE.unpack_from(data, _HEADER.size)
    values = (time_s, x, y, heading, speed)
    if not all(math.isfinite(v) for v in values):
        raise DecodeError("value", "not finite")
    if abs(heading) > 4 * math.pi or speed < 0 or speed > 1000 or abs(x) > 1e9 or abs(y) > 1e9:
        raise DecodeError("value", "out of range")
    beacon = _plan_from(data, _HEADER.size + _STATE.size, sender) if kind == Kind.STATE_PLAN else None
    return PeerState(sender, seq, step, time_s, x, y, heading, speed, StateFlags(flags & _KNOWN_FLAGS), sysid, beacon)


_KNOWN_FLAGS = int(
    StateFlags.AIRBORNE
    | StateFlags.FLYING_LAW
    | StateFlags.AUTOPILOT_LOST
    | StateFlags.SENSES_OWN_BORDER
    | StateFlags.GPS_TIME
    | StateFlags.NOT_COOPERATING
)

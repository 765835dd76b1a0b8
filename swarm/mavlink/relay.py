"""A MAVLink link with faults: a UDP relay between one controller and its autopilot.

The controller talks to the relay (``udpout:127.0.0.1:<listen port>``) as it would to the autopilot; the
relay forwards every datagram both ways, except while the link is *cut* (both directions dropped and
counted), and with :class:`~swarm.net.faults.LinkFaults` it loses, delays, duplicates and reorders datagrams
with the same seeded model as the peer links (:class:`~swarm.net.faults.FaultModel`), each direction with its
own generator.

Everything is placed on the autopilot's clock, read from the ``time_boot_ms`` of the GLOBAL_POSITION_INT
frames that pass, so in lockstep a cut lasts the same simulated time however fast the run goes and a seeded
run repeats itself. The faults begin with the law: at the first setpoint that moves the vehicle (the
bring-up retries every command and runs on the wall clock; the hover before the law is exact, so the
flight from there repeats whatever the bring-up's timing).

On the wall clock the autopilot's time between two positions is extrapolated at the simulator's speed-up,
and each datagram has its fate: lost (independently, or in bursts of ``burst_s`` of the autopilot's time),
delivered after ``delay_s`` plus up to ``jitter_s``, twice, or held back 1.5 periods.

In lockstep the autopilot's clock stops at every step until each vehicle has answered it, so a datagram
held for later would only be released by the stub's lockstep timeout, a wall second per step: delay,
jitter and reordering need the wall clock (refused in lockstep). Loss and duplication act on the step's
exchange, the unit a lockstep controller works in: the step's telemetry burst (held until its closing
GLOBAL_POSITION_INT, at no cost: the world waits) and the setpoint that answers it, each lost or doubled
as a whole. A lost exchange would leave the stub waiting out its lockstep timeout, so the relay answers the
step for the vehicle at once with the setpoint it flies anyway: the last one delivered, restamped with the
step's time (signed, in a signed run, on a signing stream of its own); once none has got through for the
autopilot's setpoint timeout (the last PARAM_VALUE of GUID_TIMEOUT or COM_OF_LOSS_T on its way to the
controller, which reads it at bring-up and may set it; ArduPilot's default of 3 s before), a hold (zero
velocity), as the autopilot would brake. Frames other than telemetry and setpoints (the
controller's heartbeats) pass unfaulted in lockstep: they are paced by the wall clock, and drawing faults
for them would make the draws for the step's exchange depend on wall-clock timing.

:class:`FaultyLink` is pure (datagrams and the wall time in, datagrams and their directions out; it reads no
clock: the Unix time of its signed answers is the wall time given plus ``unix_minus_wall_s``);
:class:`Relay` is the thin socket adapter, driven by the runner's loop (``fileno``s to select on, ``pump``
when readable, ``flush`` when ``wait_s`` says something is due).
"""

from __future__ import annotations

import enum
import math
import socket
import struct
import time
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from swarm.mavlink import messages
from swarm.mavlink.link import mavlink
from swarm.net.faults import FaultyChannel, LinkFaults
from swarm.net.signing import timestamp_now

GLOBAL_POSITION_INT = 33
SET_POSITION_TARGET_LOCAL_NED = 84
PARAM_VALUE = 22
_PARAM_VALUE_LEN = 25  # value (float), count, index (uint16), id (char[16]), type (uint8)
_TIMEOUT_PARAMS = (b"GUID_TIMEOUT", b"COM_OF_LOSS_T")
_V2_MAGIC = 0xFD
_V2_HEADER = 10  # magic, len, incompat, compat, seq, sysid, compid, msgid (3 bytes)
_HOLD_M_S = 0.01  # a horizontal velocity below this is a hold (the autopilot brakes to a hover)
_GROUP_MAX = 256  # lockstep: a telemetry burst that never closes is decided after this many datagrams
_SEED_TAG = 0x6D61_766C  # "mavl": the relay's generators differ from the peer links' for the same seed
_LINK_ID = 250  # the relay's own signing stream: its answers must not look like replays of the controller's


class Way(enum.StrEnum):
    UP = "up"  # controller -> autopilot
    DOWN = "down"  # autopilot -> controller


def _frames(datagram: bytes) -> Iterator[tuple[int, int, int]]:
    """(message id, payload offset, payload length) of each whole MAVLink 2 frame, from the headers alone;
    bytes that start no frame are skipped, a truncated last frame ends the walk."""
    i = 0
    n = len(datagram)
    while i + _V2_HEADER <= n:
        if datagram[i] != _V2_MAGIC:
            i += 1
            continue
        length = datagram[i + 1]
        signed = datagram[i + 2] & 0x01
        msgid = datagram[i + 7] | (datagram[i + 8] << 8) | (datagram[i + 9] << 16)
        end = i + _V2_HEADER + length + 2 + (13 if signed else 0)
        if end > n:
            return
        yield msgid, i + _V2_HEADER, length
        i = end


def downlink_facts(datagram: bytes) -> tuple[int | None, float | None]:
    """What the relay reads from a datagram the autopilot sent, in one walk over its frame headers:
    the ``time_boot_ms`` of its last GLOBAL_POSITION_INT, and the value of its last PARAM_VALUE of a
    setpoint timeout (GUID_TIMEOUT, COM_OF_LOSS_T: what the autopilot will brake after, as it tells its
    controller); None for what it does not hold. A malformed datagram gives (None, None). MAVLink 2 cuts a
    payload's trailing zeros: put back."""
    time_ms: int | None = None
    timeout_s: float | None = None
    for msgid, at, length in _frames(datagram):
        if msgid == GLOBAL_POSITION_INT and length >= 4:
            time_ms = struct.unpack_from("<I", datagram, at)[0]
        elif msgid == PARAM_VALUE:
            payload = datagram[at : at + length].ljust(_PARAM_VALUE_LEN, b"\0")
            if payload[8:24].rstrip(b"\0") in _TIMEOUT_PARAMS:
                value = struct.unpack_from("<f", payload, 0)[0]
                if math.isfinite(value) and value > 0.0:
                    timeout_s = float(value)
    return time_ms, timeout_s


def position_time_ms(datagram: bytes) -> int | None:
    """The ``time_boot_ms`` of the last MAVLink 2 GLOBAL_POSITION_INT frame in a datagram, or None."""
    return downlink_facts(datagram)[0]


def setpoint_timeout_s(datagram: bytes) -> float | None:
    """The value of the last PARAM_VALUE of a setpoint timeout in a datagram, or None."""
    return downlink_facts(datagram)[1]


def has_setpoint(datagram: bytes) -> bool:
    return any(msgid == SET_POSITION_TARGET_LOCAL_NED for msgid, _, _ in _frames(datagram))


@dataclass(frozen=True)
class Cut:
    """Drop everything between [from_ms, from_ms + for_ms) of the autopilot's clock."""

    from_ms: int
    for_ms: int

    def active(self, now_ms: int | None) -> bool:
        return now_ms is not None and self.from_ms <= now_ms < self.from_ms + self.for_ms


@dataclass
class AutopilotClock:
    """The autopilot's time in ms as the relay knows it: the newest position's ``time_boot_ms``; with a
    ``speedup`` (the wall clock) extrapolated from it at that speed, never going back."""

    speedup: float | None  # None: lockstep, the clock stands still between steps
    _anchor_ms: float | None = None
    _anchor_wall_s: float = 0.0
    _last_ms: float = -math.inf

    def seen(self, time_ms: int, wall_s: float) -> None:
        self._anchor_ms, self._anchor_wall_s = float(time_ms), wall_s

    def now_ms(self, wall_s: float) -> float | None:
        if self._anchor_ms is None:
            return None
        t = self._anchor_ms
        if self.speedup is not None:
            t += max(0.0, wall_s - self._anchor_wall_s) * 1000.0 * self.speedup
        self._last_ms = max(self._last_ms, t)
        return self._last_ms

    def wall_in_s(self, ms: float, wall_s: float) -> float | None:
        """Wall seconds from ``wall_s`` until the clock reads ``ms`` (None: it will not by itself)."""
        now = self.now_ms(wall_s)
        if now is None or self.speedup is None:
            return None
        return max(0.0, (ms - now) / 1000.0 / self.speedup)


Out = list[tuple[Way, bytes]]


@dataclass
class FaultyLink:
    """The relay's decisions, pure: feed it what arrives on either side, send what it returns."""

    faults: LinkFaults | None = None
    seed: int = 0
    uav: int = 0
    lockstep: bool = True
    speedup: float = 1.0  # the wall clock: the simulator's speed-up (extrapolates the autopilot's clock)
    setpoint_timeout_s: float = 3.0  # the autopilot's (GUID_TIMEOUT's default, until a PARAM_VALUE says otherwise)
    signing_key: bytes | None = None  # a signed run: the relay signs its answers (its own signing stream)
    unix_minus_wall_s: float = 0.0  # the Unix time less the wall time given: its signing timestamps follow real time
    cut: Cut | None = None
    counts: Counter[str] = field(default_factory=Counter)
    autopilot_time_ms: int | None = None  # the newest position's time_boot_ms
    law_from_ms: int | None = None  # the law's first step (its first moving setpoint): faults from here

    def __post_init__(self) -> None:
        if self.faults is not None:
            self.faults.validate()
            if self.lockstep and self.faults.delays:
                raise ValueError(
                    "MAVLink delay, jitter and reordering need the wall clock (--speedup S): in lockstep the "
                    "autopilot's clock waits at every step for the step's answer, so a frame held for later "
                    "would only be released by the stub's lockstep timeout"
                )
            if not self.faults.active:
                self.faults = None
        self.clock = AutopilotClock(None if self.lockstep else self.speedup)
        self._channels: dict[Way, FaultyChannel] = {}
        if self.faults is not None:
            for k, way in enumerate(Way):
                rng = np.random.default_rng([self.seed, self.uav, k, _SEED_TAG])
                self._channels[way] = FaultyChannel(self.faults, rng, Counter(), fifo=True)
        self._group: list[bytes] = []
        self._parser = mavlink.MAVLink(None)
        self._parser.robust_parsing = True
        self._encoder: Any = None
        self._last_setpoint: Any = None  # the last SET_POSITION_TARGET_LOCAL_NED delivered to the autopilot
        self._last_real_ms: int | None = None  # its time_boot_ms (a real one, not the relay's answer)

    # -- the two sides --------------------------------------------------------------------------

    def from_autopilot(self, data: bytes, wall_s: float) -> Out:
        t, timeout = downlink_facts(data)
        if timeout is not None:
            self.setpoint_timeout_s = timeout  # the relay answers for the vehicle as it now would
        if t is not None:
            self.autopilot_time_ms = t
            self.clock.seen(t, wall_s)
        if self.cut is not None and self.cut.active(self.autopilot_time_ms):
            self.counts["cut_down"] += 1
            return []
        if not self._faulting():
            return [(Way.DOWN, data)]
        if not self.lockstep:
            return self._queue(Way.DOWN, data, wall_s)
        self._group.append(data)
        if t is None and len(self._group) < _GROUP_MAX:
            return []  # the burst closes with its GLOBAL_POSITION_INT
        group, self._group = self._group, []
        step_ms = self.autopilot_time_ms if t is None else t
        fate = self._channels[Way.DOWN].model.fate(self._slot(step_ms))
        if not fate:
            self.counts["dropped_down"] += len(group)
            # The controller will not answer a step it never saw: answer it for the vehicle.
            return [] if t is None else self._answer(t, wall_s)
        return [(Way.DOWN, d) for _ in fate for d in group]

    def from_controller(self, data: bytes, wall_s: float) -> Out:
        setpoints = self._setpoints(data) if has_setpoint(data) else []
        for sp in setpoints:
            if self.law_from_ms is None and math.hypot(sp.vx, sp.vy) >= _HOLD_M_S:
                self.law_from_ms = int(sp.time_boot_ms)
        if self.cut is not None and self.cut.active(self.autopilot_time_ms):
            self.counts["cut_up"] += 1
            return []
        if not self._faulting():
            self._delivered(setpoints)
            return [(Way.UP, data)]
        if not self.lockstep:
            return self._queue(Way.UP, data, wall_s)
        if not setpoints:
            return [(Way.UP, data)]  # wall-clock paced: passes (see the module's doc)
        stamp = int(setpoints[-1].time_boot_ms)
        fate = self._channels[Way.UP].model.fate(self._slot(stamp))
        if not fate:
            self.counts["dropped_up"] += 1
            return self._answer(stamp, wall_s)
        self._delivered(setpoints)
        return [(Way.UP, data)] * len(fate)

    def due(self, wall_s: float) -> Out:
        """The wall clock: what has become due on the autopilot's clock."""
        now = self.clock.now_ms(wall_s)
        if now is None or not self._channels:
            return []
        out: Out = []
        for way, channel in self._channels.items():
            for d in channel.pop_due(now / 1000.0):
                if way is Way.UP:
                    self._delivered(self._setpoints(d) if has_setpoint(d) else [])
                out.append((way, d))
        return out

    def wait_s(self, wall_s: float) -> float | None:
        """Wall seconds until something is due (None: nothing waits)."""
        dues = [c.next_due_s() for c in self._channels.values()]
        times = [d for d in dues if d is not None]
        if not times:
            return None
        return self.clock.wall_in_s(min(times) * 1000.0, wall_s)

    def fault_counts(self) -> dict[str, int]:
        """Both directions' fault counters, as ``<counter>_<way>`` (in_up, lost_down, ...)."""
        return {f"{k}_{way.value}": v for way, c in self._channels.items() for k, v in c.counts.items() if v}

    # -- helpers --------------------------------------------------------------------------------

    def _faulting(self) -> bool:
        return self.faults is not None and self.law_from_ms is not None

    def _slot(self, time_ms: float | None) -> int:
        """The period of the autopilot's clock since the law began: the unit of loss bursts."""
        assert self.faults is not None and self.law_from_ms is not None
        t = self.law_from_ms if time_ms is None else time_ms
        return math.floor((t - self.law_from_ms) / (1000.0 * self.faults.period_s) + 1e-9)

    def _queue(self, way: Way, data: bytes, wall_s: float) -> Out:
        now = self.clock.now_ms(wall_s)
        assert now is not None  # faults begin with a setpoint, which answers a position
        channel = self._channels[way]
        lost = channel.counts["lost"]
        channel.push(data, now / 1000.0, self._slot(now))
        if channel.counts["lost"] > lost:
            self.counts[f"dropped_{way.value}"] += 1
        return self.due(wall_s)

    def _setpoints(self, data: bytes) -> list[Any]:
        try:
            msgs = self._parser.parse_buffer(data) or []
        except mavlink.MAVError:
            return []
        return [m for m in msgs if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"]

    def _delivered(self, setpoints: list[Any]) -> None:
        if setpoints:
            self._last_setpoint = setpoints[-1]
            self._last_real_ms = int(setpoints[-1].time_boot_ms)

    def _answer(self, step_ms: int, wall_s: float) -> Out:
        """The relay's answer to a lockstep step the controller's answer will not reach: the last setpoint
        delivered, restamped; a hold once none has got through for the autopilot's setpoint timeout."""
        last = self._last_setpoint
        if last is None or self._last_real_ms is None:
            self.counts["unanswered"] += 1
            return []
        hold = step_ms - self._last_real_ms >= 1000.0 * self.setpoint_timeout_s
        if self._encoder is None:
            self._encoder = mavlink.MAVLink(None, srcSystem=last.get_srcSystem(), srcComponent=last.get_srcComponent())
            if self.signing_key is not None:
                self._encoder.signing.secret_key = self.signing_key
                self._encoder.signing.sign_outgoing = True
                self._encoder.signing.link_id = _LINK_ID
                self._encoder.signing.timestamp = timestamp_now(wall_s + self.unix_minus_wall_s)
        frame = messages.restamped_setpoint(last, step_ms, hold=hold).pack(self._encoder)
        self.counts["answered_hold" if hold else "answered_last"] += 1
        return [(Way.UP, bytes(frame))]


@dataclass
class Relay:
    autopilot: tuple[str, int]  # where the autopilot listens
    bind_host: str = "127.0.0.1"
    link: FaultyLink = field(default_factory=FaultyLink)
    clock: Callable[[], float] = time.monotonic

    def __post_init__(self) -> None:
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # faces the controller
        self.front.bind((self.bind_host, 0))
        self.front.setblocking(False)
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # faces the autopilot
        self.back.bind((self.bind_host, 0))
        self.back.setblocking(False)
        self.controller: tuple[str, int] | None = None

    @property
    def counts(self) -> Counter[str]:
        return self.link.counts

    @property
    def cut(self) -> Cut | None:
        return self.link.cut

    @cut.setter
    def cut(self, value: Cut | None) -> None:
        self.link.cut = value

    @property
    def url(self) -> str:
        host, port = self.front.getsockname()[:2]
        return f"udpout:{host}:{port}"

    def filenos(self) -> list[int]:
        return [self.front.fileno(), self.back.fileno()]

    def pump(self) -> None:
        """Forward what is waiting on either side (non-blocking), and what has become due."""
        for _ in range(10_000):
            try:
                data, addr = self.front.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                break
            self.controller = addr
            self._send(self.link.from_controller(data, self.clock()))
        for _ in range(10_000):
            try:
                data, _ = self.back.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                break
            self._send(self.link.from_autopilot(data, self.clock()))
        self.flush()

    def flush(self) -> None:
        """Send what has become due (the wall clock's delays)."""
        self._send(self.link.due(self.clock()))

    def wait_s(self) -> float | None:
        return self.link.wait_s(self.clock())

    def _send(self, out: Out) -> None:
        for way, data in out:
            if way is Way.UP:
                sock, to = self.back, self.autopilot
            elif self.controller is not None:
                sock, to = self.front, self.controller
            else:
                continue
            try:
                sock.sendto(data, to)
                self.counts[way.value] += 1
            except OSError:
                self.counts[f"send_error_{way.value}"] += 1

    def summary(self) -> dict[str, int]:
        """What it forwarded, cut and answered, and the faults' counters (``lost_down``, ``in_up``, ...)."""
        out = {**self.counts, **self.link.fault_counts()}
        if self.link.law_from_ms is not None:
            out["law_from_ms"] = self.link.law_from_ms
        return out

    def close(self) -> None:
        self.front.close()
        self.back.close()

"""A MAVLink link with faults: a UDP relay between one controller and its autopilot.

The controller talks to the relay (``udpout:127.0.0.1:<listen port>``) as it would to the autopilot; the
relay forwards every datagram both ways, except while the link is *cut*: then both directions are
dropped and counted. The cut is placed on the autopilot's clock, read from the ``time_boot_ms`` of the
GLOBAL_POSITION_INT frames that pass, so in lockstep it lasts the same simulated time however fast the
run goes. :func:`position_time_ms` is pure; :class:`Relay` is the thin socket adapter, driven by the
runner's loop (``fileno``s to select on, ``pump`` when readable).
"""

from __future__ import annotations

import socket
import struct
from collections import Counter
from dataclasses import dataclass, field

GLOBAL_POSITION_INT = 33
_V2_MAGIC = 0xFD
_V2_HEADER = 10  # magic, len, incompat, compat, seq, sysid, compid, msgid (3 bytes)


def position_time_ms(datagram: bytes) -> int | None:
    """The ``time_boot_ms`` of every MAVLink 2 GLOBAL_POSITION_INT frame in a datagram (the last one), or
    None. Reads the frame headers only; a malformed datagram gives None."""
    found = None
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
            break
        if msgid == GLOBAL_POSITION_INT and length >= 4:
            found = struct.unpack_from("<I", datagram, i + _V2_HEADER)[0]
        i = end
    return found


@dataclass(frozen=True)
class Cut:
    """Drop everything between [from_ms, from_ms + for_ms) of the autopilot's clock."""

    from_ms: int
    for_ms: int

    def active(self, now_ms: int | None) -> bool:
        return now_ms is not None and self.from_ms <= now_ms < self.from_ms + self.for_ms


@dataclass
class Relay:
    autopilot: tuple[str, int]  # where the autopilot listens
    bind_host: str = "127.0.0.1"
    cut: Cut | None = None
    counts: Counter[str] = field(default_factory=Counter)
    autopilot_time_ms: int | None = None

    def __post_init__(self) -> None:
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # faces the controller
        self.front.bind((self.bind_host, 0))
        self.front.setblocking(False)
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # faces the autopilot
        self.back.bind((self.bind_host, 0))
        self.back.setblocking(False)
        self.controller: tuple[str, int] | None = None

    @property
    def url(self) -> str:
        host, port = self.front.getsockname()[:2]
        return f"udpout:{host}:{port}"

    def filenos(self) -> list[int]:
        return [self.front.fileno(), self.back.fileno()]

    def pump(self) -> None:
        """Forward what is waiting on either side (non-blocking)."""
        for _ in range(10_000):
            try:
                data, addr = self.front.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                break
            self.controller = addr
            self._forward(self.back, data, self.autopilot, "up")
        for _ in range(10_000):
            try:
                data, _ = self.back.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                break
            t = position_time_ms(data)
            if t is not None:
                self.autopilot_time_ms = t
            if self.controller is not None:
                self._forward(self.front, data, self.controller, "down")

    def _forward(self, sock: socket.socket, data: bytes, to: tuple[str, int], way: str) -> None:
        if self.cut is not None and self.cut.active(self.autopilot_time_ms):
            self.counts[f"cut_{way}"] += 1
            return
        try:
            sock.sendto(data, to)
            self.counts[way] += 1
        except OSError:
            self.counts[f"send_error_{way}"] += 1

    def close(self) -> None:
        self.front.close()
        self.back.close()

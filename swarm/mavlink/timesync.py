"""The autopilot's clock as seen from the controller's, and the running figures of a UAV's timing.

:class:`TimeSync` is an NTP-style estimator over TIMESYNC exchanges (ArduPilot and PX4 answer a request
with ``tc1`` = their time since boot and the request's ``ts1`` echoed): the controller stamps a request with
its own clock (``sent_s``), the autopilot answers with its clock (``remote_s``), the controller notes when
the answer came (``received_s``). Assuming the two legs take equally long, the autopilot's clock read
``remote_s`` halfway through the round trip. Of the last ``window`` exchanges the one with the least round
trip is the least disturbed by queueing and jitter, so the offset comes from it; the round trips of the
others still say how long a message takes on this link (half the median round trip: the one-way delay a
setpoint sent now can expect).

Each exchange also bounds the offset for certain: the answer was made between the request's leaving and the
answer's coming (give or take the autopilot clock's ``resolution_s``). A clock that stepped or changed pace
(a simulator that fell behind real time under load) shows as an exchange whose bounds miss those of the
ones before it; those older ones are then dropped, so the estimate follows within one exchange. A telemetry
report is another bound: it was measured before it was read (:meth:`TimeSync.seen`), so the autopilot's
clock cannot be behind its stamp.

The autopilot's clock may run at a known multiple of the controller's (``rate``: a simulator at 5x real
time runs five autopilot seconds per wall second; 1 in the field). Crystal drift (tens of ppm) is left to
the window: old exchanges fall out of it.

:class:`Stat` keeps count, mean, least and largest of one figure (a telemetry age, a latency) without
keeping the samples.

Pure: no clock and no sockets here; every time is passed in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from statistics import median

DEFAULT_WINDOW = 16


@dataclass(frozen=True)
class Exchange:
    sent_s: float  # the controller's clock when the request left
    remote_s: float  # the autopilot's clock in its answer
    received_s: float  # the controller's clock when the answer came

    def round_trip_s(self, rate: float) -> float:
        """In the autopilot's seconds."""
        return rate * (self.received_s - self.sent_s)

    def offset_s(self, rate: float) -> float:
        """autopilot clock - rate * controller clock, taking the answer as made halfway through."""
        return self.remote_s - rate * 0.5 * (self.sent_s + self.received_s)

    def bounds_s(self, rate: float, resolution_s: float) -> tuple[float, float]:
        """The offsets this exchange allows: the answer made at some instant of the round trip."""
        return self.remote_s - rate * self.received_s - resolution_s, self.remote_s - rate * self.sent_s + resolution_s


@dataclass(frozen=True)
class TimeSync:
    rate: float = 1.0  # autopilot seconds per controller second
    window: int = DEFAULT_WINDOW
    resolution_s: float = 0.0  # how coarsely the autopilot's clock ticks (its seconds)
    exchanges: tuple[Exchange, ...] = ()  # oldest first, all consistent with one offset
    floor_s: float = -math.inf  # the least offset the newest telemetry report allows
    rejected: int = 0  # answers that cannot be ours: from the future, non-finite, negative round trip
    restarts: int = 0  # times the autopilot's clock stepped or changed pace (older exchanges dropped)

    def add(self, sent_s: float, remote_s: float, received_s: float) -> TimeSync:
        """The estimator with one more exchange (or with it counted as rejected)."""
        values = (sent_s, remote_s, received_s)
        if not all(math.isfinite(v) for v in values) or received_s < sent_s:
            return replace(self, rejected=self.rejected + 1)
        new = Exchange(sent_s, remote_s, received_s)
        lo, hi = new.bounds_s(self.rate, self.resolution_s)
        kept = [new]
        for old in reversed(self.exchanges[-(self.window - 1) :] if self.window > 1 else ()):
            o_lo, o_hi = old.bounds_s(self.rate, self.resolution_s)
            if max(lo, o_lo) > min(hi, o_hi):
                break  # not one clock with the newer ones
            lo, hi = max(lo, o_lo), min(hi, o_hi)
            kept.append(old)
        restarted = len(kept) < min(len(self.exchanges) + 1, self.window)
        return replace(self, exchanges=tuple(reversed(kept)), restarts=self.restarts + restarted)

    def seen(self, remote_s: float, local_s: float) -> TimeSync:
        """A report stamped ``remote_s`` by the autopilot was in hand at ``local_s``: its clock read at least
        ``remote_s`` then."""
        if not (math.isfinite(remote_s) and math.isfinite(local_s)):
            return replace(self, rejected=self.rejected + 1)
        return replace(self, floor_s=remote_s - self.rate * local_s)

    @property
    def synced(self) -> bool:
        return bool(self.exchanges)

    def _best(self) -> Exchange | None:
        return min(self.exchanges, key=lambda e: e.received_s - e.sent_s, default=None)

    @property
    def offset_s(self) -> float | None:
        """The least round trip's midpoint, kept within what every exchange and the newest report allow."""
        best = self._best()
        if best is None:
            return None
        bounds = [e.bounds_s(self.rate, self.resolution_s) for e in self.exchanges]
        lo, hi = max(b[0] for b in bounds), min(b[1] for b in bounds)
        offset = min(max(best.offset_s(self.rate), lo), hi)
        return max(offset, self.floor_s)

    @property
    def round_trip_s(self) -> float | None:
        """The least round trip in the window (autopilot seconds)."""
        best = self._best()
        return None if best is None else best.round_trip_s(self.rate)

    @property
    def one_way_s(self) -> float | None:
        """What a message to the autopilot takes (autopilot seconds): half the median round trip."""
        if not self.exchanges:
            return None
        return 0.5 * median(e.round_trip_s(self.rate) for e in self.exchanges)

    def remote_at(self, local_s: float) -> float | None:
        """The autopilot's clock when the controller's reads ``local_s``."""
        offset = self.offset_s
        return None if offset is None else self.rate * local_s + offset

    def local_at(self, remote_s: float) -> float | None:
        """The controller's clock when the autopilot's reads ``remote_s``."""
        offset = self.offset_s
        return None if offset is None else (remote_s - offset) / self.rate


@dataclass(frozen=True)
class Stat:
    """Count, mean, least and largest of one figure."""

    count: int = 0
    total: float = 0.0
    least: float = math.inf
    most: float = -math.inf

    def add(self, value: float) -> Stat:
        if not math.isfinite(value):
            return self
        return Stat(self.count + 1, self.total + value, min(self.least, value), max(self.most, value))

    @property
    def mean(self) -> float:
        return self.total / self.count if self.count else math.nan

    def as_dict(self, digits: int = 6) -> dict[str, float | int | None]:
        """JSON-ready (None where there is no sample: JSON has no NaN)."""
        if not self.count:
            return {"count": 0, "mean": None, "min": None, "max": None}
        return {
            "count": self.count,
            "mean": round(self.mean, digits),
            "min": round(self.least, digits),
            "max": round(self.most, digits),
        }

"""The one place a UAV's controller reads time: a :class:`Clock` passed in, real or fake.

Every decision of ``swarm.node`` takes the time as an argument; only the controller's loop asks a clock, and
only this one. A unit test gives it a :class:`FakeClock` and drives a whole controller through minutes of
bring-up and flight in a fraction of a second, with no sleep and no race.

``wall`` is there beside ``now`` because two figures must be on a clock the swarm's computers share rather
than one that only runs forward: a peer state's stamp when the autopilot has no GPS time, and the events'
``wall_time``. A monotonic clock has an arbitrary origin per process.
"""

from __future__ import annotations

import heapq
import time
from typing import Protocol


class Clock(Protocol):
    """What the controller asks of time."""

    def now(self) -> float:
        """Seconds on a clock that never goes back (the deadlines, the retries, the timeouts)."""
        ...

    def wall(self) -> float:
        """Seconds since the Unix epoch (shared with the other UAVs' computers, as well as NTP keeps it)."""
        ...

    def sleep(self, duration_s: float) -> None:
        """Let ``duration_s`` pass (at least; a fake clock may stop earlier at an alarm, see FakeClock)."""
        ...


class RealClock:
    """The process's clocks: ``time.monotonic``, ``time.time``, ``time.sleep``."""

    def now(self) -> float:
        return time.monotonic()

    def wall(self) -> float:
        return time.time()

    def sleep(self, duration_s: float) -> None:
        time.sleep(max(0.0, duration_s))


class FakeClock:
    """Time that moves only when slept through. ``sleep`` stops early at the first alarm (``wake_at``) it
    passes: an in-memory transport sets one for when its next message arrives, so that a controller waiting
    for data on a fake clock wakes when the data comes, as ``select`` wakes it on a real one."""

    def __init__(self, start_s: float = 0.0, wall_offset_s: float = 1.7e9) -> None:
        self.now_s = start_s
        self.wall_offset_s = wall_offset_s  # a plausible Unix time, so that stamps look like the field's
        self._alarms: list[float] = []

    def now(self) -> float:
        return self.now_s

    def wall(self) -> float:
        return self.now_s + self.wall_offset_s

    def wake_at(self, at_s: float) -> None:
        """Stop the sleep that passes ``at_s`` there."""
        if at_s > self.now_s:
            heapq.heappush(self._alarms, at_s)

    def sleep(self, duration_s: float) -> None:
        until = self.now_s + max(0.0, duration_s)
        while self._alarms and self._alarms[0] <= self.now_s:
            heapq.heappop(self._alarms)
        if self._alarms and self._alarms[0] < until:
            until = heapq.heappop(self._alarms)
        self.now_s = until

    def advance(self, duration_s: float) -> None:
        """Move on by ``duration_s``, alarms or not (a test stepping time by hand)."""
        self.now_s += max(0.0, duration_s)

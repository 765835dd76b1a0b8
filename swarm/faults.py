"""Seeded fault injection for links: loss (with bursts), delay and jitter, duplication, reordering.

A :class:`FaultyChannel` is pure: datagrams go in with the time they arrived, come out when they are due,
and every decision is drawn from a generator seeded per link. It sits in the transports (a controller's
peer receive path), never in the law.

Faults are applied on the receiving side, after the datagram has really arrived. In lockstep this keeps a
run repeatable: a controller still waits for the real message of a step, then the channel decides, from
its seed alone, whether the law sees it, late, twice, or not at all. The effect on the law is the same as
a faulty radio's.
"""

from __future__ import annotations

import heapq
import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class LinkFaults:
    loss: float = 0.0  # probability that a datagram is lost (long-run average)
    burst_s: float = 0.0  # mean length of a loss burst in seconds (0: independent losses)
    delay_s: float = 0.0  # added to every datagram
    jitter_s: float = 0.0  # plus a uniform random extra delay in [0, jitter_s]
    duplicate: float = 0.0  # probability that a datagram arrives twice
    reorder: float = 0.0  # probability that a datagram is held back behind the next one (1.5 periods)
    period_s: float = 0.5  # the link's message period: the unit of reordering and bursts

    @property
    def active(self) -> bool:
        return any(v > 0.0 for v in (self.loss, self.delay_s, self.jitter_s, self.duplicate, self.reorder))

    def validate(self) -> None:
        for name in ("loss", "duplicate", "reorder"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"{name}: expected a probability in [0, 1], got {v}")
        for name in ("burst_s", "delay_s", "jitter_s"):
            v = getattr(self, name)
            if not (v >= 0.0 and math.isfinite(v)):
                raise ValueError(f"{name}: expected seconds >= 0, got {v}")
        if not self.period_s > 0:
            raise ValueError(f"period_s: expected seconds > 0, got {self.period_s}")


@dataclass
class FaultyChannel:
    faults: LinkFaults
    rng: np.random.Generator
    counts: Counter[str] = field(default_factory=Counter)
    _queue: list[tuple[float, int, bytes]] = field(default_factory=list)
    _order: int = 0
    _in_burst: bool = False

    def _lost(self) -> bool:
        f = self.faults
        if f.loss <= 0.0:
            return False
        if f.burst_s <= 0.0:
            return bool(self.rng.random() < f.loss)
        # Two-state (Gilbert) model stepped once per datagram: bursts of mean burst_s / period_s datagrams,
        # the long-run loss fraction f.loss.
        mean_burst = max(1.0, f.burst_s / f.period_s)
        leave = 1.0 / mean_burst
        enter = min(1.0, f.loss * leave / max(1e-12, 1.0 - f.loss))
        self._in_burst = bool(self.rng.random() < (1.0 - leave if self._in_burst else enter))
        return self._in_burst

    def push(self, data: bytes, now_s: float) -> None:
        self.counts["in"] += 1
        if self._lost():
            self.counts["lost"] += 1
            return
        f = self.faults
        copies = 2 if f.duplicate > 0.0 and self.rng.random() < f.duplicate else 1
        if copies == 2:
            self.counts["duplicated"] += 1
        for _ in range(copies):
            due = now_s + f.delay_s + (self.rng.random() * f.jitter_s if f.jitter_s > 0.0 else 0.0)
            if f.reorder > 0.0 and self.rng.random() < f.reorder:
                due += 1.5 * f.period_s
                self.counts["reordered"] += 1
            heapq.heappush(self._queue, (due, self._order, data))
            self._order += 1

    def pop_due(self, now_s: float) -> list[bytes]:
        out = []
        while self._queue and self._queue[0][0] <= now_s:
            out.append(heapq.heappop(self._queue)[2])
        self.counts["out"] += len(out)
        return out

    def pending(self) -> int:
        return len(self._queue)

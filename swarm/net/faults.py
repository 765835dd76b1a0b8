"""Seeded fault injection for links: loss (with bursts), delay and jitter, duplication, reordering.

:class:`FaultModel` is the model, pure: for each datagram (or each unit of a link's traffic) it draws,
from a generator seeded per link, whether it is lost and otherwise when each copy of it arrives.
:class:`FaultyChannel` puts the model on a queue: datagrams go in with the time they arrived and come out
when they are due. Both sit in the transports (a controller's peer receive path, the MAVLink relay of
``swarm/mavlink/relay.py``), never in the law.

Peer faults are applied on the receiving side, after the datagram has really arrived. In lockstep this
keeps a run repeatable: a controller still waits for the real message of a step, then the channel decides,
from its seed alone, whether the law sees it, late, twice, or not at all. The effect on the law is the same
as a faulty radio's.

Loss bursts follow a two-state (Gilbert) chain. It steps once per datagram by default (a peer link carries
one message per period), or once per *slot* when the caller passes one: a period of the link's clock, so
that a link carrying many datagrams per period (MAVLink telemetry) has bursts of ``burst_s`` in time, and
every datagram of a period shares the state.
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

    @property
    def delays(self) -> bool:
        """Does any datagram arrive later than it was sent (delay, jitter, reordering)?"""
        return self.delay_s > 0.0 or self.jitter_s > 0.0 or self.reorder > 0.0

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


# Slots further apart than this: the burst chain has forgotten its state; draw it afresh.
_CHAIN_MEMORY_SLOTS = 1000


@dataclass
class FaultModel:
    """The fault model of one link (one direction), its draws from ``rng`` alone."""

    faults: LinkFaults
    rng: np.random.Generator
    counts: Counter[str] = field(default_factory=Counter)
    _in_burst: bool = False
    _slot: int | None = None

    def _chain(self) -> tuple[float, float]:
        """The burst chain's (enter, leave) probabilities per step: bursts of mean burst_s / period_s
        steps, the long-run loss fraction ``loss``."""
        f = self.faults
        leave = 1.0 / max(1.0, f.burst_s / f.period_s)
        enter = min(1.0, f.loss * leave / max(1e-12, 1.0 - f.loss))
        return enter, leave

    def _step_chain(self) -> None:
        enter, leave = self._chain()
        self._in_burst = bool(self.rng.random() < (1.0 - leave if self._in_burst else enter))

    def _lost(self, slot: int | None) -> bool:
        f = self.faults
        if f.loss <= 0.0:
            return False
        if f.burst_s <= 0.0:
            return bool(self.rng.random() < f.loss)
        if slot is None:
            self._step_chain()
        elif self._slot is None or slot != self._slot:
            gap = 1 if self._slot is None else slot - self._slot
            if not 0 < gap <= _CHAIN_MEMORY_SLOTS:
                enter, leave = self._chain()
                self._in_burst = bool(self.rng.random() < enter / (enter + leave))  # the stationary state
            else:
                for _ in range(gap):
                    self._step_chain()
            self._slot = slot
        return self._in_burst

    def fate(self, slot: int | None = None) -> list[float]:
        """What happens to the next datagram: the delay of each copy that arrives, in seconds (none: lost,
        two: duplicated). ``slot``: the period of the link's clock it was sent in (see the module's doc)."""
        self.counts["in"] += 1
        if self._lost(slot):
            self.counts["lost"] += 1
            return []
        f = self.faults
        copies = 2 if f.duplicate > 0.0 and self.rng.random() < f.duplicate else 1
        if copies == 2:
            self.counts["duplicated"] += 1
        out = []
        for _ in range(copies):
            delay = f.delay_s + (self.rng.random() * f.jitter_s if f.jitter_s > 0.0 else 0.0)
            if f.reorder > 0.0 and self.rng.random() < f.reorder:
                delay += 1.5 * f.period_s
                self.counts["reordered"] += 1
            out.append(delay)
        return out


@dataclass
class FaultyChannel:
    """A :class:`FaultModel` on a queue: ``push`` what arrived, ``pop_due`` what the receiver gets now."""

    faults: LinkFaults
    rng: np.random.Generator
    counts: Counter[str] = field(default_factory=Counter)
    # A serial or radio link is a queue: jitter delays a datagram and those behind it, never lets one overtake
    # another (only ``reorder`` does). Datagrams between peers go their own ways (fifo False).
    fifo: bool = False
    _queue: list[tuple[float, int, bytes]] = field(default_factory=list)
    _order: int = 0
    _last_due_s: float = -math.inf
    model: FaultModel = field(init=False)

    def __post_init__(self) -> None:
        self.model = FaultModel(self.faults, self.rng, self.counts)

    def push(self, data: bytes, now_s: float, slot: int | None = None) -> None:
        in_order_s = self.faults.delay_s + self.faults.jitter_s
        for delay in self.model.fate(slot):
            due_s = now_s + delay
            if self.fifo and delay <= in_order_s:
                due_s = max(due_s, self._last_due_s)
                self._last_due_s = due_s
            heapq.heappush(self._queue, (due_s, self._order, data))
            self._order += 1

    def pop_due(self, now_s: float) -> list[bytes]:
        return [data for _, data in self.pop_due_timed(now_s)]

    def pop_due_timed(self, now_s: float) -> list[tuple[float, bytes]]:
        """What is due by ``now_s``, each with the time it was due (on the clock of ``push``)."""
        out = []
        while self._queue and self._queue[0][0] <= now_s:
            due_s, _, data = heapq.heappop(self._queue)
            out.append((due_s, data))
        self.counts["out"] += len(out)
        return out

    def next_due_s(self) -> float | None:
        """When the next datagram is due (on the clock of ``push``), or None if none waits."""
        return self._queue[0][0] if self._queue else None

    def pending(self) -> int:
        return len(self._queue)

"""The peer table: what one UAV knows of the others, as a state machine with time passed in.

``ingest(msg, now_s)`` accepts or drops a decoded :class:`~swarm.net.protocol.PeerState` and says why;
``fresh(sender, now_s)`` gives the newest state of a peer unless it is older than ``max_age_s``. No
sockets, no clock of its own: the controller passes its clock's time, so tests run on a fake clock.

Ordering: a message is newer than the last one accepted from its sender when the sender's own timestamp
is later, or equal with a higher sequence number (a repeat within one step). The timestamp, not the
sequence number, orders messages because a sender that restarts begins its sequence again while its clock
(simulated time, or a monotonic wall clock in the field) goes on. A replayed or reordered message has an
old timestamp (under the MAC when the swarm is keyed) and is dropped. Sequence gaps count lost messages.

Because the newest stamp wins, one stamp far in the future would make every genuine state of its sender
look old for the rest of the flight. :func:`stamp_verdict` keeps stamps to a window around the receiver's
own reading of the clock they are on (simulated time in lockstep, GPS time, the wall clock); the socket
rejects and counts what falls outside it before anything else sees it.
"""

from __future__ import annotations

import enum
import math
from collections import Counter
from dataclasses import dataclass, field

from swarm.net.protocol import PeerState

# How far a peer's stamp may be from the receiver's clock, in that clock's seconds. Wide enough for wall
# clocks that NTP keeps within a second or two and for a state held back by a slow link; a state older than
# this is useless to the law anyway (its peers are dead-reckoned for at most 5 s).
STAMP_WINDOW_S = 10.0
STAMP_FUTURE = "stamp_future"
STAMP_PAST = "stamp_past"
STAMP_UNJUDGED = "stamp_unjudged"


def stamp_verdict(time_s: float, clock_s: float | None, window_s: float = STAMP_WINDOW_S) -> str | None:
    """None if a peer's stamp ``time_s`` is within ``window_s`` of the receiver's ``clock_s``, else why not
    (STAMP_FUTURE, STAMP_PAST; STAMP_UNJUDGED while the receiver cannot read that clock, ``clock_s`` None:
    taken then, a forged stamp would still mute its sender, and a controller without its own telemetry yet
    does nothing with its peers' states anyway)."""
    if clock_s is None:
        return STAMP_UNJUDGED
    if time_s > clock_s + window_s:
        return STAMP_FUTURE
    if time_s < clock_s - window_s:
        return STAMP_PAST
    return None


class Verdict(enum.StrEnum):
    ACCEPTED = "accepted"
    DUPLICATE = "duplicate"
    OLD = "old"  # an older sequence number: reordered or replayed
    SELF = "self"  # our own message, looped back
    UNKNOWN = "unknown"  # not a UAV of this swarm


@dataclass
class _Entry:
    state: PeerState
    received_s: float


@dataclass
class PeerTable:
    own: int  # our UAV number
    swarm_size: int
    max_age_s: float  # states older than this (by our receive time) are stale
    _peers: dict[int, _Entry] = field(default_factory=dict)
    counts: Counter[str] = field(default_factory=Counter)

    def ingest(self, msg: PeerState, now_s: float) -> Verdict:
        verdict = self._judge(msg)
        self.counts[verdict.value] += 1
        if verdict is Verdict.ACCEPTED:
            self._peers[msg.sender] = _Entry(msg, now_s)
        return verdict

    def _judge(self, msg: PeerState) -> Verdict:
        if msg.sender == self.own:
            return Verdict.SELF
        if not 1 <= msg.sender <= self.swarm_size:
            return Verdict.UNKNOWN
        last = self._peers.get(msg.sender)
        if last is None:
            return Verdict.ACCEPTED
        prev = last.state
        if msg.seq == prev.seq and msg.time_s == prev.time_s:
            return Verdict.DUPLICATE
        if msg.time_s > prev.time_s or (msg.time_s == prev.time_s and msg.seq > prev.seq):
            if msg.seq > prev.seq + 1:
                self.counts["lost"] += msg.seq - prev.seq - 1
            return Verdict.ACCEPTED
        return Verdict.OLD

    def fresh(self, sender: int, now_s: float) -> PeerState | None:
        """The newest state of ``sender`` if received within ``max_age_s``."""
        entry = self._peers.get(sender)
        if entry is None or now_s - entry.received_s > self.max_age_s:
            return None
        return entry.state

    def newest(self, sender: int) -> PeerState | None:
        """The newest state of ``sender``, however old."""
        entry = self._peers.get(sender)
        return None if entry is None else entry.state

    def age(self, sender: int, now_s: float) -> float:
        """Time since ``sender``'s newest state was received (inf if never)."""
        entry = self._peers.get(sender)
        return math.inf if entry is None else now_s - entry.received_s

    def stale(self, now_s: float) -> list[int]:
        """Peers heard from once but not within ``max_age_s``."""
        return sorted(s for s, e in self._peers.items() if now_s - e.received_s > self.max_age_s)

    def heard(self) -> list[int]:
        return sorted(self._peers)

"""Whether a peer missed a step, told apart from a link that is merely slow.

A peer whose controller did not answer a step flies a setpoint that was not planned for now, and its vehicle
brakes where it is once none has reached it for the autopilot's timeout: its neighbours keep clear of it as
of a vehicle that does not cooperate. Its state being old is the sign; but over a link that delays every
datagram by a second every state is a second old, from a peer that answers every step. So the age that
counts is the age beyond the link's own lag: the smallest age at which the peer's states were first seen
over the last four periods. A peer that misses steps sends no new state, so its lag stays what the link showed
while it was sending; a lag seen no more within the memory is forgotten (0: the plain age rules again).
Pure: the caller passes each state's key, its age and the time.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

# A peer state this many periods older than its link's usual lag missed a step.
MISSED_STEP_PERIODS = 1.5
# How long a first-seen age counts toward the lag: four states, enough for a jittered link's low end; a link
# that slows down (its faults start, a route changes) is taken at its new lag after that long.
LAG_MEMORY_PERIODS = 4


@dataclass
class PeerLag:
    memory_s: float  # how long an age seen is remembered as the link's lag
    _first_seen: dict[int, deque[tuple[float, float]]] = field(default_factory=dict)  # peer: (time, age)
    _last_key: dict[int, int] = field(default_factory=dict)

    def observe(self, peer: int, key: int, now_s: float, age_s: float) -> None:
        """The peer's newest state (``key``: its step or sequence number) at ``now_s``, ``age_s`` old: a state
        seen for the first time gives its age to the lag."""
        if self._last_key.get(peer) == key:
            return
        self._last_key[peer] = key
        seen = self._first_seen.setdefault(peer, deque())
        seen.append((now_s, max(0.0, age_s)))
        while seen and seen[0][0] < now_s - self.memory_s:
            seen.popleft()

    def lag_s(self, peer: int, now_s: float) -> float:
        """The link's lag for the peer: the smallest first-seen age within the memory, 0 without one."""
        seen = self._first_seen.get(peer)
        ages = [age for t, age in seen if t >= now_s - self.memory_s] if seen else []
        return min(ages) if ages else 0.0

    def missed(self, peer: int, now_s: float, age_s: float, period_s: float) -> bool:
        """Whether a state ``age_s`` old means the peer missed a step: older than its link's lag by more
        than MISSED_STEP_PERIODS periods."""
        return age_s - self.lag_s(peer, now_s) > MISSED_STEP_PERIODS * period_s

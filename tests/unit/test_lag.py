"""A peer that missed a step, told apart from a slow link (swarm/node/lag.py)."""

from __future__ import annotations

from swarm.node.lag import PeerLag

T = 0.5


def test_a_link_that_delays_every_state_is_not_a_missed_step() -> None:
    lag = PeerLag(memory_s=10.0)
    # Every step a new state of two steps before (a 1 s delay): always 1 s old, never a missed step.
    for k in range(2, 40):
        lag.observe(2, key=k - 2, now_s=k * T, age_s=2 * T)
        assert not lag.missed(2, k * T, 2 * T, T)
    assert lag.lag_s(2, 40 * T) == 2 * T


def test_a_peer_that_stops_answering_misses_steps_over_its_lag() -> None:
    lag = PeerLag(memory_s=10.0)
    for k in range(2, 20):
        lag.observe(2, key=k - 2, now_s=k * T, age_s=2 * T)
    # It falls silent after its state of step 17 (seen at step 19): the same state, older each step.
    ages = {k: (k - 17) * T for k in range(20, 24)}
    for k, age in ages.items():
        lag.observe(2, key=17, now_s=k * T, age_s=age)
    # Half a period over its lag at step 20 (not yet: the link's jitter), a whole one at step 21.
    assert [lag.missed(2, k * T, a, T) for k, a in ages.items()] == [False, True, True, True]


def test_without_a_lag_the_plain_age_rule_holds() -> None:
    lag = PeerLag(memory_s=10.0)
    assert not lag.missed(3, 0.0, 1.5 * T, T)
    assert lag.missed(3, 0.0, 1.5 * T + 1e-9, T)


def test_a_lag_is_forgotten_after_the_memory() -> None:
    lag = PeerLag(memory_s=2.0)
    lag.observe(2, key=1, now_s=0.0, age_s=1.0)
    assert lag.lag_s(2, 1.0) == 1.0
    # Silent for longer than the memory: its old lag no longer excuses its age.
    assert lag.lag_s(2, 5.0) == 0.0
    assert lag.missed(2, 5.0, 5.0, T)


def test_the_smallest_first_seen_age_is_the_lag() -> None:
    lag = PeerLag(memory_s=10.0)
    # Jitter: states first seen 1.0 or 1.5 s old; a state seen again later adds nothing.
    for k, age in enumerate([1.0, 1.5, 1.0, 1.5, 1.5]):
        lag.observe(4, key=k, now_s=k * T, age_s=age)
        lag.observe(4, key=k, now_s=k * T + 0.25, age_s=age + 0.25)
    assert lag.lag_s(4, 5 * T) == 1.0
    assert not lag.missed(4, 5 * T, 1.5, T)

"""The schedule and the chain (swarm.node.schedule, swarm.node.chain), and the fake clock they are driven on."""

from __future__ import annotations

import pytest

from swarm.core.law import Role
from swarm.node import chain, schedule
from swarm.node.bringup import Phase
from swarm.node.clock import FakeClock
from swarm.node.schedule import Pace, Schedule

LOCKSTEP = Pace(lockstep=True, period_s=0.5)
WALL = Pace(lockstep=False, period_s=0.5, speedup=1.0)


def test_the_fake_clock_moves_only_when_slept_through_and_stops_at_an_alarm() -> None:
    clock = FakeClock(start_s=10.0)
    assert clock.now() == 10.0 and clock.wall() == pytest.approx(10.0 + 1.7e9)
    clock.wake_at(10.2)
    clock.wake_at(9.0)  # in the past: no alarm
    clock.sleep(1.0)
    assert clock.now() == pytest.approx(10.2)  # data came: the sleep ends there
    clock.sleep(1.0)
    assert clock.now() == pytest.approx(11.2)
    clock.advance(0.3)
    assert clock.now() == pytest.approx(11.5)


def test_lockstep_a_step_is_due_once_per_new_position_time_with_its_whole_ring() -> None:
    s = Schedule()
    s, t, answer = schedule.due(s, None, 0.0, Phase.FLYING, True, LOCKSTEP)
    assert t is None
    s, t, answer = schedule.due(s, 1500, 0.0, Phase.FLYING, False, LOCKSTEP)
    assert t is None  # the ring of that time is not whole yet
    s, t, answer = schedule.due(s, 1500, 0.0, Phase.FLYING, True, LOCKSTEP)
    assert t == 1500 and answer is None
    s = schedule.answered(s, 1500)
    assert schedule.due(s, 1500, 9.0, Phase.FLYING, True, LOCKSTEP)[1] is None  # however long it waits
    assert schedule.due(s, 2000, 9.0, Phase.FLYING, True, LOCKSTEP)[1] == 2000


def test_wall_clock_each_report_is_answered_as_it_comes_and_the_last_again_after_one_and_a_half_periods() -> None:
    s = Schedule()
    s, t, answer = schedule.due(s, 1000, 10.0, Phase.FLYING, True, WALL)
    assert t == 1000 and answer == schedule.Answer(stale=False, delay_s=0.0)
    assert s.report_due_s == pytest.approx(10.5) and s.timesync_due_s == pytest.approx(10.4)
    s = schedule.answered(s, 1000)
    assert schedule.due(s, 1000, 10.7, Phase.FLYING, True, WALL)[1] is None
    s2, t, answer = schedule.due(s, 1000, 10.75, Phase.FLYING, True, WALL)
    assert t == 1000 and answer is not None and answer.stale  # no new report: the last one again
    assert s2.next_tick_s == pytest.approx(11.5) and s2.report_due_s == s.report_due_s
    # A new report, read 0.07 s after data woke us: late (more than a tenth of a period).
    s3, t, answer = schedule.due(Schedule(last_step_ms=1000, woke_s=10.45), 1500, 10.52, Phase.FLYING, True, WALL)
    assert t == 1500 and answer is not None and answer.delay_s == pytest.approx(0.07) and answer.late(WALL)
    assert s3.woke_s is None
    # Hovering: answered the same way, not counted.
    assert schedule.due(Schedule(), 1000, 10.0, Phase.HOVER, True, WALL)[2] is None


def test_wall_clock_px4_streams_at_ten_hertz_before_offboard() -> None:
    s, times = Schedule(), []
    for k in range(40):
        now_s = k * 0.025
        s, t, _ = schedule.due(s, 0, now_s, Phase.STREAMING, True, WALL)
        if t is not None:
            times.append(now_s)
    assert len(times) == 10  # one every 0.1 s over a second, whatever the period


def test_the_wait_is_until_the_first_deadline_and_quiet_in_the_first_part_of_a_period() -> None:
    s = Schedule(next_tick_s=10.3, report_due_s=10.5)
    w = schedule.wait(s, 10.0, Phase.FLYING, True, (11.0, 10.8), WALL)
    assert w.timeout_s == pytest.approx(0.3) and w.answering and w.quiet_until_s == pytest.approx(10.4)
    w = schedule.wait(s, 10.0, Phase.CLIMBING, False, (11.0, 10.8), WALL)
    assert w.timeout_s == pytest.approx(0.5) and not w.answering  # no tick of its own while ArduPilot climbs
    w = schedule.wait(Schedule(pending_ms=1000, pending_deadline_s=10.1), 10.0, Phase.FLYING, True, (11.0,), LOCKSTEP)
    assert w.timeout_s == pytest.approx(0.1) and not w.answering


def test_a_lockstep_step_waits_for_its_neighbours_until_they_are_in_or_its_time_is_up() -> None:
    s = schedule.hold_for_neighbours(Schedule(), 1500, 10.0, 0.25)
    assert schedule.settle_pending(s, 10.1, False) == (s, None, False)
    s2, t, timed_out = schedule.settle_pending(s, 10.1, True)
    assert (t, timed_out, s2.pending_ms) == (1500, False, None)
    s2, t, timed_out = schedule.settle_pending(s, 10.25, False)
    assert (t, timed_out) == (1500, True)
    assert schedule.drop_pending(s).pending_ms is None


def test_the_chain_closes_over_whoever_is_gone() -> None:
    gone = {3, 4}.__contains__
    assert chain.links(2, 6, Role.MIDDLE, gone) == (1, 5)
    assert chain.links(5, 6, Role.MIDDLE, gone) == (2, 6)
    assert chain.links(1, 6, Role.UPPER, gone) == (None, None)  # the extremes follow their borders
    assert chain.linked(2, 6, -1, lambda j: j == 1) is None  # nobody left on that side
    assert chain.chain_neighbours(5, 6, Role.MIDDLE, gone) == [2, 6]
    assert chain.waited_for(2, 6, Role.MIDDLE, False, gone) == [1, 5]
    assert chain.waited_for(2, 6, Role.MIDDLE, True, gone) == [1, 5, 6]  # with a plan: everyone still there
    assert chain.all_in({1: 7, 5: 8}, 7, [1, 5]) and not chain.all_in({1: 6, 5: 8}, 7, [1, 5])
    assert not chain.all_in({}, 0, [1])


def test_vanished_and_released_are_decided_in_steps_in_lockstep() -> None:
    assert not chain.vanished_by_steps([], 50, 0.5, 5.0)  # never heard: not vanished
    assert not chain.vanished_by_steps([50], 50, 0.5, 5.0)  # only this step's state: heard just now
    assert not chain.vanished_by_steps([30, 40], 50, 0.5, 5.0)  # 10 steps = 5 s: not more than 5 s
    assert chain.vanished_by_steps([30, 39], 50, 0.5, 5.0)
    assert not chain.vanished_by_age(None, 5.0) and chain.vanished_by_age(5.1, 5.0)
    assert not chain.released(None, 10, False)
    assert chain.released(10, 10, False) and not chain.released(10, 10, True) and chain.released(10, 11, True)


def test_only_a_change_from_the_papers_chain_is_news() -> None:
    assert not chain.relinked((None, None), (1, 3), 2)  # the first links, as the paper has them
    assert chain.relinked((None, None), (1, 4), 2)
    assert chain.relinked((1, 3), (1, 4), 2) and chain.relinked((1, 4), (1, 3), 2)
    assert not chain.relinked((1, 4), (1, 4), 2)

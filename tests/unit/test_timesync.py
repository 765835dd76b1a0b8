"""The clock estimator (NTP-style, least round trip over a window) and the timing figures."""

from __future__ import annotations

import math

import pytest

from swarm.mavlink.timesync import Stat, TimeSync


def exchange(ts: TimeSync, sent_s: float, up_s: float, down_s: float, offset_s: float, rate: float) -> TimeSync:
    """One TIMESYNC round: the request takes ``up_s`` and the answer ``down_s`` (controller seconds); the
    autopilot's clock is ``rate * t + offset_s``."""
    remote = rate * (sent_s + up_s) + offset_s
    return ts.add(sent_s, remote, sent_s + up_s + down_s)


@pytest.mark.parametrize("rate", [1.0, 5.0])
def test_a_symmetric_link_gives_the_offset_exactly(rate: float) -> None:
    ts = exchange(TimeSync(rate=rate), 10.0, 0.02, 0.02, offset_s=-1234.5, rate=rate)
    assert ts.offset_s == pytest.approx(-1234.5)
    assert ts.remote_at(20.0) == pytest.approx(rate * 20.0 - 1234.5)
    assert ts.local_at(rate * 20.0 - 1234.5) == pytest.approx(20.0)
    assert ts.round_trip_s == pytest.approx(rate * 0.04)
    assert ts.one_way_s == pytest.approx(rate * 0.02)


def test_the_least_round_trip_wins_over_jittered_ones() -> None:
    ts = TimeSync()
    # Queueing on one leg only: each such exchange biases the offset by half the extra delay.
    for k, (up, down) in enumerate([(0.30, 0.01), (0.01, 0.25), (0.01, 0.01), (0.2, 0.2), (0.01, 0.4)]):
        ts = exchange(ts, 100.0 + k, up, down, offset_s=7.0, rate=1.0)
    assert ts.offset_s == pytest.approx(7.0)
    assert ts.round_trip_s == pytest.approx(0.02)
    assert ts.one_way_s == pytest.approx(0.5 * 0.31)  # the median round trip of the five


def test_old_exchanges_leave_the_window() -> None:
    ts = TimeSync(window=3)
    ts = exchange(ts, 0.0, 0.001, 0.001, offset_s=0.0, rate=1.0)  # the best, but it will be old
    for k in range(3):
        ts = exchange(ts, 1.0 + k, 0.05, 0.05, offset_s=2.0, rate=1.0)  # the clock stepped by 2 s
    assert len(ts.exchanges) == 3
    assert ts.offset_s == pytest.approx(2.0)


@pytest.mark.parametrize(("sent", "remote", "received"), [(5.0, 1.0, 4.0), (math.nan, 1.0, 2.0), (1.0, math.inf, 2.0)])
def test_impossible_answers_are_counted_and_dropped(sent: float, remote: float, received: float) -> None:
    ts = TimeSync().add(sent, remote, received)
    assert not ts.synced and ts.rejected == 1
    assert ts.offset_s is None and ts.remote_at(1.0) is None and ts.one_way_s is None


def test_stat_keeps_mean_min_max() -> None:
    s = Stat()
    assert s.as_dict() == {"count": 0, "mean": None, "min": None, "max": None}
    for v in (0.1, 0.3, math.nan, 0.2):
        s = s.add(v)
    assert s.as_dict() == {"count": 3, "mean": 0.2, "min": 0.1, "max": 0.3}


def test_a_clock_that_steps_is_followed_within_one_exchange() -> None:
    ts = TimeSync()
    for k in range(5):
        ts = exchange(ts, float(k), 0.01, 0.01, offset_s=3.0, rate=1.0)
    ts = exchange(ts, 5.0, 0.2, 0.2, offset_s=1.0, rate=1.0)  # fell 2 s behind; a slow exchange at that
    assert ts.restarts == 1 and len(ts.exchanges) == 1
    assert ts.offset_s == pytest.approx(1.0)


def test_the_clock_is_never_behind_a_report_in_hand() -> None:
    ts = exchange(TimeSync(rate=5.0), 10.0, 0.01, 0.01, offset_s=0.0, rate=5.0)
    ts = ts.seen(remote_s=60.0, local_s=11.0)  # the autopilot has run ahead by 5 s since
    assert ts.remote_at(11.0) == pytest.approx(60.0)
    assert ts.seen(remote_s=1.0, local_s=11.0).remote_at(11.0) == pytest.approx(55.0)  # a weaker bound: no change


def test_answers_quantised_to_the_remote_tick_stay_one_clock() -> None:
    tick = 0.05
    ts = TimeSync(resolution_s=tick)
    for k in range(8):
        sent = 1.0 + 0.37 * k
        true_remote = sent + 0.001 + 100.0
        ts = ts.add(sent, math.floor(true_remote / tick) * tick, sent + 0.002)
    assert ts.restarts == 0 and len(ts.exchanges) == 8
    offset = ts.offset_s
    assert offset is not None and abs(offset - 100.0) <= tick

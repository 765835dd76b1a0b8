from __future__ import annotations

import numpy as np
import pytest

from swarm.net.faults import FaultyChannel, LinkFaults


def run(faults: LinkFaults, n: int = 4000, seed: int = 1) -> tuple[list[tuple[float, bytes]], FaultyChannel]:
    ch = FaultyChannel(faults, np.random.default_rng(seed))
    out: list[tuple[float, bytes]] = []
    for k in range(n):
        t = k * faults.period_s
        ch.push(k.to_bytes(4, "little"), t)
        out += [(t, d) for d in ch.pop_due(t)]
    out += [(1e9, d) for d in ch.pop_due(1e9)]
    return out, ch


def test_no_faults_is_a_wire() -> None:
    out, _ch = run(LinkFaults())
    assert [int.from_bytes(d, "little") for _, d in out] == list(range(4000))
    assert not LinkFaults().active


def test_loss_rate_and_bursts() -> None:
    _out, ch = run(LinkFaults(loss=0.3))
    assert ch.counts["lost"] / ch.counts["in"] == pytest.approx(0.3, abs=0.03)
    bursty, chb = run(LinkFaults(loss=0.3, burst_s=2.5))
    assert chb.counts["lost"] / chb.counts["in"] == pytest.approx(0.3, abs=0.06)
    got = {int.from_bytes(d, "little") for _, d in bursty}
    lost = np.array([k not in got for k in range(4000)])
    runs = np.diff(np.flatnonzero(np.diff(np.concatenate([[0], lost.astype(int), [0]]))))[::2]
    assert runs.mean() == pytest.approx(5.0, rel=0.3)  # 2.5 s bursts of 0.5 s messages


def test_delay_jitter_duplication_and_reordering() -> None:
    out, _ch = run(LinkFaults(delay_s=1.0, jitter_s=0.2))
    sent = {int.from_bytes(d, "little"): t for t, d in out}
    lag = [t - k * 0.5 for k, t in sent.items() if t < 1e9]
    assert min(lag) >= 1.0 and max(lag) <= 1.5
    dup, chd = run(LinkFaults(duplicate=0.1))
    assert len(dup) == 4000 + chd.counts["duplicated"] and chd.counts["duplicated"] > 300
    reo, chr_ = run(LinkFaults(reorder=0.2))
    order = [int.from_bytes(d, "little") for _, d in reo]
    assert sorted(order) == list(range(4000)) and order != list(range(4000))
    assert chr_.counts["reordered"] > 600


def test_same_seed_same_faults() -> None:
    f = LinkFaults(loss=0.2, delay_s=0.3, jitter_s=0.3, duplicate=0.05, reorder=0.1)
    assert run(f, seed=7)[0] == run(f, seed=7)[0]
    assert run(f, seed=7)[0] != run(f, seed=8)[0]


@pytest.mark.parametrize("bad", [LinkFaults(loss=1.5), LinkFaults(delay_s=-1), LinkFaults(period_s=0)])
def test_invalid_faults_are_refused(bad: LinkFaults) -> None:
    with pytest.raises(ValueError):
        bad.validate()


def test_jitter_on_a_queue_keeps_the_order_and_only_reordering_breaks_it() -> None:
    # An autopilot's link (the relay's channels) is a queue: a datagram sent 1 ms after another never overtakes
    # it, whatever its draw of jitter; between peers datagrams go their own ways. MAVLink signing refuses a frame
    # older than the last one taken, so a jitter that reordered a telemetry burst lost half of it.
    jitter = LinkFaults(delay_s=0.25, jitter_s=0.05)
    for fifo, keeps_order in ((True, True), (False, False)):
        ch = FaultyChannel(jitter, np.random.default_rng(3), fifo=fifo)
        for i in range(200):
            ch.push(bytes([i]), i * 0.001)
        out = [d[0] for d in ch.pop_due(10.0)]
        assert sorted(out) == list(range(200))
        assert (out == list(range(200))) is keeps_order
    # Each datagram still waits at least its delay, and at most the delay and jitter of the worst before it.
    ch = FaultyChannel(jitter, np.random.default_rng(3), fifo=True)
    for i in range(50):
        ch.push(bytes([i]), i * 0.1)
    timed = ch.pop_due_timed(100.0)
    for i, (due_s, _) in enumerate(timed):
        assert 0.25 <= due_s - i * 0.1 <= 0.30 + 1e-12
    # Reordering still holds a datagram back behind the next ones.
    ch = FaultyChannel(LinkFaults(delay_s=0.25, jitter_s=0.05, reorder=0.3), np.random.default_rng(3), fifo=True)
    for i in range(200):
        ch.push(bytes([i]), i * 0.01)
    out = [d[0] for d in ch.pop_due(100.0)]
    assert out != list(range(200)) and ch.counts["reordered"] > 30

"""The relay's fault placement, pure: datagrams in, datagrams out, on the autopilot's clock."""

from __future__ import annotations

from typing import Any

import pytest

from swarm.mavlink.link import mavlink
from swarm.mavlink.relay import AutopilotClock, Cut, FaultyLink, Way, position_time_ms, setpoint_timeout_s
from swarm.net.faults import LinkFaults
from swarm.net.signing import is_signed, timestamp_now

AP = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
GCS = mavlink.MAVLink(None, srcSystem=255, srcComponent=191)
T_MS = 500


def frame(msg: Any, mav: Any = AP) -> bytes:
    return bytes(msg.pack(mav))


def burst(t_ms: int) -> list[bytes]:
    """One step's telemetry as the stub sends it: two datagrams, GLOBAL_POSITION_INT closing the second."""
    ring = b"".join(
        frame(mavlink.MAVLink_distance_sensor_message(t_ms, 1, 700, 300, 0, j, 100, 0, 0, 0, [1, 0, 0, 0], 100))
        for j in range(8)
    )
    first = frame(mavlink.MAVLink_attitude_message(t_ms, 0, 0, 0.5, 0, 0, 0)) + ring
    return [first, frame(mavlink.MAVLink_global_position_int_message(t_ms, 1, 2, 3, 4, 5, 6, 7, 8))]


def setpoint(t_ms: int, vn: float, ve: float = 0.0) -> bytes:
    msg = mavlink.MAVLink_set_position_target_local_ned_message(
        t_ms, 1, 1, 1, 2503, 0, 0, 0, vn, ve, 0.0, 0, 0, 0, 0.3, 0
    )
    return frame(msg, GCS)


def heartbeat(mav: Any = GCS) -> bytes:
    return frame(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3), mav)


def decoded(out: list[tuple[Way, bytes]], way: Way) -> list[Any]:
    parser = mavlink.MAVLink(None)
    msgs: list[Any] = []
    for w, d in out:
        if w is way:
            msgs += parser.parse_buffer(d) or []
    return msgs


def test_position_time_is_read_from_frame_headers() -> None:
    gpi = frame(mavlink.MAVLink_global_position_int_message(123456, 1, 2, 3, 4, 5, 6, 7, 8))
    att = frame(mavlink.MAVLink_attitude_message(999, 0, 0, 0, 0, 0, 0))
    assert position_time_ms(gpi) == 123456
    assert position_time_ms(att) is None
    assert position_time_ms(att + gpi) == 123456
    assert position_time_ms(gpi[:-3]) is None  # truncated
    assert position_time_ms(b"") is None and position_time_ms(b"\xfd\x01") is None


def test_cut_window() -> None:
    cut = Cut(from_ms=50_000, for_ms=5_000)
    assert not cut.active(None) and not cut.active(49_999)
    assert cut.active(50_000) and cut.active(54_999)
    assert not cut.active(55_000)


def fly_lockstep(link: FaultyLink, steps: int, law_from: int = 10, noise: bool = False) -> dict[str, Any]:
    """A lockstep controller and stub around ``link``: each step the stub sends its burst; a controller that
    got the closing position answers it (velocity 1 + step / 1000 north, hover before ``law_from``). Returns
    what the stub got for each step (the stamps and north velocities of the setpoints) and what the
    controller saw. With ``noise``, wall-clock paced heartbeats cross the relay both ways in between."""
    answers: dict[int, list[float]] = {}
    seen: list[int] = []
    wall = 0.0
    for k in range(steps):
        t = k * T_MS
        got: list[tuple[Way, bytes]] = []
        for d in burst(t):
            got += link.from_autopilot(d, wall)
            if noise and k % 3 == 0:
                got += link.from_autopilot(heartbeat(AP), wall)
                got += link.from_controller(heartbeat(), wall)
        msgs = decoded(got, Way.DOWN)
        if any(m.get_type() == "GLOBAL_POSITION_INT" and m.time_boot_ms == t for m in msgs):
            seen.append(k)
            got += link.from_controller(setpoint(t, 0.0 if k < law_from else 1.0 + k / 1000.0), wall)
        for m in decoded(got, Way.UP):
            if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
                answers.setdefault(m.time_boot_ms // T_MS, []).append(round(float(m.vx), 4))
        wall += 0.01
    return {"answers": answers, "seen": seen}


def test_without_faults_the_relay_is_a_wire() -> None:
    link = FaultyLink()
    d = burst(1000)
    assert link.from_autopilot(d[0], 0.0) == [(Way.DOWN, d[0])]
    assert link.from_controller(setpoint(1000, 1.0), 0.0) == [(Way.UP, setpoint(1000, 1.0))]
    flown = fly_lockstep(FaultyLink(), 50)
    assert flown["seen"] == list(range(50)) and sorted(flown["answers"]) == list(range(50))


def test_lockstep_loss_acts_on_whole_steps_from_the_law_on_and_every_step_is_answered() -> None:
    link = FaultyLink(LinkFaults(loss=0.2, period_s=0.5), seed=3, uav=2)
    flown = fly_lockstep(link, 2000)
    answers, seen = flown["answers"], flown["seen"]
    assert link.law_from_ms == 10 * T_MS
    # Nothing lost before the law; afterwards about 20 % of the bursts.
    assert seen[:11] == list(range(11))
    lost_down = 2000 - len(seen)
    assert lost_down == link.fault_counts()["lost_down"]
    assert lost_down / 1990 == pytest.approx(0.2, abs=0.03)
    # No step is left for the stub's lockstep timeout: each one is answered exactly once.
    assert sorted(answers) == list(range(2000)) and all(len(v) == 1 for v in answers.values())
    # A step the controller answered but whose setpoint was lost, or that it never saw, flies the last
    # setpoint that got through (the velocity of an earlier step).
    stale = [k for k, v in answers.items() if k > 10 and v[0] != round(1.0 + k / 1000.0, 4)]
    up = link.fault_counts()
    assert len(stale) == lost_down + up["lost_up"] and up["lost_up"] / up["in_up"] == pytest.approx(0.2, abs=0.03)
    answered = link.counts["answered_last"] + link.counts["answered_hold"]  # a hold after 3 s of losses
    assert answered == len(stale) and link.counts["dropped_down"] == 2 * lost_down
    for k in stale:
        assert answers[k][0] < round(1.0 + k / 1000.0, 4)


def test_lockstep_faults_repeat_with_the_seed_whatever_the_wall_clock_traffic() -> None:
    faults = LinkFaults(loss=0.3, burst_s=1.5, duplicate=0.1, period_s=0.5)
    a = fly_lockstep(FaultyLink(faults, seed=7, uav=1), 600)
    b = fly_lockstep(FaultyLink(faults, seed=7, uav=1), 600, noise=True)
    c = fly_lockstep(FaultyLink(faults, seed=8, uav=1), 600)
    d = fly_lockstep(FaultyLink(faults, seed=7, uav=1), 600, law_from=40)  # the law starts later
    assert a["seen"] == b["seen"] and a["answers"] == b["answers"]
    assert a["seen"] != c["seen"]
    # Faults count from the law's first step: the same pattern, 30 steps later.
    assert [k + 30 for k in a["seen"] if k >= 10][:200] == [k for k in d["seen"] if k >= 40][:200]


def test_a_long_outage_brakes_as_the_autopilot_would() -> None:
    link = FaultyLink(LinkFaults(loss=0.9, burst_s=30, period_s=0.5), seed=1, setpoint_timeout_s=3.0)
    flown = fly_lockstep(link, 400)
    assert link.counts["answered_hold"] > 0
    # Held (zero velocity) only after 3 s (6 steps) in which nothing got through.
    last_real = 0
    for k in range(11, 400):
        v = flown["answers"][k][0]
        if k in flown["seen"] and v == round(1.0 + k / 1000.0, 4):
            last_real = k
        elif v == 0.0:
            assert (k - last_real) * T_MS >= 3000


def param_value(name: bytes, value: float) -> bytes:
    return frame(mavlink.MAVLink_param_value_message(name, value, mavlink.MAV_PARAM_TYPE_REAL32, 12, 2))


def test_the_setpoint_timeout_is_read_off_the_autopilots_param_value() -> None:
    # MAVLink 2 cuts a payload's trailing zeros: a short name and a zero type still read.
    assert setpoint_timeout_s(param_value(b"GUID_TIMEOUT", 1.5)) == 1.5
    assert setpoint_timeout_s(param_value(b"COM_OF_LOSS_T", 0.5) + burst(T_MS)[1]) == 0.5
    assert setpoint_timeout_s(param_value(b"GUID_TIMEOUT_X", 1.5)) is None  # another parameter
    assert setpoint_timeout_s(param_value(b"LOIT_BRK_ACCEL", 250.0)) is None
    assert setpoint_timeout_s(param_value(b"GUID_TIMEOUT", float("nan"))) is None
    assert setpoint_timeout_s(param_value(b"GUID_TIMEOUT", 1.5)[:-6]) is None  # truncated frame
    assert setpoint_timeout_s(b"\xfd" * 40) is None


def test_a_shorter_setpoint_timeout_passing_to_the_controller_brakes_sooner() -> None:
    # The controller set GUID_TIMEOUT to 1.5 s at bring-up; the relay, answering for the vehicle, holds after
    # 1.5 s of losses as the autopilot now would.
    link = FaultyLink(LinkFaults(loss=0.9, burst_s=30, period_s=0.5), seed=1)
    assert link.setpoint_timeout_s == 3.0
    assert link.from_autopilot(param_value(b"GUID_TIMEOUT", 1.5), 0.0) == [
        (Way.DOWN, param_value(b"GUID_TIMEOUT", 1.5))
    ]
    assert link.setpoint_timeout_s == 1.5
    flown = fly_lockstep(link, 400)
    since_ms = []  # at each held step, how long nothing had got through
    last_real = 0
    for k in range(11, 400):
        v = flown["answers"][k][0]
        if k in flown["seen"] and v == round(1.0 + k / 1000.0, 4):
            last_real = k
        elif v == 0.0:
            since_ms.append((k - last_real) * T_MS)
    assert since_ms and 1500 <= min(since_ms) < 3000


def test_lockstep_refuses_delays() -> None:
    for bad in (LinkFaults(delay_s=0.25), LinkFaults(jitter_s=0.1), LinkFaults(reorder=0.1)):
        with pytest.raises(ValueError, match="wall clock"):
            FaultyLink(bad, lockstep=True)
        FaultyLink(bad, lockstep=False)  # fine on the wall clock
    with pytest.raises(ValueError):
        FaultyLink(LinkFaults(loss=2.0))


def test_autopilot_clock_extrapolates_on_the_wall_clock_and_never_goes_back() -> None:
    wall = AutopilotClock(speedup=5.0)
    assert wall.now_ms(0.0) is None
    wall.seen(10_000, 1.0)
    assert wall.now_ms(1.1) == pytest.approx(10_500)
    assert wall.wall_in_s(11_000, 1.1) == pytest.approx(0.1)
    wall.seen(10_400, 1.2)  # the autopilot lags the extrapolation: the clock waits instead of going back
    assert wall.now_ms(1.2) == pytest.approx(10_500)
    stopped = AutopilotClock(speedup=None)
    stopped.seen(5000, 0.0)
    assert stopped.now_ms(100.0) == 5000 and stopped.wall_in_s(6000, 0.0) is None


def test_wall_clock_delay_and_jitter_are_autopilot_time() -> None:
    """At 5x, a 0.25 s delay (+ up to 0.1 s jitter) of the autopilot's clock is 50-70 ms of wall time."""
    link = FaultyLink(LinkFaults(delay_s=0.25, jitter_s=0.1, period_s=0.5), lockstep=False, speedup=5.0, seed=2)
    assert link.from_autopilot(burst(0)[1], 0.0)  # before the law: passes at once
    assert link.from_controller(setpoint(0, 1.0), 0.0) == []  # the law's first setpoint: held
    lags_ms: list[float] = []
    waits: list[float] = []
    for tick in range(10_000):  # 10 s of wall time in 1 ms ticks; a setpoint every 20 ms, stamped when sent
        wall = tick / 1000.0
        now = link.clock.now_ms(wall) or 0.0
        out = link.from_controller(setpoint(round(now), 1.0), wall) if tick % 20 == 0 else link.due(wall)
        lags_ms += [now - m.time_boot_ms for m in decoded(out, Way.UP)]
        wait = link.wait_s(wall)
        if wait is not None:
            waits.append(wait)
    assert len(lags_ms) > 450
    assert min(lags_ms) >= 250 - 1 and max(lags_ms) <= 350 + 5 + 1  # + one 1 ms tick of 5 ms autopilot time
    assert max(lags_ms) - min(lags_ms) > 80  # the jitter spreads them
    assert max(waits) <= 0.07 + 1e-9  # the runner is told to wake when the next one is due
    assert link.fault_counts()["in_up"] == 501


def test_wall_clock_bursts_last_burst_s_of_the_autopilots_time() -> None:
    """Ten datagrams per period: a per-datagram chain would make bursts ten times too short."""
    link = FaultyLink(LinkFaults(loss=0.3, burst_s=2.0, period_s=0.5), lockstep=False, speedup=1.0, seed=5)
    link.from_autopilot(burst(0)[1], 0.0)
    link.from_controller(setpoint(0, 1.0), 0.0)
    lost = []
    for k in range(40_000):
        wall = k * 0.05
        got = link.from_controller(heartbeat(), wall)
        lost.append(not got)
    runs: list[int] = []
    n = 0
    for x in lost:
        if x:
            n += 1
        elif n:
            runs.append(n)
            n = 0
    assert sum(lost) / len(lost) == pytest.approx(0.3, abs=0.05)
    assert sum(runs) / len(runs) * 0.05 == pytest.approx(2.0, rel=0.3)  # seconds per burst


def test_a_signed_answer_is_stamped_from_the_time_given_not_read_from_a_clock() -> None:
    def answers(unix_minus_wall_s: float) -> list[bytes]:
        """The frames the relay made itself (signed; the test's controller signs nothing) in a lossy flight."""
        link = FaultyLink(
            LinkFaults(loss=0.5, period_s=0.5),
            seed=4,
            uav=1,
            signing_key=bytes(32),
            unix_minus_wall_s=unix_minus_wall_s,
        )
        out: list[bytes] = []
        for k in range(60):
            t, wall = k * T_MS, 100.0 + k
            got = [o for d in burst(t) for o in link.from_autopilot(d, wall)]
            if any(m.get_type() == "GLOBAL_POSITION_INT" for m in decoded(got, Way.DOWN)):
                got += link.from_controller(setpoint(t, 0.0 if k < 5 else 1.0), wall)
            out += [d for w, d in got if w is Way.UP and is_signed(d)]
        return out

    def stamp(frame: bytes) -> int:  # the signature's 48-bit timestamp: after the link id, 13 bytes from the end
        return int.from_bytes(frame[-12:-6], "little")

    first = answers(1.7e9)
    assert first, "the relay answered no step"
    # The same datagrams at the same given times: the same signed answers, byte for byte (a clock read inside
    # would stamp them differently on every run), stamped at the Unix time of the wall time given.
    assert answers(1.7e9) == first
    assert timestamp_now(1.7e9 + 100.0) <= stamp(first[0]) < timestamp_now(1.7e9 + 160.0)
    assert stamp(answers(1.7e9 + 3600)[0]) - stamp(first[0]) == 3600 * 100_000

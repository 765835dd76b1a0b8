"""Whole controllers on a fake clock and in-memory transports (swarm.node.clock, swarm.node.memory): bring-up on
both dialects, a lost peer and the re-link around it, a lost autopilot and its return. No socket, no process,
no sleep: minutes of flight in seconds."""

from __future__ import annotations

import io
import json
from typing import Any

import pytest
import yaml

from swarm.mission import loader
from swarm.net.faults import LinkFaults
from swarm.node.clock import FakeClock
from swarm.node.controller import Controller, ControllerConfig, Phase
from swarm.node.memory import MemoryAutopilot, PeerBus
from tests.conftest import MISSIONS

BRING_UP = {
    False: ["connecting", "configuring", "wait_armable", "mode", "arming", "takeoff", "climbing", "hover"],
    True: ["connecting", "configuring", "streaming", "arming", "climbing", "hover"],
}


def mission(n: int, duration_s: float) -> loader.Mission:
    """The regular valley with its first n UAVs, borders from the map (the in-memory autopilot has no ring)."""
    data = yaml.safe_load((MISSIONS / "regular.yaml").read_text())
    data["uavs"] = data["uavs"][:n]
    data["duration_s"] = duration_s
    data["sensing"] = {"borders": "map"}
    return loader.from_dict(data)


class Swarm:
    """n controllers, each with its own in-memory autopilot, on one peer bus and one fake clock."""

    def __init__(
        self,
        n: int,
        *,
        px4: bool = False,
        lockstep: bool = False,
        duration_s: float = 20.0,
        peer_faults: LinkFaults | None = None,
    ) -> None:
        self.mission = m = mission(n, duration_s)
        self.clock = FakeClock()
        self.bus = PeerBus()
        self.autopilots: list[MemoryAutopilot] = []
        self.controllers: list[Controller] = []
        self.out: list[io.StringIO] = []
        for i in range(1, n + 1):
            start = m.uavs[i - 1]
            ap = MemoryAutopilot(
                self.clock, m.site, (start.x_m, start.y_m), px4=px4, period_s=m.period_s, lockstep=lockstep, system_id=i
            )
            cfg = ControllerConfig(
                mission=m, uav=i, mavlink_url="memory", peer_bind=("", 0), peers=(), lockstep=lockstep
            )
            events = io.StringIO()
            peers = self.bus.endpoint(i, lockstep=lockstep, faults=peer_faults, seed=i)
            self.controllers.append(Controller(cfg, ap, peers, clock=self.clock, events=events))
            self.controllers[-1].begin(self.clock.now())
            self.autopilots.append(ap)
            self.out.append(events)
        self.paused: set[int] = set()  # controllers whose process is frozen (not ticked)

    def fly(self, until_s: float, dt_s: float = 0.01) -> None:
        """Tick every controller every ``dt_s`` of the fake clock, until ``until_s`` or all are done."""
        while self.clock.now() < until_s and any(c.phase is not Phase.DONE for c in self.controllers):
            for c, ap in zip(self.controllers, self.autopilots, strict=True):
                if c.cfg.uav in self.paused:
                    ap.advance(self.clock.now())  # the vehicle flies on without its controller
                elif c.phase is not Phase.DONE:
                    c.tick(self.clock.now())
            self.clock.advance(dt_s)

    def fly_until(self, done: Any, limit_s: float = 300.0, dt_s: float = 0.01) -> None:
        while not done() and self.clock.now() < limit_s:
            self.fly(self.clock.now() + dt_s, dt_s)
        assert done(), f"not reached by {limit_s} s of the fake clock"

    def events(self, uav: int) -> list[dict[str, Any]]:
        return [json.loads(line) for line in self.out[uav - 1].getvalue().splitlines()]

    def named(self, uav: int, name: str) -> list[dict[str, Any]]:
        return [e for e in self.events(uav) if e["event"] == name]


@pytest.mark.parametrize("lockstep", [True, False], ids=["lockstep", "wall"])
@pytest.mark.parametrize("px4", [False, True], ids=["ardupilot", "px4"])
def test_a_swarm_brings_up_agrees_on_the_start_and_flies_the_mission(px4: bool, lockstep: bool) -> None:
    s = Swarm(3, px4=px4, lockstep=lockstep)
    s.fly(300.0)
    starts = set()
    for i, (c, ap) in enumerate(zip(s.controllers, s.autopilots, strict=True), start=1):
        assert c.phase is Phase.DONE
        phases = [e["phase"] for e in s.named(i, "phase")]
        assert phases == [*BRING_UP[px4], "flying", "done"]
        assert s.named(i, "connected") == [
            {"event": "connected", "uav": i, "system_id": i, "autopilot": "px4" if px4 else "ardupilot"}
        ]
        (done,) = s.named(i, "done")
        assert done["flown"] == s.mission.steps
        (agreed,) = s.named(i, "law_start_agreed")
        starts.add(agreed["step"])
        # ArduPilot takes off on NAV_TAKEOFF, PX4 climbs on setpoints: neither gets the other's commands.
        assert ("takeoff" in ap.sent) is not px4
        assert ap.alt_m == pytest.approx(s.mission.site.altitude_m, abs=0.5)
        x, _ = c.fix()
        assert x > s.mission.uavs[i - 1].x_m + 10.0  # it swept forward
    assert len(starts) == 1  # every UAV starts the law at the same step


def test_a_lost_peer_is_relinked_around_and_taken_back_when_heard_again() -> None:
    s = Swarm(4, duration_s=60.0)
    two = s.controllers[1]
    s.fly_until(lambda: all(c.phase is Phase.FLYING for c in s.controllers))
    assert two.links == (1, 3)
    lost_at_s = s.clock.now()
    s.bus.cut.add(3)  # UAV 3's network goes down; its controller flies on
    s.fly_until(lambda: two.links == (1, 4))
    # Silent for vanished_after_s (max(10 T, 2.5 peer_max_age)) before the chain closes over it, not sooner.
    assert s.clock.now() - lost_at_s == pytest.approx(two.vanished_after_s, abs=2 * s.mission.period_s)
    assert s.named(2, "relinked") == [{"event": "relinked", "uav": 2, "prev": 1, "next": 4}]
    assert s.named(4, "relinked") == []  # UAV 4 is an extreme: it has no chain
    s.bus.cut.discard(3)
    s.fly_until(lambda: two.links == (1, 3))
    assert s.named(2, "relinked")[-1] == {"event": "relinked", "uav": 2, "prev": 1, "next": 3}
    s.fly(300.0)
    assert all(c.phase is Phase.DONE for c in s.controllers)


def test_a_frozen_peer_process_vanishes_the_same_way_and_comes_back() -> None:
    s = Swarm(4, duration_s=60.0)
    three = s.controllers[2]
    s.fly_until(lambda: all(c.phase is Phase.FLYING for c in s.controllers))
    s.paused.add(2)  # UAV 2's controller stops (a hung process): its vehicle flies its last setpoint, then brakes
    s.fly_until(lambda: three.links == (1, 4))
    assert s.autopilots[1].vel_ned_m_s == (0.0, 0.0, 0.0)  # its setpoint timed out: it hovers
    s.paused.discard(2)
    s.fly_until(lambda: three.links == (2, 4))


def test_a_lost_autopilot_is_not_steered_and_is_flown_again_when_back() -> None:
    s = Swarm(3, duration_s=60.0)
    one, ap = s.controllers[0], s.autopilots[0]
    s.fly_until(lambda: all(c.phase is Phase.FLYING for c in s.controllers))
    ap.online = False
    lost_at_s = s.clock.now()
    s.fly_until(lambda: one.lost)
    assert s.clock.now() - lost_at_s <= 3.0 + 1.0 + 0.05  # AUTOPILOT_LOST_S after the last heartbeat
    (lost,) = s.named(1, "autopilot_lost")
    assert lost["after_s"] > 3.0
    sent = len(ap.sent)
    s.fly(s.clock.now() + 5.0)
    assert len(ap.sent) == sent  # nothing got through (nor was meant to)
    # On the wall clock the last report comes due again every 1.5 T: each such step is skipped, not answered.
    assert one.table.counts["skipped_autopilot_lost"] >= 5.0 / (1.5 * s.mission.period_s) - 1
    ap.online = True
    s.fly_until(lambda: not one.lost)
    assert len(s.named(1, "autopilot_back")) == 1
    flown = one.steps_flown
    s.fly(s.clock.now() + 2.0)
    assert one.steps_flown > flown and ap.sent[-1] == "velocity"  # steered again
    s.fly(300.0)
    assert one.phase is Phase.DONE


def test_one_controller_runs_its_own_loop_on_the_fake_clock() -> None:
    """run(): the loop that waits on the clock, a start step given (its peers are never heard)."""
    m = mission(3, 10.0)
    clock = FakeClock()
    ap = MemoryAutopilot(clock, m.site, (m.uavs[0].x_m, m.uavs[0].y_m), period_s=m.period_s)
    cfg = ControllerConfig(
        mission=m, uav=1, mavlink_url="memory", peer_bind=("", 0), peers=(), start_step=40, peer_max_age_s=1.0
    )
    events = io.StringIO()
    ctl = Controller(cfg, ap, PeerBus().endpoint(1), clock=clock, events=events)
    assert ctl.run() == 0
    assert ctl.phase is Phase.DONE and ctl.steps_flown == m.steps
    assert ctl.law_step0 is not None and ctl.law_step0 >= 40
    names = [json.loads(line)["event"] for line in events.getvalue().splitlines()]
    assert names[-2:] == ["done", "phase"] and "law_start" in names


def test_a_lockstep_swarm_on_the_fake_clock_flies_the_same_twice() -> None:
    """Lockstep decides by steps, never by timing: two flights on in-memory transports are the same flight."""
    flights = []
    for _ in range(2):
        s = Swarm(3, lockstep=True)
        s.fly(300.0)
        flights.append([(ap.step, ap.north_m, ap.east_m, s.events(ap.system_id)) for ap in s.autopilots])
    assert flights[0] == flights[1]


def test_a_pilot_taking_the_vehicle_over_is_never_commanded_again_and_still_shares_its_state() -> None:
    s = Swarm(3, duration_s=30.0)
    one, ap = s.controllers[0], s.autopilots[0]
    s.fly_until(lambda: all(c.phase is Phase.FLYING for c in s.controllers))
    ap.custom_mode = 5  # LOITER from the pilot's transmitter
    s.fly_until(lambda: one.phase is Phase.RELEASED)
    (taken,) = s.named(1, "pilot_takeover")
    assert taken["mode"] == "LOITER"
    sent = len(ap.sent)
    s.fly(s.clock.now() + 3.0)
    assert "velocity" not in ap.sent[sent:]  # watched, never commanded
    assert s.controllers[2].released(1)  # its peers know it does not cooperate
    s.fly(300.0)
    assert one.phase is Phase.DONE  # its flight ends with the mission's


def test_a_peer_link_that_delays_every_state_leaves_the_neighbours_in_the_view() -> None:
    """1.2 s on every peer datagram: each neighbour's state is three steps old when it is used, older than the
    peer table's 1 s, yet the peer answers every step. Its age beyond the link's lag (swarm.node.lag) is what
    makes it stale or a missed step, so the middle UAV keeps both neighbours in its view all flight."""
    s = Swarm(3, lockstep=True, duration_s=20.0, peer_faults=LinkFaults(delay_s=1.2))
    s.fly(300.0)
    assert all(c.phase is Phase.DONE for c in s.controllers)
    (done,) = s.named(2, "done")
    ages = done["timing"]["peer_age_s"]
    # Both neighbours at nearly every step once their first delayed states are in.
    assert ages["count"] >= 2 * (done["flown"] - 6)
    assert ages["mean"] >= 1.2 and ages["max"] <= 1.5 + 1e-9  # (the bring-up's states came undelayed)
    assert done["counts"].get("peer_missed_step", 0) == 0

"""The pilot always wins (swarm.mavlink.takeover), the peers' stamp window (swarm.net.peers.stamp_verdict) and the
stub's RC stand-in (autopilot_stub.rc, Vehicle.rc_switch): pure code, no sockets."""

from __future__ import annotations

import pytest

from autopilot_stub import rc
from autopilot_stub.vehicle import ARDUPILOT, PX4, CopterMode, Vehicle
from swarm.core.frames import Site
from swarm.mavlink import takeover
from swarm.mavlink.takeover import Custody, Reason, watch
from swarm.net.peers import STAMP_FUTURE, STAMP_PAST, STAMP_UNJUDGED, stamp_verdict

GUIDED = 4
LOITER = 5
LAND = 9
PX4_OFFBOARD = 6 << 16
PX4_AUTO_LAND = (4 << 16) | (6 << 24)


def held() -> Custody:
    return watch(Custody(), custom_mode=GUIDED, armed=True, airborne=True, px4=False)


def test_the_bring_up_is_not_a_takeover() -> None:
    c = Custody()
    # STABILIZE on the ground, GUIDED disarmed, armed on the ground, climbing: the controller's own doing.
    for mode, armed, airborne in ((0, False, False), (GUIDED, False, False), (GUIDED, True, False), (0, True, True)):
        c = watch(c, custom_mode=mode, armed=armed, airborne=airborne, px4=False)
        assert c == Custody()
    c = watch(c, custom_mode=GUIDED, armed=True, airborne=True, px4=False)
    assert c.held and c.commanding


def test_leaving_guided_or_being_disarmed_loses_the_vehicle_for_good() -> None:
    lost = watch(held(), custom_mode=LOITER, armed=True, airborne=True, px4=False)
    assert lost == Custody(held=True, lost=Reason.PILOT_TAKEOVER, mode="LOITER") and not lost.commanding
    # Back in GUIDED (a pilot flipping the switch back): still lost, the controller does not take it again.
    assert watch(lost, custom_mode=GUIDED, armed=True, airborne=True, px4=False) is lost
    disarmed = watch(held(), custom_mode=GUIDED, armed=False, airborne=False, px4=False)
    assert disarmed.lost is Reason.DISARMED and disarmed.mode == "GUIDED"
    # Still GUIDED, armed, lower for a moment (a gust, a climb): nothing lost.
    assert watch(held(), custom_mode=GUIDED, armed=True, airborne=False, px4=False) == held()


def test_px4_offboard_and_its_auto_modes() -> None:
    c = watch(Custody(), custom_mode=PX4_OFFBOARD, armed=True, airborne=True, px4=True)
    assert c.held
    lost = watch(c, custom_mode=PX4_AUTO_LAND, armed=True, airborne=True, px4=True)
    assert lost.lost is Reason.PILOT_TAKEOVER and lost.mode == "AUTO.LAND"
    assert takeover.is_guided(PX4_OFFBOARD, px4=True) and not takeover.is_guided(GUIDED, px4=True)
    assert takeover.mode_name(16, px4=False) == "POSHOLD" and takeover.mode_name(99, px4=False) == "99"


def test_stamps_outside_the_window_around_the_receivers_clock_are_refused() -> None:
    assert stamp_verdict(100.0, 100.0) is None
    assert stamp_verdict(109.0, 100.0) is None and stamp_verdict(91.0, 100.0) is None
    assert stamp_verdict(1e9, 100.0) == STAMP_FUTURE
    assert stamp_verdict(0.0, 100.0) == STAMP_PAST
    assert stamp_verdict(100.0, None) == STAMP_UNJUDGED
    assert stamp_verdict(3.0, 1.0, window_s=1.0) == STAMP_FUTURE


def test_rc_switch_parses_and_refuses_with_a_reason() -> None:
    assert rc.parse("3@20:loiter") == rc.RcSwitch(3, 20.0, "LOITER")
    assert rc.parse("1@0.5:AUTO.LAND") == rc.RcSwitch(1, 0.5, "AUTO.LAND")
    for bad in ("3@20", "0@1:LAND", "x@1:LAND", "2@-1:LAND", "2@nan:LAND", "2:LAND"):
        with pytest.raises(ValueError, match="expected I@T:MODE"):
            rc.parse(bad)
    assert ARDUPILOT.mode_named("POSHOLD") is CopterMode.POSHOLD
    assert PX4.mode_named("AUTO.LOITER") is CopterMode.LOITER and PX4.mode_named("POSHOLD") is None


def flying_vehicle() -> Vehicle:
    v = Vehicle(index=0, site=Site(), launch_x_m=0.0, launch_y_m=0.0, launch_heading_rad=0.0, beams=0)
    v.mode, v.armed = CopterMode.GUIDED, True
    v.landed_state = 3  # MAV_LANDED_STATE_IN_AIR
    return v


def test_the_rc_stand_in_switches_modes_and_kills_the_motors() -> None:
    now_us = 60_000_000  # long after the EKF is ready
    v = flying_vehicle()
    assert v.rc_switch("LOITER", now_us) == 0 and v.mode is CopterMode.LOITER and v.armed
    assert v.rc_switch("LAND", now_us) == 0 and v.mode is CopterMode.LAND and v.landed_state == 4  # LANDING
    assert v.rc_switch("ACRO", now_us) == 3 and v.mode is CopterMode.LAND  # UNSUPPORTED: not a mode it has
    v = flying_vehicle()
    assert v.rc_switch("DISARM", now_us) == 0 and not v.armed and v.landed_state == 1  # on the ground, where it was
    assert [e["event"] for e in v.events][-2:] == ["rc_switch", "disarm"]
    assert v.counters["rc_switches"] == 1

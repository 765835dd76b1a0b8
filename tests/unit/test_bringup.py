"""Bring-up as a state machine (swarm.node.bringup), walked with telemetry written by hand."""

from __future__ import annotations

import math

import pytest

from swarm.mavlink.link import COPTER_MODES, PX4_MAIN_MODE_OFFBOARD, WANTED, WANTED_EACH_SECOND, Telemetry, mavlink
from swarm.node import bringup
from swarm.node.bringup import Arm, BringUp, BringUpConfig, Phase, RequestInterval, SetMode, Takeoff

CFG = BringUpConfig(period_s=0.5, altitude_m=10.0, lockstep=False, setpoint_timeout="keep", auto_setpoint_timeout_s=2.0)


def step(state: BringUp, tel: Telemetry, now_s: float, cfg: BringUpConfig = CFG) -> tuple[BringUp, list[object]]:
    """next_phase, with the phase's start and the retry timer reset on a change as the controller does."""
    new, actions = bringup.next_phase(state, tel, now_s, cfg)
    if new.phase is not state.phase:
        new = BringUp(new.phase, now_s, now_s, new.timeout_was_s, new.timeout_settled)
    return new, list(actions)


def configured(autopilot: int, timeout_param: str, value_s: float) -> Telemetry:
    tel = Telemetry(system_id=1, autopilot=autopilot, heartbeat_s=0.0, position_time_ms=0)
    tel.acks[mavlink.MAV_CMD_SET_MESSAGE_INTERVAL] = mavlink.MAV_RESULT_ACCEPTED
    tel.params[timeout_param] = value_s
    return tel


def test_the_dialect_comes_from_the_heartbeats_autopilot_field() -> None:
    assert isinstance(bringup.dialect_for(mavlink.MAV_AUTOPILOT_PX4), bringup.PX4)
    assert isinstance(bringup.dialect_for(mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA), bringup.ArduPilot)
    assert isinstance(bringup.dialect_for(None), bringup.ArduPilot)  # before any HEARTBEAT
    assert isinstance(bringup.dialect_for(mavlink.MAV_AUTOPILOT_GENERIC), bringup.ArduPilot)
    ardupilot, px4 = bringup.ArduPilot(), bringup.PX4()
    assert (ardupilot.setpoint_timeout_param, ardupilot.setpoint_timeout_default_s) == ("GUID_TIMEOUT", 3.0)
    assert (px4.setpoint_timeout_param, px4.setpoint_timeout_default_s) == ("COM_OF_LOSS_T", 1.0)
    # ArduPilot climbs on its own after NAV_TAKEOFF; PX4 needs setpoints while it arms and climbs.
    assert Phase.CLIMBING not in ardupilot.setpoints_in and Phase.CLIMBING in px4.setpoints_in
    assert Phase.ARMING in px4.setpoints_in and Phase.HOVER in ardupilot.setpoints_in


def test_nothing_happens_before_a_heartbeat_then_connected_and_configuring() -> None:
    tel = Telemetry()
    state = BringUp(Phase.CONNECTING, 0.0, 0.0)
    state, actions = step(state, tel, 0.5)
    assert state.phase is Phase.CONNECTING and actions == []
    tel.heartbeat_s, tel.autopilot, tel.system_id = 0.6, mavlink.MAV_AUTOPILOT_PX4, 7
    state, actions = step(state, tel, 0.7)
    assert state.phase is Phase.CONFIGURING
    assert actions == [bringup.Emit("connected", {"system_id": 7, "autopilot": "px4"})]


def test_configuring_asks_for_the_messages_and_reads_the_setpoint_timeout_retrying_each_second() -> None:
    tel = Telemetry(system_id=1, autopilot=mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, heartbeat_s=0.0)
    state = BringUp(Phase.CONFIGURING, 0.0, 0.0)
    state, actions = step(state, tel, 0.0)
    asked = [a for a in actions if isinstance(a, RequestInterval)]
    assert [a.message_id for a in asked] == [*WANTED, *WANTED_EACH_SECOND]
    assert bringup.ReadParam("GUID_TIMEOUT") in actions
    assert step(state, tel, 0.5)[1] == []  # nothing again before RETRY_S
    assert bringup.ReadParam("GUID_TIMEOUT") in step(state, tel, 1.0)[1]
    # Answered: the timeout is kept (the mission says keep), and bring-up goes on once a position is in.
    tel.acks[mavlink.MAV_CMD_SET_MESSAGE_INTERVAL] = mavlink.MAV_RESULT_ACCEPTED
    tel.params["GUID_TIMEOUT"] = 3.0
    state, actions = step(state, tel, 1.2)
    assert state.timeout_settled and state.timeout_was_s == 3.0 and state.phase is Phase.CONFIGURING
    assert bringup.Emit("setpoint_timeout", {"param": "GUID_TIMEOUT", "was_s": 3.0, "now_s": 3.0, "settled": True}) in (
        actions
    )
    tel.position_time_ms = 1000
    state, _ = step(state, tel, 1.3)
    assert state.phase is Phase.WAIT_ARMABLE


def test_a_setpoint_timeout_to_set_is_set_and_an_autopilot_that_never_answers_is_given_up_on() -> None:
    cfg = BringUpConfig(
        period_s=0.5, altitude_m=10.0, lockstep=False, setpoint_timeout=1.5, auto_setpoint_timeout_s=2.0
    )
    tel = configured(mavlink.MAV_AUTOPILOT_PX4, "COM_OF_LOSS_T", 1.0)
    state, actions = step(BringUp(Phase.CONFIGURING, 0.0, 0.0), tel, 0.0, cfg)
    assert bringup.SetParam("COM_OF_LOSS_T", 1.5) in actions and state.timeout_was_s == 1.0
    del tel.params["COM_OF_LOSS_T"]  # the PARAM_SET went out: its answer has not come yet
    for now_s in (1.0, 5.0, 9.0):
        state, actions = step(state, tel, now_s, cfg)
        assert not state.timeout_settled
    state, actions = step(state, tel, bringup.PARAM_WAIT_S + 0.1, cfg)
    assert state.timeout_settled and bringup.Count("setpoint_timeout_unsettled") in actions
    assert state.phase is Phase.STREAMING  # PX4: setpoints stream before OFFBOARD


def test_ardupilot_waits_until_armable_then_guided_arm_takeoff_climb_hover() -> None:
    tel = configured(mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, "GUID_TIMEOUT", 3.0)
    state, _ = step(BringUp(Phase.CONFIGURING, 0.0, 0.0), tel, 0.0)
    assert state.phase is Phase.WAIT_ARMABLE
    state, actions = step(state, tel, 0.1)
    assert state.phase is Phase.WAIT_ARMABLE and actions == []
    tel.armable = True
    state, _ = step(state, tel, 0.2)
    assert state.phase is Phase.MODE
    state, actions = step(state, tel, 0.3)
    assert actions == [SetMode(COPTER_MODES["GUIDED"])]
    assert step(state, tel, 0.4)[1] == []  # the retry is a second away
    tel.custom_mode = COPTER_MODES["GUIDED"]
    state, _ = step(state, tel, 0.5)
    assert state.phase is Phase.ARMING
    state, actions = step(state, tel, 0.6)
    assert actions == [Arm()]
    state, actions = step(state, tel, 1.7)
    assert actions == [Arm()]  # refused or lost: asked again each second
    tel.base_mode = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    state, _ = step(state, tel, 1.8)
    assert state.phase is Phase.TAKEOFF
    tel.relative_alt_m = 0.0
    state, actions = step(state, tel, 1.9)
    assert actions == [Takeoff(10.0)]
    tel.acks[mavlink.MAV_CMD_NAV_TAKEOFF] = mavlink.MAV_RESULT_ACCEPTED
    state, _ = step(state, tel, 2.0)
    assert state.phase is Phase.CLIMBING
    tel.relative_alt_m = 8.9
    state, actions = step(state, tel, 5.0)
    assert state.phase is Phase.CLIMBING and actions == []  # nothing is sent while it climbs
    tel.relative_alt_m = 9.1
    state, _ = step(state, tel, 6.0)
    assert state.phase is Phase.HOVER


@pytest.mark.parametrize("lockstep", [False, True])
def test_px4_streams_for_a_while_then_offboard_arm_and_climbs(lockstep: bool) -> None:
    cfg = BringUpConfig(
        period_s=0.5, altitude_m=10.0, lockstep=lockstep, setpoint_timeout="keep", auto_setpoint_timeout_s=2
    )
    tel = configured(mavlink.MAV_AUTOPILOT_PX4, "COM_OF_LOSS_T", 1.0)
    state, _ = step(BringUp(Phase.CONFIGURING, 0.0, 0.0), tel, 0.0, cfg)
    assert state.phase is Phase.STREAMING
    position = mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
    state, actions = step(state, tel, 0.1, cfg)
    # In lockstep a setpoint answers a position report: ask for them at 10 Hz while streaming.
    assert actions == ([RequestInterval(position, 0.1)] if lockstep else [])
    state, actions = step(state, tel, 1.0, cfg)
    assert SetMode(PX4_MAIN_MODE_OFFBOARD) not in actions  # PX4 would refuse it this early
    state, actions = step(state, tel, 1.3, cfg)
    assert SetMode(PX4_MAIN_MODE_OFFBOARD) in actions
    tel.custom_mode = PX4_MAIN_MODE_OFFBOARD << 16
    state, actions = step(state, tel, 1.4, cfg)
    assert state.phase is Phase.ARMING
    assert actions == ([RequestInterval(position, 0.5)] if lockstep else [])  # one report a step again
    state, actions = step(state, tel, 1.5, cfg)
    assert actions == [Arm()]
    tel.base_mode = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    state, _ = step(state, tel, 1.6, cfg)
    assert state.phase is Phase.CLIMBING  # on our setpoints: no takeoff command
    tel.relative_alt_m = 9.5
    state, _ = step(state, tel, 4.0, cfg)
    assert state.phase is Phase.HOVER


def test_the_flight_phases_are_no_business_of_bring_up() -> None:
    tel = configured(mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, "GUID_TIMEOUT", 3.0)
    tel.relative_alt_m = math.nan
    for phase in (Phase.HOVER, Phase.FLYING, Phase.RELEASED, Phase.DONE):
        state, actions = bringup.next_phase(BringUp(phase, 0.0, 0.0), tel, 2.0, CFG)
        assert state.phase is phase and actions == [] and state.retry_s == 2.0 + bringup.RETRY_S

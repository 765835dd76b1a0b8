"""Bring-up as a state machine: from the first HEARTBEAT to a vehicle hovering at the mission altitude.

:func:`next_phase` takes the bring-up's state, the autopilot's telemetry and the time, and gives the next
state and what to send (:data:`Action`); it sends nothing and reads no clock, so a test walks it through
every phase with telemetry it writes by hand. The controller carries the actions out, in order.

ArduPilot and PX4 want a vehicle brought up differently; each :class:`Dialect` says how, and
:func:`dialect_for` picks it from the HEARTBEAT's autopilot field (as skybrush-server picks its autopilot
classes), so nothing above asks "is it PX4?":

- ArduPilot: wait until SYS_STATUS says the prearm checks pass, GUIDED, arm (retried every second until
  armed), NAV_TAKEOFF to the mission altitude; no setpoint while it climbs (one would end its takeoff);
- PX4: stream hold setpoints at 10 Hz for 1.2 s (it refuses OFFBOARD before), OFFBOARD, arm, climb on
  velocity setpoints (it needs them while it arms too, or OFFBOARD is lost).
"""

from __future__ import annotations

import dataclasses
import enum
from dataclasses import dataclass
from typing import ClassVar, Literal

from swarm.core import safety
from swarm.mavlink.link import COPTER_MODES, PX4_MAIN_MODE_OFFBOARD, WANTED, WANTED_EACH_SECOND, Telemetry, mavlink

RETRY_S = 1.0  # a command not yet answered is sent again this often
PARAM_WAIT_S = 10.0  # bring-up goes on without the setpoint timeout read or set after this long (counted)
# PX4 takes OFFBOARD only after setpoints at more than 2 Hz for over 1 s: stream them at 10 Hz of the
# autopilot's time. In lockstep a setpoint answers a position report, so ask for those that often.
PX4_STREAM_PERIOD_S = 0.1
PX4_STREAM_BEFORE_OFFBOARD_S = 1.2
AIRBORNE_SHARE = 0.9  # of the mission altitude: high enough to hover and fly


class Phase(enum.StrEnum):
    CONNECTING = "connecting"
    CONFIGURING = "configuring"
    WAIT_ARMABLE = "wait_armable"
    MODE = "mode"
    STREAMING = "streaming"  # PX4: setpoints before OFFBOARD
    ARMING = "arming"
    TAKEOFF = "takeoff"
    CLIMBING = "climbing"
    HOVER = "hover"
    FLYING = "flying"
    RELEASED = "released"  # someone else took the vehicle (swarm.mavlink.takeover): watched and shared, never commanded
    DONE = "done"


# -- what bring-up sends -------------------------------------------------------------------------------


@dataclass(frozen=True)
class RequestInterval:
    message_id: int
    interval_s: float


@dataclass(frozen=True)
class SetMode:
    custom_mode: int


@dataclass(frozen=True)
class Arm:
    pass


@dataclass(frozen=True)
class Takeoff:
    altitude_m: float


@dataclass(frozen=True)
class ReadParam:
    name: str


@dataclass(frozen=True)
class SetParam:
    name: str
    value: float


@dataclass(frozen=True)
class Emit:
    """An event for the controller's event stream."""

    event: str
    data: dict[str, object]


@dataclass(frozen=True)
class Count:
    """One more of a counter of the "done" event."""

    name: str


Action = RequestInterval | SetMode | Arm | Takeoff | ReadParam | SetParam | Emit | Count


# -- the dialects ----------------------------------------------------------------------------------


class Dialect:
    """How one autopilot family is brought up and what it does with setpoints."""

    name: ClassVar[str]
    px4: ClassVar[bool]  # swarm.mavlink.takeover reads the flight mode by it
    # The parameter that says how long it flies the last velocity setpoint before it brakes, and its default
    # (../shared/MAVLINK.md): planned for when the autopilot does not say its own.
    setpoint_timeout_param: ClassVar[str]
    setpoint_timeout_default_s: ClassVar[float]
    after_configuring: ClassVar[Phase]
    after_arming: ClassVar[Phase]
    # The phases in which the controller sends setpoints (and so ticks on the wall clock).
    setpoints_in: ClassVar[frozenset[Phase]]

    def advance(self, state: BringUp, tel: Telemetry, now_s: float, retry: bool, cfg: BringUpConfig) -> Step:
        """The dialect's own phases; the others stay as they are."""
        return state.phase, []


_HOLDING = frozenset({Phase.STREAMING, Phase.HOVER, Phase.FLYING, Phase.RELEASED})


class ArduPilot(Dialect):
    name = "ardupilot"
    px4 = False
    setpoint_timeout_param = "GUID_TIMEOUT"
    setpoint_timeout_default_s = 3.0
    after_configuring = Phase.WAIT_ARMABLE
    after_arming = Phase.TAKEOFF
    # It climbs on its own after NAV_TAKEOFF: a velocity setpoint would cut the takeoff short.
    setpoints_in = _HOLDING

    def advance(self, state: BringUp, tel: Telemetry, now_s: float, retry: bool, cfg: BringUpConfig) -> Step:
        phase = state.phase
        if phase is Phase.WAIT_ARMABLE:
            return (Phase.MODE if tel.armable else phase), []
        if phase is Phase.MODE:
            if tel.custom_mode == COPTER_MODES["GUIDED"]:
                return Phase.ARMING, []
            return phase, [SetMode(COPTER_MODES["GUIDED"])] if retry else []
        if phase is Phase.TAKEOFF:
            if tel.relative_alt_m > 0.2 or tel.acks.get(mavlink.MAV_CMD_NAV_TAKEOFF) == mavlink.MAV_RESULT_ACCEPTED:
                return Phase.CLIMBING, []
            return phase, [Takeoff(cfg.altitude_m)] if retry else []
        return phase, []


class PX4(Dialect):
    name = "px4"
    px4 = True
    setpoint_timeout_param = "COM_OF_LOSS_T"
    setpoint_timeout_default_s = 1.0
    after_configuring = Phase.STREAMING
    after_arming = Phase.CLIMBING
    # It climbs on our setpoints, and needs them while it arms too (or OFFBOARD is lost).
    setpoints_in = _HOLDING | {Phase.ARMING, Phase.CLIMBING}

    def advance(self, state: BringUp, tel: Telemetry, now_s: float, retry: bool, cfg: BringUpConfig) -> Step:
        if state.phase is not Phase.STREAMING:
            return state.phase, []
        # PX4 refuses OFFBOARD until setpoints have streamed for a while; the controller streams them.
        position = mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
        actions: list[Action] = []
        if retry and cfg.lockstep:
            actions.append(RequestInterval(position, min(cfg.period_s, PX4_STREAM_PERIOD_S)))
        if now_s - state.since_s > PX4_STREAM_BEFORE_OFFBOARD_S:
            if (tel.custom_mode >> 16) & 0xFF == PX4_MAIN_MODE_OFFBOARD:
                if cfg.lockstep:
                    actions.append(RequestInterval(position, cfg.period_s))  # one report a step again
                return Phase.ARMING, actions
            if retry:
                actions.append(SetMode(PX4_MAIN_MODE_OFFBOARD))
        return Phase.STREAMING, actions


_DIALECTS: dict[int, Dialect] = {int(mavlink.MAV_AUTOPILOT_PX4): PX4()}
_DEFAULT = ArduPilot()  # ArduPilot, the stub, and whatever else speaks ArduPilot's GUIDED


def dialect_for(autopilot: int | None) -> Dialect:
    """The dialect of the HEARTBEAT's autopilot field (MAV_AUTOPILOT); ArduPilot's for any other."""
    return _DEFAULT if autopilot is None else _DIALECTS.get(int(autopilot), _DEFAULT)


# -- the machine -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class BringUpConfig:
    """What bring-up needs of the mission."""

    period_s: float
    altitude_m: float
    lockstep: bool
    setpoint_timeout: float | Literal["auto", "keep"]  # the mission's safety.setpoint_timeout
    auto_setpoint_timeout_s: float  # what "auto" means for this mission (swarm.core.safety)


@dataclass(frozen=True)
class BringUp:
    """Where bring-up is: the phase, since when, when to send again what was not answered, and what became of
    the autopilot's setpoint timeout (its value before we set it, to put back after; whether it is settled)."""

    phase: Phase
    since_s: float
    retry_s: float
    timeout_was_s: float | None = None
    timeout_settled: bool = False


Step = tuple[Phase, list[Action]]


def airborne(tel: Telemetry, altitude_m: float) -> bool:
    """Armed and near enough the mission altitude to hover and fly."""
    return tel.armed and tel.relative_alt_m >= AIRBORNE_SHARE * altitude_m


def next_phase(state: BringUp, tel: Telemetry, now_s: float, cfg: BringUpConfig) -> tuple[BringUp, list[Action]]:
    """One look at the telemetry: the next state and what to send. The phase's start and the retry timer of
    the state returned are the caller's to reset when the phase changed (every phase change does that, those
    of the flight too)."""
    retry = now_s >= state.retry_s
    if retry:
        state = dataclasses.replace(state, retry_s=now_s + RETRY_S)
    phase = state.phase
    dialect = dialect_for(tel.autopilot)
    actions: list[Action] = []
    if phase is Phase.CONNECTING:
        if tel.heartbeat_s is not None:
            actions.append(Emit("connected", {"system_id": tel.system_id, "autopilot": dialect.name}))
            phase = Phase.CONFIGURING
    elif phase is Phase.CONFIGURING:
        if retry:
            actions += [RequestInterval(msg_id, cfg.period_s) for msg_id in WANTED]
            actions += [RequestInterval(msg_id, 1.0) for msg_id in WANTED_EACH_SECOND]
        state, more = _setpoint_timeout(state, tel, now_s, retry, cfg, dialect)
        actions += more
        if (
            state.timeout_settled
            and tel.acks.get(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL) is not None
            and tel.position_time_ms is not None
        ):
            phase = dialect.after_configuring
    elif phase is Phase.ARMING:
        if tel.armed:
            phase = dialect.after_arming
        elif retry:
            actions.append(Arm())
    elif phase is Phase.CLIMBING:
        if airborne(tel, cfg.altitude_m):
            phase = Phase.HOVER
    else:
        phase, more = dialect.advance(state, tel, now_s, retry, cfg)
        actions += more
    return dataclasses.replace(state, phase=phase), actions


def _setpoint_timeout(
    state: BringUp, tel: Telemetry, now_s: float, retry: bool, cfg: BringUpConfig, dialect: Dialect
) -> tuple[BringUp, list[Action]]:
    """Read the autopilot's setpoint timeout and set it as the mission asks (swarm.core.safety's
    setpoint_timeout_target_s); settled once done, or once PARAM_WAIT_S have gone by without (an autopilot
    that does not answer, or refuses the value: the value planned for is then what it said, or its default)."""
    if state.timeout_settled:
        return state, []
    name = dialect.setpoint_timeout_param
    current = tel.params.get(name)
    target = (
        None
        if current is None
        else safety.setpoint_timeout_target_s(cfg.setpoint_timeout, current, cfg.auto_setpoint_timeout_s)
    )
    was = state.timeout_was_s
    if current is not None and target is None:
        was = current if was is None else was
        event = Emit("setpoint_timeout", {"param": name, "was_s": was, "now_s": current, "settled": True})
        return dataclasses.replace(state, timeout_was_s=was, timeout_settled=True), [event]
    if now_s - state.since_s > PARAM_WAIT_S:
        event = Emit("setpoint_timeout", {"param": name, "was_s": was, "now_s": current, "settled": False})
        return dataclasses.replace(state, timeout_settled=True), [Count("setpoint_timeout_unsettled"), event]
    if not retry:
        return state, []
    if target is None:
        return state, [ReadParam(name)]
    return dataclasses.replace(state, timeout_was_s=current if was is None else was), [SetParam(name, target)]

"""One vehicle's autopilot, as ArduPilot Copter answers: modes, arming, commands, setpoints, parameters,
telemetry streams. A synchronous state machine with the simulated time passed in (integer microseconds
since boot); no sockets, no clock. The world feeds it decoded messages (``handle``), asks it what to fly
(``setpoint``) and tells it what it flew (``flown``); it answers through ``outbox`` (messages for one
link, or for every link), ``requests`` (messages a link asked for that need the world's state) and
``events`` (for the ground-truth events log).

Behaviour (ArduPilot Copter's, unless said otherwise):

- HEARTBEAT: MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_ARDUPILOTMEGA, custom mode STABILIZE 0, GUIDED 4, LOITER 5,
  RTL 6, LAND 9, POSHOLD 16, BRAKE 17; base mode CUSTOM_MODE_ENABLED | STABILIZE_ENABLED | MANUAL_INPUT_ENABLED,
  | GUIDED_ENABLED in GUIDED/LOITER/RTL/BRAKE, | SAFETY_ARMED when armed. Boots in STABILIZE.
- "Ready" (the EKF has converged) STUB_READY_S simulated seconds after boot: SYS_STATUS's prearm-check
  bit turns healthy; arming before that is refused (MAV_RESULT_FAILED and a "PreArm:" STATUSTEXT). Arming
  is allowed in STABILIZE, GUIDED and LOITER; disarming in the air only when forced (param2 = 21196), and
  then the vehicle drops to the ground where it is. Armed on the ground for DISARM_DELAY s: disarmed.
- NAV_TAKEOFF (param7 = altitude above home): only in GUIDED, armed, on the ground; climbs at
  WPNAV_SPEED_UP (landed state TAKEOFF, then IN_AIR at the altitude, hovering).
- SET_POSITION_TARGET_LOCAL_NED, frame LOCAL_NED, velocity used and position and acceleration ignored
  (type_mask 2503 = velocity + yaw; 3527 without yaw and 1479 with yaw rate are accepted too; yaw and
  yaw rate are not flown: model (3)'s heading is the velocity's direction): only in GUIDED and in the
  air; ignored (and counted) on the ground. As in ArduPilot, a velocity setpoint during the takeoff
  ends the takeoff: in the climb, the vehicle stays at the altitude it reached (vz then rules); before
  liftoff (altitude still 0, e.g. in the same tick as NAV_TAKEOFF) it stays on the ground, landed, and
  the takeoff is lost (``takeoffs_aborted``). A controller waits for EXTENDED_SYS_STATE landed_state
  IN_AIR. vz is a climb/descent rate. After GUID_TIMEOUT s without a setpoint: brake to a hover.
- GUIDED/LOITER/POSHOLD/BRAKE/STABILIZE in the air hold a hover (no pilot's sticks here: centred sticks hold);
  LAND descends at LAND_SPEED and disarms on touchdown; RTL flies back to the vehicle's own launch point (not to
  HOME_POSITION, which is the site origin shared by the swarm: a swarm's RTL must not converge) at
  RTL_SPEED (or v_max), then lands.
- The pilot's RC transmitter (``rc_switch``, autopilot_stub.rc): a mode switch or the motor kill, from no link.
- COMMAND_LONG and COMMAND_INT: always a COMMAND_ACK. Supported: COMPONENT_ARM_DISARM, DO_SET_MODE,
  NAV_TAKEOFF, NAV_LAND, NAV_RETURN_TO_LAUNCH, SET_MESSAGE_INTERVAL, GET_MESSAGE_INTERVAL,
  REQUEST_MESSAGE, REQUEST_AUTOPILOT_CAPABILITIES, GET_HOME_POSITION; anything else MAV_RESULT_UNSUPPORTED.
  NaN/inf in a parameter a command uses: counted (``nan_params``) and MAV_RESULT_DENIED; NaN in unused
  parameters is fine (MAVSDK sends it).
- SET_MODE (answered with COMMAND_ACK for DO_SET_MODE, as ArduPilot does), PARAM_REQUEST_LIST,
  PARAM_REQUEST_READ, PARAM_SET (answered with PARAM_VALUE), REQUEST_DATA_STREAM, PING, TIMESYNC.
- Messages whose target_system is another vehicle (not 0, not ours) or whose target_component is not
  0 or 1 are ignored and counted (``other_target``).
- SETUP_SIGNING (ArduPilot's GCS_Signing.cpp): refused while armed (a STATUSTEXT, no change; counted
  ``setup_signing_refused``); otherwise the key is in force at once on every link of the vehicle, for
  what it sends and what it takes (``setup_signing``); an all-zero key with a zero timestamp turns signing
  off. No COMMAND_ACK (it is a message, not a command). Once signing is on, only a SETUP_SIGNING signed with
  the current key gets through, as every other frame. The key lasts until the stub stops (ArduPilot keeps
  it in its storage across reboots; the stub has no reboot).

The PX4 personality (``Personality``: a table of what differs, the rest is shared) answers as PX4 does:
MAV_AUTOPILOT_PX4; custom_mode main mode in bits 16-23, sub mode in 24-31 (POSCTL 3, AUTO 4 with LOITER
3 / RTL 5 / LAND 6, OFFBOARD 6), base mode CUSTOM_MODE_ENABLED | SAFETY_ARMED when armed; boots in
POSCTL. DO_SET_MODE param2 main mode, param3 sub mode (NaN fine outside AUTO). OFFBOARD (the GUIDED
behaviour) only while SET_POSITION_TARGET_LOCAL_NED streams at more than 2 Hz (gaps < 0.5 s) for more
than 1 s of simulated time, else MAV_RESULT_DENIED and a STATUSTEXT (while a lockstepped world steps
whole periods, a setpoint every step is the fastest a lockstepped controller can stream: it counts).
Arming as ArduPilot (ready first; POSCTL, OFFBOARD, AUTO.LOITER). In OFFBOARD every setpoint answers the
step (lockstep joins, on the ground too); armed on the ground, vz < 0 takes off (landed state TAKEOFF,
IN_AIR above PX4_LIFTOFF_M), vz >= 0 stays landed; in the air as ArduPilot's GUIDED. No setpoint for
COM_OF_LOSS_T s in OFFBOARD: AUTO.LOITER (hold), out of lockstep. NAV_TAKEOFF (AUTO.TAKEOFF) is not
modelled: UNSUPPORTED.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass
from enum import IntEnum
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot_stub import params as prm
from autopilot_stub.codec import NAN_PARAMS, malformed
from swarm.core import frames
from swarm.core.dynamics import Motion
from swarm.core.frames import Site
from swarm.net.signing import Verifier

US = 1_000_000
HOME_AMSL_M = 584.0  # home's altitude above mean sea level: ArduPilot SITL's default (CMAC)
FORCE_DISARM = 21196
# MAV_RESULT values, typed (pymavlink's constants are untyped to mypy).
ACCEPTED: int = mavlink.MAV_RESULT_ACCEPTED
DENIED: int = mavlink.MAV_RESULT_DENIED
UNSUPPORTED: int = mavlink.MAV_RESULT_UNSUPPORTED
FAILED: int = mavlink.MAV_RESULT_FAILED


class CopterMode(IntEnum):
    STABILIZE = 0
    GUIDED = 4
    LOITER = 5
    RTL = 6
    LAND = 9
    POSHOLD = 16
    BRAKE = 17


ARMABLE = (CopterMode.STABILIZE, CopterMode.GUIDED, CopterMode.LOITER, CopterMode.POSHOLD)
GUIDED_LIKE = (CopterMode.GUIDED, CopterMode.LOITER, CopterMode.RTL, CopterMode.BRAKE)

# PX4's custom_mode: main mode in bits 16-23, sub mode (of AUTO) in bits 24-31.
PX4_MAIN_POSCTL = 3
PX4_MAIN_AUTO = 4
PX4_MAIN_OFFBOARD = 6
PX4_SUB_LOITER = 3
PX4_SUB_RTL = 5
PX4_SUB_LAND = 6


def px4_custom_mode(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


PX4_STREAM_GAP_US = US // 2  # setpoints closer than this stream at more than 2 Hz
PX4_STREAM_FOR_US = US  # ... and must have for more than this before OFFBOARD
PX4_LIFTOFF_M = 0.3  # above this a vehicle that lifted off in OFFBOARD is in the air


@dataclass(frozen=True)
class Personality:
    """What differs between the autopilots the stub answers as: a table, not a copy of the vehicle.
    The vehicle's behaviour modes are CopterMode's (GUIDED is PX4's OFFBOARD, LOITER its AUTO.LOITER,
    STABILIZE its POSCTL); this maps them to and from the wire and holds the rules that differ."""

    name: str
    autopilot: int  # HEARTBEAT.autopilot (MAV_AUTOPILOT)
    wire: dict[CopterMode, int]  # behaviour -> HEARTBEAT.custom_mode
    names: dict[CopterMode, str]
    version: int  # AUTOPILOT_VERSION.flight_sw_version
    classic_base_flags: bool  # ArduPilot sets STABILIZE/MANUAL_INPUT(/GUIDED) in base_mode; PX4 does not
    sub_modes: bool  # DO_SET_MODE param3 is a sub mode (PX4's AUTO sub modes)
    guided_needs_stream: bool  # PX4: OFFBOARD only while setpoints stream (> 2 Hz for > 1 s)
    fly_from_ground: bool  # PX4: a setpoint with vz < 0 takes off in OFFBOARD; ArduPilot needs NAV_TAKEOFF
    timeout_param: str  # GUID_TIMEOUT / COM_OF_LOSS_T
    timeout_mode: CopterMode | None  # the mode a setpoint timeout switches to; None: brake, mode kept

    def mode_of(self, custom_mode: int) -> CopterMode | None:
        """The behaviour of a custom mode from the wire (SET_MODE, DO_SET_MODE), or None."""
        if self.sub_modes:
            main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
            custom_mode = px4_custom_mode(main, sub if main == PX4_MAIN_AUTO else 0)
        for mode, wire in self.wire.items():
            if wire == custom_mode:
                return mode
        return None

    def mode_named(self, name: str) -> CopterMode | None:
        """The behaviour a ground station's mode name stands for (LOITER, AUTO.LAND, ...), or None."""
        return next((mode for mode, n in self.names.items() if n == name and mode in self.wire), None)

    def custom_of(self, p: tuple[float, ...]) -> int:
        """DO_SET_MODE's custom mode from its parameters (param2 main mode, param3 sub mode for PX4;
        NaN in an unused sub mode is fine: MAVSDK sends it)."""
        main = int(_num(p[1]))
        if not self.sub_modes:
            return main
        sub = int(_num(p[2])) if main == PX4_MAIN_AUTO else 0
        return px4_custom_mode(main & 0xFF, sub & 0xFF)


ARDUPILOT = Personality(
    name="ardupilot",
    autopilot=mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
    wire={m: int(m) for m in CopterMode},
    names={m: m.name for m in CopterMode},
    version=(4 << 24) | (5 << 16) | (0 << 8) | 255,  # reads as ArduPilot 4.5.0, official
    classic_base_flags=True,
    sub_modes=False,
    guided_needs_stream=False,
    fly_from_ground=False,
    timeout_param="GUID_TIMEOUT",
    timeout_mode=None,
)
PX4 = Personality(
    name="px4",
    autopilot=mavlink.MAV_AUTOPILOT_PX4,
    wire={
        CopterMode.STABILIZE: px4_custom_mode(PX4_MAIN_POSCTL),
        CopterMode.LOITER: px4_custom_mode(PX4_MAIN_AUTO, PX4_SUB_LOITER),
        CopterMode.RTL: px4_custom_mode(PX4_MAIN_AUTO, PX4_SUB_RTL),
        CopterMode.LAND: px4_custom_mode(PX4_MAIN_AUTO, PX4_SUB_LAND),
        CopterMode.GUIDED: px4_custom_mode(PX4_MAIN_OFFBOARD),
    },
    names={
        CopterMode.STABILIZE: "POSCTL",
        CopterMode.LOITER: "AUTO.LOITER",
        CopterMode.RTL: "AUTO.RTL",
        CopterMode.LAND: "AUTO.LAND",
        CopterMode.GUIDED: "OFFBOARD",
    },
    version=(1 << 24) | (14 << 16) | (0 << 8) | 255,  # reads as PX4 1.14.0, official
    classic_base_flags=False,
    sub_modes=True,
    guided_needs_stream=True,
    fly_from_ground=True,
    timeout_param="COM_OF_LOSS_T",
    timeout_mode=CopterMode.LOITER,
)
PERSONALITIES = {p.name: p for p in (ARDUPILOT, PX4)}

M = mavlink
# Messages the stub can stream, in the order they leave within one tick: GLOBAL_POSITION_INT closes a
# vehicle's burst, so a client that has it has everything else of that time.
STREAM_ORDER: tuple[int, ...] = (
    M.MAVLINK_MSG_ID_HEARTBEAT,
    M.MAVLINK_MSG_ID_SYS_STATUS,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    M.MAVLINK_MSG_ID_SYSTEM_TIME,
    M.MAVLINK_MSG_ID_HOME_POSITION,
    M.MAVLINK_MSG_ID_ATTITUDE,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    M.MAVLINK_MSG_ID_DISTANCE_SENSOR,
    M.MAVLINK_MSG_ID_ADSB_VEHICLE,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
)
STREAMABLE = frozenset(STREAM_ORDER)
REQUESTABLE = STREAMABLE | {M.MAVLINK_MSG_ID_AUTOPILOT_VERSION}
# What every new link gets before it asks for anything (intervals in simulated microseconds).
DEFAULT_INTERVALS_US: dict[int, int] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: US,
    M.MAVLINK_MSG_ID_SYS_STATUS: US,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: US,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: US,
    M.MAVLINK_MSG_ID_ATTITUDE: US // 2,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: US // 2,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: US // 2,
}
MIN_INTERVAL_US = 1000
# REQUEST_DATA_STREAM's groups (ArduPilot's, restricted to what the stub has).
DATA_STREAMS: dict[int, tuple[int, ...]] = {
    M.MAV_DATA_STREAM_EXTENDED_STATUS: (M.MAVLINK_MSG_ID_SYS_STATUS, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE),
    M.MAV_DATA_STREAM_POSITION: (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED),
    M.MAV_DATA_STREAM_EXTRA1: (M.MAVLINK_MSG_ID_ATTITUDE,),
    M.MAV_DATA_STREAM_EXTRA3: (M.MAVLINK_MSG_ID_SYSTEM_TIME, M.MAVLINK_MSG_ID_DISTANCE_SENSOR),
}
DATA_STREAMS[M.MAV_DATA_STREAM_ALL] = (
    *(m for group in DATA_STREAMS.values() for m in group),
    M.MAVLINK_MSG_ID_ADSB_VEHICLE,
)

_SENSORS = (
    M.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | M.MAV_SYS_STATUS_SENSOR_3D_MAG
    | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | M.MAV_SYS_STATUS_SENSOR_GPS
    | M.MAV_SYS_STATUS_AHRS
    | M.MAV_SYS_STATUS_SENSOR_PROXIMITY
)
_PREARM = M.MAV_SYS_STATUS_PREARM_CHECK
_MOTORS = M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
CAPABILITIES = (
    M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
)

# type_mask bits that must be set (position and acceleration ignored) and clear (velocity used).
_IGNORE_POSITION = 1 | 2 | 4
_USE_VELOCITY = 8 | 16 | 32
_IGNORE_ACCEL = 64 | 128 | 256


def _grid_next(now_us: int, interval_us: int) -> int:
    """The first multiple of the interval at or after ``now_us``: streams of equal intervals go out
    together, and one at the control period goes out at every step."""
    return -(-now_us // interval_us) * interval_us


class Streams:
    """The telemetry one link receives: message id -> interval, in simulated time."""

    def __init__(self, now_us: int) -> None:
        self.interval_us: dict[int, int] = {}
        self.next_due_us: dict[int, int] = {}
        for msg_id, interval in DEFAULT_INTERVALS_US.items():
            self.set(msg_id, interval, now_us)

    def set(self, msg_id: int, interval_us: int, now_us: int) -> None:
        """Stream ``msg_id`` every ``interval_us`` (> 0), or stop it (<= 0)."""
        if interval_us <= 0:
            self.interval_us.pop(msg_id, None)
            self.next_due_us.pop(msg_id, None)
            return
        interval_us = max(MIN_INTERVAL_US, interval_us)
        self.interval_us[msg_id] = interval_us
        # Strictly after now: what is due now has gone out already (or is going now, before this).
        self.next_due_us[msg_id] = _grid_next(now_us + 1, interval_us)

    def due(self, now_us: int) -> list[int]:
        """The messages due now, in STREAM_ORDER; each goes out at most once per call."""
        out = []
        for msg_id in STREAM_ORDER:
            nxt = self.next_due_us.get(msg_id)
            if nxt is not None and nxt <= now_us:
                out.append(msg_id)
                interval = self.interval_us[msg_id]
                self.next_due_us[msg_id] = (now_us // interval + 1) * interval
        return out


@dataclass(frozen=True)
class Pose:
    """What telemetry reports of one vehicle at one time (the world converts frames for all at once)."""

    time_boot_ms: int
    north_m: float
    east_m: float
    alt_m: float  # above home
    vel_north_m_s: float
    vel_east_m_s: float
    climb_m_s: float  # up
    yaw_rad: float  # clockwise from north
    yaw_rate_rad_s: float
    lat_deg: float
    lon_deg: float
    speed_m_s: float


class _InvalidError(Exception):
    """A command parameter that must be a finite number is not."""


MAX_MSG_ID = 0xFFFF  # MESSAGE_INTERVAL.message_id is a uint16
MAX_INTERVAL_US = 2**31 - 1  # MESSAGE_INTERVAL.interval_us is an int32


def _num(value: Any) -> float:
    v = float(value)
    if not math.isfinite(v):
        raise _InvalidError
    return v


def _text(value: Any) -> str:
    if isinstance(value, bytes):
        value = value.decode("ascii", errors="replace")
    return str(value).split("\x00", 1)[0].strip()


def _i16(v: float) -> int:
    return max(-32768, min(32767, round(v)))


@dataclass
class Physical:
    """The vehicle's last flown state, as the world integrated it (valley frame)."""

    x_m: float
    y_m: float
    heading_rad: float
    speed_m_s: float = 0.0
    alt_m: float = 0.0
    climb_m_s: float = 0.0


class Vehicle:
    def __init__(
        self,
        *,
        index: int,
        site: Site,
        launch_x_m: float,
        launch_y_m: float,
        launch_heading_rad: float,
        beams: int,
        boot_unix_us: int = 0,
        param_values: dict[str, float] | None = None,
        personality: Personality = ARDUPILOT,
    ) -> None:
        self.index = index
        self.personality = personality
        self.specs = prm.specs_for(personality.name)
        self.spec_index = {spec.name: i for i, spec in enumerate(self.specs)}
        self.sysid = index + 1
        self.site = site
        self.launch = (launch_x_m, launch_y_m)
        self.physical = Physical(launch_x_m, launch_y_m, launch_heading_rad)
        self.boot_unix_us = boot_unix_us
        self.params = prm.defaults()
        self.params.update(param_values or {})
        self.params["SYSID_THISMAV"] = float(self.sysid)
        self.params["STUB_BEAMS"] = float(beams)
        self.params_changed = True  # the world rebuilds its per-vehicle limits when set
        self.mav = mavlink.MAVLink(None, srcSystem=self.sysid, srcComponent=1)
        self.verifier: Verifier | None = None  # MAVLink 2 signing of what arrives; None: signing off

        self.mode = CopterMode.STABILIZE
        self.armed = False
        self.landed_state = M.MAV_LANDED_STATE_ON_GROUND
        self.motion = Motion.GROUND
        self.vel_x_m_s = 0.0  # commanded, valley frame
        self.vel_y_m_s = 0.0
        self.climb_cmd_m_s = 0.0
        self.takeoff_alt_m = math.nan
        self.last_setpoint_us: int | None = None
        self.stream_since_us: int | None = None  # PX4: since when setpoints stream at > 2 Hz
        self.stream_last_us: int | None = None  # the last well-formed setpoint, any mode
        self.stream_gap_us = PX4_STREAM_GAP_US  # the world widens it to a step while it steps whole steps
        self.setpoint_stamp_ms: int | None = None  # time_boot_ms of the last accepted setpoint
        self.lockstepped = False
        self.lockstep_joined_us: int | None = None  # when it last joined the lockstep (simulated time)
        self.armed_on_ground_us: int | None = None
        self.first_setpoint_us: int | None = None  # the first velocity setpoint flown in the air (the RC stand-in)

        self.counters: Counter[str] = Counter()
        self.links: dict[int, Streams] = {}
        self.outbox: list[tuple[int | None, Any]] = []
        self.requests: list[tuple[int, int]] = []  # (link, message id) the world must build
        self.events: list[dict[str, Any]] = []

    # -- state -----------------------------------------------------------------------------------

    def ready(self, now_us: int) -> bool:
        return now_us >= round(self.params["STUB_READY_S"] * US)

    @property
    def airborne(self) -> bool:
        return self.landed_state in (M.MAV_LANDED_STATE_IN_AIR, M.MAV_LANDED_STATE_TAKEOFF, M.MAV_LANDED_STATE_LANDING)

    def streaming(self, now_us: int) -> bool:
        """PX4's offboard rule: setpoints at more than 2 Hz for more than 1 s, up to now."""
        since, last = self.stream_since_us, self.stream_last_us
        if since is None or last is None:
            return False
        return now_us - last < self.stream_gap_us and now_us - since > PX4_STREAM_FOR_US

    def answered(self, step_ms: int) -> bool:
        """Lockstep: has the controller sent a setpoint for the telemetry of ``step_ms``?"""
        return self.setpoint_stamp_ms is not None and self.setpoint_stamp_ms >= step_ms

    def _event(self, kind: str, **fields: Any) -> None:
        self.events.append({"event": kind, "uav": self.sysid, **fields})

    def _leave_lockstep(self, why: str) -> None:
        if self.lockstepped:
            self.lockstepped = False
            self._event("lockstep_leave", reason=why)

    def _text(self, severity: int, text: str) -> None:
        self.outbox.append((None, M.MAVLink_statustext_message(severity, text.encode()[:50])))

    # -- links -----------------------------------------------------------------------------------

    def add_link(self, link: int, now_us: int) -> None:
        self.links[link] = Streams(now_us)

    def remove_link(self, link: int) -> None:
        self.links.pop(link, None)

    def due(self, now_us: int) -> dict[int, list[int]]:
        """The streamed messages due now on each link."""
        out = {}
        for link, streams in self.links.items():
            ids = streams.due(now_us)
            if ids:
                out[link] = ids
        return out

    # -- signing ---------------------------------------------------------------------------------

    def use_signing_key(self, key: bytes | None, timestamp: int) -> None:
        """Sign everything sent with ``key`` and take only frames validly signed with it, signing timestamps
        (10 us units since 2015) from ``timestamp`` on; None turns signing off. At boot (the world) and on
        SETUP_SIGNING."""
        sign = self.mav.signing
        if key is None:
            sign.secret_key, sign.sign_outgoing = None, False
            self.verifier = None
            return
        # Timestamps never go back: a stream's frames must stay newer than those it sent before the change.
        sign.secret_key, sign.sign_outgoing, sign.link_id = key, True, 0
        sign.timestamp = max(int(sign.timestamp), timestamp)
        if self.verifier is None:
            self.verifier = Verifier(key, timestamp)
        else:  # the streams heard so far stay: a replay of what was taken before the change is still a replay
            self.verifier.key = key
            self.verifier.timestamp = max(self.verifier.timestamp, timestamp)

    def signing_clock(self, timestamp: int) -> None:
        """The wall time as a signing timestamp (about once a second, from the world)."""
        if self.verifier is not None:
            self.mav.signing.timestamp = max(int(self.mav.signing.timestamp), timestamp)
            self.verifier.timestamp = max(self.verifier.timestamp, timestamp)

    def pack(self, msg: Any) -> bytes:
        data: bytes = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        return data

    # -- flying ----------------------------------------------------------------------------------

    def setpoint(self, now_us: int) -> tuple[int, float, float, float, float, float, float]:
        """What to fly next: (motion, vel_x, vel_y, climb, target_x, target_y, target_alt); applies
        the setpoint timeout (GUID_TIMEOUT, PX4's COM_OF_LOSS_T) and DISARM_DELAY first."""
        pers = self.personality
        timeout_us = round(self.params[pers.timeout_param] * US)
        if pers.timeout_mode is None:
            last = self.last_setpoint_us
            if self.motion is Motion.VELOCITY and last is not None and now_us - last > timeout_us:
                self.motion = Motion.HOLD
                self.counters["guid_timeouts"] += 1
                self._event("guid_timeout")
                self._leave_lockstep("guid_timeout")
        elif self.mode is CopterMode.GUIDED:
            # PX4's offboard loss: the stream stopped (on the ground too); hold in AUTO.LOITER.
            last = self.stream_last_us
            if last is None or now_us - last > timeout_us:
                self.counters["offboard_losses"] += 1
                self._event("offboard_loss")
                self._text(M.MAV_SEVERITY_WARNING, "Offboard control lost: switching to Hold")
                self._leave_lockstep("offboard_loss")
                self._set_mode(pers.timeout_mode, now_us)
        delay = self.params["DISARM_DELAY"]
        if self.armed and self.landed_state == M.MAV_LANDED_STATE_ON_GROUND and delay > 0:
            if self.armed_on_ground_us is None:
                self.armed_on_ground_us = now_us
            elif now_us - self.armed_on_ground_us >= round(delay * US):
                self._disarm(now_us, "disarm_delay")
                self._text(M.MAV_SEVERITY_INFO, "Disarming motors")
        lx, ly = self.launch
        return (
            int(self.motion),
            self.vel_x_m_s,
            self.vel_y_m_s,
            self.climb_cmd_m_s,
            lx,
            ly,
            self.takeoff_alt_m,
        )

    def flown(self, physical: Physical, now_us: int) -> None:
        """The world integrated the last setpoint: take the new state and its consequences."""
        self.physical = physical
        if (
            self.landed_state == M.MAV_LANDED_STATE_TAKEOFF
            and self.motion is Motion.VELOCITY
            and physical.alt_m >= PX4_LIFTOFF_M
        ):
            self.landed_state = M.MAV_LANDED_STATE_IN_AIR  # PX4: lifted off on setpoints
            self._event("liftoff", alt_m=physical.alt_m)
        elif self.motion is Motion.TAKEOFF and physical.alt_m >= self.takeoff_alt_m:
            self.motion = Motion.HOLD
            self.landed_state = M.MAV_LANDED_STATE_IN_AIR
            self._event("takeoff_complete", alt_m=physical.alt_m)
        elif self.motion is Motion.GOTO:
            lx, ly = self.launch
            if math.hypot(physical.x_m - lx, physical.y_m - ly) <= 0.05 and physical.speed_m_s == 0.0:
                self.motion = Motion.LAND
                self.landed_state = M.MAV_LANDED_STATE_LANDING
        elif self.motion is Motion.LAND and physical.alt_m <= 0.0:
            self.landed_state = M.MAV_LANDED_STATE_ON_GROUND
            self._event("landed")
            self._disarm(now_us, "landed")

    def _disarm(self, now_us: int, why: str) -> None:
        self.armed = False
        self.armed_on_ground_us = None
        self.motion = Motion.GROUND
        self.landed_state = M.MAV_LANDED_STATE_ON_GROUND
        self.takeoff_alt_m = math.nan
        self._leave_lockstep("disarmed")
        self._event("disarm", reason=why)

    def _hover_or_mode_motion(self) -> None:
        """What the current mode flies when it is entered in the air."""
        if self.mode is CopterMode.LAND:
            self.motion = Motion.LAND
            self.landed_state = M.MAV_LANDED_STATE_LANDING
        elif self.mode is CopterMode.RTL:
            self.motion = Motion.GOTO
            self.landed_state = M.MAV_LANDED_STATE_IN_AIR
        else:
            self.motion = Motion.HOLD
            self.landed_state = M.MAV_LANDED_STATE_IN_AIR

    # -- incoming --------------------------------------------------------------------------------

    def handle(self, msg: Any, link: int, now_us: int) -> None:
        """One decoded message from ``link``."""
        self.counters["rx"] += 1
        target = getattr(msg, "target_system", 0)
        component = getattr(msg, "target_component", 0)
        if target not in (0, self.sysid) or component not in (0, 1):
            self.counters["other_target"] += 1
            return
        kind = msg.get_type()
        handler = _HANDLERS.get(kind)
        if handler is None:
            self.counters["rx_unhandled"] += 1
            return
        try:
            handler(self, msg, link, now_us)
        except _InvalidError:
            self.counters[NAN_PARAMS] += 1

    def _on_heartbeat(self, msg: Any, link: int, now_us: int) -> None:
        if msg.type == M.MAV_TYPE_GCS:
            self.counters["gcs_heartbeats"] += 1

    def _on_command_long(self, msg: Any, link: int, now_us: int) -> None:
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        self._command(int(msg.command), p, link, msg, now_us)

    def _on_command_int(self, msg: Any, link: int, now_us: int) -> None:
        p = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
        self._command(int(msg.command), p, link, msg, now_us)

    def _ack(self, command: int, result: int, link: int, msg: Any) -> None:
        ack = M.MAVLink_command_ack_message(command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
        self.outbox.append((link, ack))

    def _command(self, command: int, p: tuple[float, ...], link: int, msg: Any, now_us: int) -> None:
        handler = _COMMANDS.get(command)
        if handler is None:
            self.counters["unsupported_commands"] += 1
            self._ack(command, UNSUPPORTED, link, msg)
            return
        try:
            result = handler(self, p, link, now_us)
        except _InvalidError:
            self.counters[NAN_PARAMS] += 1
            result = DENIED
        self._ack(command, result, link, msg)

    def _cmd_arm(self, p: tuple[float, ...], link: int, now_us: int) -> int:
        arm = _num(p[0])
        force = math.isfinite(p[1]) and round(p[1]) == FORCE_DISARM
        if arm == 1.0:
            if self.armed:
                return ACCEPTED
            if not self.ready(now_us):
                wait = self.params["STUB_READY_S"] - now_us / US
                self._text(M.MAV_SEVERITY_CRITICAL, f"PreArm: EKF not ready ({wait:.1f} s)")
                self.counters["arm_refused"] += 1
                return FAILED
            if self.mode not in ARMABLE:
                name = self.personality.names[self.mode]
                self._text(M.MAV_SEVERITY_CRITICAL, f"Arm: Mode {name} not armable")
                self.counters["arm_refused"] += 1
                return FAILED
            self.armed = True
            self.armed_on_ground_us = now_us
            self._event("arm")
            return ACCEPTED
        if arm == 0.0:
            if not self.armed:
                return ACCEPTED
            if self.airborne and not force:
                self._text(M.MAV_SEVERITY_CRITICAL, "Disarm: vehicle is flying")
                return FAILED
            self._disarm(now_us, "forced in the air" if self.airborne else "command")
            return ACCEPTED
        raise _InvalidError

    def _set_custom_mode(self, custom_mode: int, now_us: int) -> int:
        """A mode change asked on the wire (the personality's custom_mode)."""
        mode = self.personality.mode_of(custom_mode)
        if mode is None:
            self._text(M.MAV_SEVERITY_WARNING, f"Mode change to {custom_mode} failed: unknown mode")
            self.counters["mode_refused"] += 1
            return FAILED
        return self._set_mode(mode, now_us)

    def _set_mode(self, mode: CopterMode, now_us: int) -> int:
        if mode not in self.personality.wire:
            self.counters["mode_refused"] += 1
            return UNSUPPORTED
        if mode is self.mode:
            return ACCEPTED
        if mode in (CopterMode.GUIDED, CopterMode.LOITER) and self.armed and not self.ready(now_us):
            return FAILED
        if mode is CopterMode.GUIDED and self.personality.guided_needs_stream and not self.streaming(now_us):
            self._text(M.MAV_SEVERITY_CRITICAL, "Switching to Offboard rejected: no offboard signal")
            self.counters["mode_refused"] += 1
            return DENIED
        self.mode = mode
        self._event("mode", mode=self.personality.names[mode])
        if mode is not CopterMode.GUIDED:
            self._leave_lockstep("mode")
        if self.armed and self.airborne:
            self._hover_or_mode_motion()
        elif self.armed and mode in (CopterMode.LAND, CopterMode.RTL):
            self._disarm(now_us, "landed")  # LAND or RTL on the ground: already landed
        return ACCEPTED

    def rc_switch(self, name: str, now_us: int) -> int:
        """The pilot's RC transmitter (autopilot_stub.rc): a mode switch, or the motor kill (DISARM), as the RC
        receiver hands it to the autopilot: no link sees the command, only what the vehicle does next."""
        self.counters["rc_switches"] += 1
        self._event("rc_switch", mode=name)
        if name == "DISARM":
            if self.armed:
                self._text(M.MAV_SEVERITY_CRITICAL, "RC: motor emergency stop")
                self._disarm(now_us, "rc kill switch" + (" in the air" if self.airborne else ""))
            return ACCEPTED
        mode = self.personality.mode_named(name)
        if mode is None:
            self.counters["mode_refused"] += 1
            return UNSUPPORTED
        return self._set_mode(mode, now_us)

    def _cmd_do_set_mode(self, p: tuple[float, ...], link: int, now_us: int) -> int:
        base = _num(p[0])
        custom = self.personality.custom_of(p)
        if not int(base) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return UNSUPPORTED
        return self._set_custom_mode(custom, now_us)

    def _cmd_takeoff(self, p: tuple[float, ...], link: int, now_us: int) -> int:
        if self.personality.fly_from_ground:
            self.counters["unsupported_commands"] += 1
            return UNSUPPORTED  # PX4's AUTO.TAKEOFF is not modelled: OFFBOARD climbs on setpoints
        alt = _num(p[6])
        if self.mode is not CopterMode.GUIDED or not self.armed:
            self._text(M.MAV_SEVERITY_WARNING, "Takeoff: needs GUIDED and armed")
            return FAILED
        if self.landed_state != M.MAV_LANDED_STATE_ON_GROUND:
            return FAILED  # already flying
        if not 0.0 < alt <= 1000.0:
            return DENIED
        self.takeoff_alt_m = alt
        self.motion = Motion.TAKEOFF
        self.landed_state = M.MAV_LANDED_STATE_TAKEOFF
        self.armed_on_ground_us = None
        self._event("takeoff", alt_m=alt)
        return ACCEPTED

    def _cmd_land(self, p: tuple[float, ...], link: int, now_us: int) -> int:
        return self._set_mode(CopterMode.LAND, now_us)

    def _cmd_rtl(self, p: tuple[float, ...], link: int, now_us: int) -> int:
        return self._set_mode(CopterMode.RTL, now_us)

    def _cmd_set_interval(self, p: tuple[float, ...], link: int, now_us: int) -> int:
        msg_id = int(_num(p[0]))
        interval = _num(p[1])
        streams = self.links.get(link)
        if streams is None:
            return FAILED
        if not 0 <= msg_id <= MAX_MSG_ID or interval > MAX_INTERVAL_US:
            return DENIED  # MESSAGE_INTERVAL could not say it: message_id is uint16, interval_us int32
        if interval < 0:
            streams.set(msg_id, -1, now_us)
            return ACCEPTED
        if msg_id not in STREAMABLE:
            return UNSUPPORTED
        if interval == 0:
            streams.set(msg_id, DEFAULT_INTERVALS_US.get(msg_id, -1), now_us)
        else:
            streams.set(msg_id, round(interval), now_us)
        return ACCEPTED

    def _cmd_get_interval(self, p: tuple[float, ...], link: int, now_us: int) -> int:
        msg_id = int(_num(p[0]))
        if not 0 <= msg_id <= MAX_MSG_ID:
            return DENIED  # no MESSAGE_INTERVAL can name it (message_id is uint16)
        streams = self.links.get(link)
        if msg_id not in STREAMABLE:
            interval = 0  # MESSAGE_INTERVAL: 0 means "not available"
        elif streams is None or msg_id not in streams.interval_us:
            interval = -1  # streamable, but off
        else:
            interval = streams.interval_us[msg_id]
        self.outbox.append((link, M.MAVLink_message_interval_message(msg_id, interval)))
        return ACCEPTED

    def _cmd_request_message(self, p: tuple[float, ...], link: int, now_us: int) -> int:
        msg_id = int(_num(p[0]))
        if msg_id not in REQUESTABLE:
            return UNSUPPORTED
        self.requests.append((link, msg_id))
        return ACCEPTED

    def _cmd_capabilities(self, p: tuple[float, ...], link: int, now_us: int) -> int:
        self.requests.append((link, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION))
        return ACCEPTED

    def _cmd_home(self, p: tuple[float, ...], link: int, now_us: int) -> int:
        self.requests.append((link, M.MAVLINK_MSG_ID_HOME_POSITION))
        return ACCEPTED

    def _on_set_mode(self, msg: Any, link: int, now_us: int) -> None:
        if msg.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            result = self._set_custom_mode(int(msg.custom_mode), now_us)
        else:
            result = UNSUPPORTED
        self._ack(M.MAV_CMD_DO_SET_MODE, result, link, msg)

    def _on_setpoint(self, msg: Any, link: int, now_us: int) -> None:
        mask = int(msg.type_mask)
        if (
            msg.coordinate_frame != M.MAV_FRAME_LOCAL_NED
            or mask & _IGNORE_POSITION != _IGNORE_POSITION
            or mask & _USE_VELOCITY
            or mask & _IGNORE_ACCEL != _IGNORE_ACCEL
        ):
            self.counters["setpoint_unsupported"] += 1
            return
        vn, ve, vd = _num(msg.vx), _num(msg.vy), _num(msg.vz)
        if not mask & 1024:
            _num(msg.yaw)  # a yaw that is used must be a number, even if model (3) flies the velocity's
        if self.stream_last_us is None or now_us - self.stream_last_us >= self.stream_gap_us:
            self.stream_since_us = now_us  # a new stream (PX4 counts it before OFFBOARD)
        self.stream_last_us = now_us
        if self.mode is not CopterMode.GUIDED:
            self.counters["setpoint_not_guided"] += 1
            return
        on_ground = self.landed_state == M.MAV_LANDED_STATE_ON_GROUND
        if self.personality.fly_from_ground and on_ground:
            # PX4 OFFBOARD: the stream is the controller's answer even on the ground (lockstep joins);
            # armed, a climb (vz < 0) takes off, anything else stays landed.
            self.setpoint_stamp_ms = int(msg.time_boot_ms)
            self._join_lockstep(now_us)
            if not self.armed or vd >= 0.0:
                self.counters["setpoint_on_ground"] += 1
                return
            self.landed_state = M.MAV_LANDED_STATE_TAKEOFF
            self.armed_on_ground_us = None
            self._event("takeoff", climb_m_s=-vd)
        elif not self.armed or self.landed_state in (M.MAV_LANDED_STATE_ON_GROUND, M.MAV_LANDED_STATE_LANDING):
            self.counters["setpoint_on_ground"] += 1
            return
        if self.motion is Motion.TAKEOFF and self.physical.alt_m <= 0.0:
            # Not lifted off yet: ArduPilot leaves the takeoff for velocity control on the ground,
            # where velocity control does nothing. The takeoff is lost; the vehicle stays landed.
            self.motion = Motion.GROUND
            self.landed_state = M.MAV_LANDED_STATE_ON_GROUND
            self.takeoff_alt_m = math.nan
            self.armed_on_ground_us = now_us
            self.counters["takeoffs_aborted"] += 1
            self.counters["setpoint_on_ground"] += 1
            self._event("takeoff_aborted", reason="velocity setpoint before liftoff")
            self._text(M.MAV_SEVERITY_WARNING, "Takeoff aborted: velocity setpoint on the ground")
            return
        self.counters["setpoints"] += 1
        if self.first_setpoint_us is None:
            self.first_setpoint_us = now_us
        vx, vy = frames.ned_to_valley(self.site, vn, ve)  # a vector: the rotation alone
        self.vel_x_m_s, self.vel_y_m_s = float(vx), float(vy)
        self.climb_cmd_m_s = -vd
        self.last_setpoint_us = now_us
        self.setpoint_stamp_ms = int(msg.time_boot_ms)
        if self.motion is Motion.TAKEOFF:
            self.landed_state = M.MAV_LANDED_STATE_IN_AIR  # the climb ends here, as in ArduPilot
            self._event("takeoff_interrupted", alt_m=self.physical.alt_m)
        self.motion = Motion.VELOCITY
        self._join_lockstep(now_us)

    def _join_lockstep(self, now_us: int) -> None:
        if not self.lockstepped:
            self.lockstepped = True
            self.lockstep_joined_us = now_us
            self._event("lockstep_join")

    def _on_param_request_list(self, msg: Any, link: int, now_us: int) -> None:
        for i in range(len(self.specs)):
            self.outbox.append((link, self._param_value(i)))

    def _param_value(self, index: int) -> Any:
        spec = self.specs[index]
        return M.MAVLink_param_value_message(
            spec.name.encode(), self.params[spec.name], spec.param_type, len(self.specs), index
        )

    def _on_param_request_read(self, msg: Any, link: int, now_us: int) -> None:
        index = int(msg.param_index)
        if index < 0:
            index = self.spec_index.get(_text(msg.param_id), -1)
        if not 0 <= index < len(self.specs):
            self.counters["unknown_params"] += 1
            return
        self.outbox.append((link, self._param_value(index)))

    def _on_param_set(self, msg: Any, link: int, now_us: int) -> None:
        name = _text(msg.param_id)
        index = self.spec_index.get(name)
        if index is None:
            self.counters["unknown_params"] += 1
            return  # ArduPilot does not answer an unknown name either
        value = _num(msg.param_value)
        spec = self.specs[index]
        try:
            new = prm.checked(name, value)
        except prm.ParamError:
            new = None
        if spec.read_only or new is None:
            self.counters["params_refused"] += 1
            self.outbox.append((link, self._param_value(index)))  # the unchanged value says "refused"
            return
        self.params[name] = new
        self.params_changed = True
        self._event("param", name=name, value=new)
        self.outbox.append((None, self._param_value(index)))

    def _on_request_data_stream(self, msg: Any, link: int, now_us: int) -> None:
        ids = DATA_STREAMS.get(int(msg.req_stream_id))
        streams = self.links.get(link)
        if ids is None or streams is None:
            self.counters["unsupported_streams"] += 1
            return
        rate = int(msg.req_message_rate)
        interval = round(US / rate) if msg.start_stop and rate > 0 else -1
        for msg_id in ids:
            streams.set(msg_id, interval, now_us)

    def _on_setup_signing(self, msg: Any, link: int, now_us: int) -> None:
        if self.armed:
            # ArduPilot refuses a new key in flight (a link that changes keys mid-air loses its vehicle).
            self.counters["setup_signing_refused"] += 1
            self._text(M.MAV_SEVERITY_ERROR, "ERROR: Won't setup signing when armed")
            self._event("setup_signing", accepted=False, reason="armed")
            return
        key, stamp = bytes(msg.secret_key), int(msg.initial_timestamp)
        off = stamp == 0 and not any(key)  # ArduPilot's rule: a zero key alone, with a timestamp, is a key
        self.use_signing_key(None if off else key, stamp)
        self.counters["setup_signing"] += 1
        self._event("setup_signing", accepted=True, signing=not off)  # never the key

    def _on_ping(self, msg: Any, link: int, now_us: int) -> None:
        if msg.target_system == 0:
            reply = M.MAVLink_ping_message(msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent())
            self.outbox.append((link, reply))

    def _on_timesync(self, msg: Any, link: int, now_us: int) -> None:
        if msg.tc1 == 0:
            self.outbox.append((link, M.MAVLink_timesync_message(now_us * 1000, msg.ts1)))

    # -- telemetry -------------------------------------------------------------------------------

    def base_mode(self) -> int:
        base: int = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.personality.classic_base_flags:
            base |= M.MAV_MODE_FLAG_STABILIZE_ENABLED | M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
            if self.mode in GUIDED_LIKE:
                base |= M.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        return base

    def heartbeat(self) -> Any:
        status = M.MAV_STATE_ACTIVE if self.armed else M.MAV_STATE_STANDBY
        pers = self.personality
        return M.MAVLink_heartbeat_message(
            M.MAV_TYPE_QUADROTOR, pers.autopilot, self.base_mode(), pers.wire[self.mode], status, 3
        )

    def message(self, msg_id: int, pose: Pose, now_us: int, site_lat_lon: tuple[float, float]) -> Any:
        """One telemetry message of this vehicle (not DISTANCE_SENSOR / ADSB_VEHICLE: the world's)."""
        ms = pose.time_boot_ms
        if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
            return self.heartbeat()
        if msg_id == M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            hdg = round(math.degrees(pose.yaw_rad) * 100.0) % 36000
            return M.MAVLink_global_position_int_message(
                ms,
                round(pose.lat_deg * 1e7),
                round(pose.lon_deg * 1e7),
                round((HOME_AMSL_M + pose.alt_m) * 1000.0),
                round(pose.alt_m * 1000.0),
                _i16(pose.vel_north_m_s * 100.0),
                _i16(pose.vel_east_m_s * 100.0),
                _i16(-pose.climb_m_s * 100.0),
                hdg,
            )
        if msg_id == M.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            return M.MAVLink_local_position_ned_message(
                ms, pose.north_m, pose.east_m, -pose.alt_m, pose.vel_north_m_s, pose.vel_east_m_s, -pose.climb_m_s
            )
        if msg_id == M.MAVLINK_MSG_ID_ATTITUDE:
            return M.MAVLink_attitude_message(ms, 0.0, 0.0, pose.yaw_rad, 0.0, 0.0, pose.yaw_rate_rad_s)
        if msg_id == M.MAVLINK_MSG_ID_SYS_STATUS:
            present = _SENSORS | _PREARM | _MOTORS
            enabled = _SENSORS | _PREARM | (_MOTORS if self.armed else 0)
            health = _SENSORS | _MOTORS | (_PREARM if self.ready(now_us) else 0)
            errors = min(65535, malformed(self.counters))
            return M.MAVLink_sys_status_message(present, enabled, health, 0, 12600, -1, 100, 0, errors, 0, 0, 0, 0)
        if msg_id == M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            return M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_UNDEFINED, self.landed_state)
        if msg_id == M.MAVLINK_MSG_ID_SYSTEM_TIME:
            return M.MAVLink_system_time_message(self.boot_unix_us + now_us, ms)
        if msg_id == M.MAVLINK_MSG_ID_HOME_POSITION:
            lat, lon = site_lat_lon
            return M.MAVLink_home_position_message(
                round(lat * 1e7),
                round(lon * 1e7),
                round(HOME_AMSL_M * 1000.0),
                0.0,
                0.0,
                0.0,
                [1.0, 0.0, 0.0, 0.0],
                0.0,
                0.0,
                0.0,
                now_us,
            )
        if msg_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return M.MAVLink_autopilot_version_message(
                CAPABILITIES,
                self.personality.version,
                0,
                0,
                0,
                list(b"stub\0\0\0\0"),
                [0] * 8,
                [0] * 8,
                0,
                0,
                self.sysid,
            )
        raise KeyError(msg_id)


_HANDLERS: dict[str, Any] = {
    "HEARTBEAT": Vehicle._on_heartbeat,
    "COMMAND_LONG": Vehicle._on_command_long,
    "COMMAND_INT": Vehicle._on_command_int,
    "SET_MODE": Vehicle._on_set_mode,
    "SET_POSITION_TARGET_LOCAL_NED": Vehicle._on_setpoint,
    "PARAM_REQUEST_LIST": Vehicle._on_param_request_list,
    "PARAM_REQUEST_READ": Vehicle._on_param_request_read,
    "PARAM_SET": Vehicle._on_param_set,
    "REQUEST_DATA_STREAM": Vehicle._on_request_data_stream,
    "PING": Vehicle._on_ping,
    "SETUP_SIGNING": Vehicle._on_setup_signing,
    "TIMESYNC": Vehicle._on_timesync,
}
_COMMANDS: dict[int, Any] = {
    M.MAV_CMD_COMPONENT_ARM_DISARM: Vehicle._cmd_arm,
    M.MAV_CMD_DO_SET_MODE: Vehicle._cmd_do_set_mode,
    M.MAV_CMD_NAV_TAKEOFF: Vehicle._cmd_takeoff,
    M.MAV_CMD_NAV_LAND: Vehicle._cmd_land,
    M.MAV_CMD_NAV_RETURN_TO_LAUNCH: Vehicle._cmd_rtl,
    M.MAV_CMD_SET_MESSAGE_INTERVAL: Vehicle._cmd_set_interval,
    M.MAV_CMD_GET_MESSAGE_INTERVAL: Vehicle._cmd_get_interval,
    M.MAV_CMD_REQUEST_MESSAGE: Vehicle._cmd_request_message,
    M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: Vehicle._cmd_capabilities,
    M.MAV_CMD_GET_HOME_POSITION: Vehicle._cmd_home,
}

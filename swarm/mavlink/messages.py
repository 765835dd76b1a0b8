"""The MAVLink messages a controller sends, built and returned, never sent here.

Each builder is a pure function of its arguments: it returns the pymavlink message object, which the link
(:class:`swarm.mavlink.link.MavLink`) packs and sends (sequence number, signing) and a test or the lockstep
relay can read without a socket. The bytes on the wire are the ones pymavlink's ``*_send`` methods write.
"""

from __future__ import annotations

import math
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

# SET_POSITION_TARGET_LOCAL_NED type_mask: use vx, vy, vz and yaw; ignore position, acceleration, yaw rate
# (0b0000_1001_1100_0111 = 2503, as ArduPilot Copter's GUIDED documents for a velocity and yaw command).
VELOCITY_YAW_MASK = 2503

# COMMAND_LONG carries seven float parameters.
_COMMAND_PARAMS = 7


def heartbeat() -> Any:
    """A ground station's HEARTBEAT (a controller is one to its autopilot)."""
    return mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE, 3
    )


def command_long(target_system: int, command: int, *params: float) -> Any:
    """COMMAND_LONG to the autopilot's component 1, with up to seven parameters (the rest 0)."""
    if len(params) > _COMMAND_PARAMS:
        raise ValueError(f"COMMAND_LONG takes at most {_COMMAND_PARAMS} parameters, got {len(params)}")
    p = [float(v) for v in params] + [0.0] * (_COMMAND_PARAMS - len(params))
    return mavlink.MAVLink_command_long_message(target_system, 1, command, 0, *p)


def set_message_interval(target_system: int, message_id: int, interval_s: float) -> Any:
    return command_long(target_system, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, message_id, interval_s * 1e6)


def set_mode(target_system: int, custom_mode: int, custom_sub_mode: int = 0) -> Any:
    base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    return command_long(target_system, mavlink.MAV_CMD_DO_SET_MODE, base, custom_mode, custom_sub_mode)


def arm(target_system: int) -> Any:
    return command_long(target_system, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)


def takeoff(target_system: int, altitude_m: float) -> Any:
    """NAV_TAKEOFF to ``altitude_m`` above home, where the vehicle is, heading as it points."""
    return command_long(target_system, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, altitude_m)


def timesync(stamp_ns: int) -> Any:
    """A TIMESYNC request (tc1 = 0) stamped ``stamp_ns``; the autopilot answers with its own clock in tc1."""
    return mavlink.MAVLink_timesync_message(0, stamp_ns)


def param_request_read(target_system: int, name: str) -> Any:
    """PARAM_REQUEST_READ of a parameter by name (index -1)."""
    return mavlink.MAVLink_param_request_read_message(target_system, 1, name.encode(), -1)


def param_set(target_system: int, name: str, value: float) -> Any:
    """PARAM_SET of a REAL32 parameter."""
    return mavlink.MAVLink_param_set_message(target_system, 1, name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32)


def velocity_setpoint(
    target_system: int, vel_ned_m_s: tuple[float, float, float], yaw_rad: float, time_boot_ms: int
) -> Any:
    """SET_POSITION_TARGET_LOCAL_NED with a velocity and a yaw (type_mask 2503) in LOCAL_NED; ``time_boot_ms``
    echoes the telemetry it answers (a lockstepped simulator knows by it that the step is answered)."""
    vn, ve, vd = vel_ned_m_s
    return mavlink.MAVLink_set_position_target_local_ned_message(
        int(time_boot_ms) & 0xFFFFFFFF,
        target_system,
        1,
        mavlink.MAV_FRAME_LOCAL_NED,
        VELOCITY_YAW_MASK,
        0,
        0,
        0,
        vn,
        ve,
        vd,
        0,
        0,
        0,
        yaw_rad,
        0,
    )


def restamped_setpoint(last: Any, time_boot_ms: int, *, hold: bool) -> Any:
    """``last`` (a SET_POSITION_TARGET_LOCAL_NED) again, stamped ``time_boot_ms``; with ``hold`` its velocity
    zeroed (what an autopilot does once its setpoint timeout has run out): the lockstep relay's answer for a
    vehicle whose exchange was lost."""
    vx, vy, vz = (0.0, 0.0, 0.0) if hold else (last.vx, last.vy, last.vz)
    return mavlink.MAVLink_set_position_target_local_ned_message(
        int(time_boot_ms) & 0xFFFFFFFF,
        last.target_system,
        last.target_component,
        last.coordinate_frame,
        last.type_mask,
        last.x,
        last.y,
        last.z,
        vx,
        vy,
        vz,
        last.afx,
        last.afy,
        last.afz,
        last.yaw,
        last.yaw_rate,
    )

"""The MAVLink message builders (swarm/mavlink/messages.py): the frames pymavlink's own senders write."""

from __future__ import annotations

import math
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from swarm.mavlink import messages


def packed(msg: Any) -> bytes:
    return bytes(msg.pack(mavlink.MAVLink(None, srcSystem=255, srcComponent=190)))


def encoded(name: str, *args: Any) -> bytes:
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    return bytes(getattr(mav, f"{name}_encode")(*args).pack(mav))


@pytest.mark.parametrize(
    ("built", "name", "args"),
    [
        (messages.heartbeat(), "heartbeat", (mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 4)),
        (messages.timesync(123456789), "timesync", (0, 123456789)),
        (messages.param_request_read(3, "GUID_TIMEOUT"), "param_request_read", (3, 1, b"GUID_TIMEOUT", -1)),
        (messages.param_set(3, "GUID_TIMEOUT", 1.5), "param_set", (3, 1, b"GUID_TIMEOUT", 1.5, 9)),
        (messages.arm(2), "command_long", (2, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)),
        (messages.set_mode(2, 4), "command_long", (2, 1, 176, 0, 1, 4, 0, 0, 0, 0, 0)),
        (messages.set_message_interval(2, 33, 0.5), "command_long", (2, 1, 511, 0, 33, 5e5, 0, 0, 0, 0, 0)),
        (
            messages.velocity_setpoint(5, (1.0, -0.5, 0.25), 0.3, 4_294_967_297),
            "set_position_target_local_ned",
            (1, 5, 1, 1, 2503, 0, 0, 0, 1.0, -0.5, 0.25, 0, 0, 0, 0.3, 0),
        ),
    ],
)
def test_a_built_message_is_the_frame_pymavlink_sends(built: Any, name: str, args: tuple[Any, ...]) -> None:
    assert packed(built) == encoded(name, *args)


def test_takeoff_keeps_its_nan_parameters() -> None:
    msg = messages.takeoff(1, 10.0)
    assert msg.command == mavlink.MAV_CMD_NAV_TAKEOFF and msg.param7 == 10.0
    assert math.isnan(msg.param4) and math.isnan(msg.param5) and math.isnan(msg.param6)


def test_a_command_takes_at_most_seven_parameters() -> None:
    with pytest.raises(ValueError, match="at most 7"):
        messages.command_long(1, 400, *range(8))


def test_a_restamped_setpoint_keeps_everything_but_its_time_and_on_hold_its_velocity() -> None:
    last = messages.velocity_setpoint(2, (1.2, 0.4, 0.0), -0.2, 1000)
    again = messages.restamped_setpoint(last, 1500, hold=False)
    assert again.time_boot_ms == 1500 and (again.vx, again.vy, again.yaw) == (last.vx, last.vy, last.yaw)
    held = messages.restamped_setpoint(last, 2000, hold=True)
    assert (held.vx, held.vy, held.vz) == (0.0, 0.0, 0.0) and held.type_mask == last.type_mask

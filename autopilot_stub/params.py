"""The stub's parameters: the few ArduPilot Copter parameters it honours, under ArduPilot's names and
units, two of its own (``STUB_*``) and, with ``--autopilot px4``, PX4's COM_OF_LOSS_T instead of
GUID_TIMEOUT (``specs_for``). PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET see
exactly the personality's table; ``autopilot-stub --param NAME=VALUE`` sets a value on every vehicle at start.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink


@dataclass(frozen=True)
class ParamSpec:
    name: str
    default: float
    minimum: float
    maximum: float
    param_type: int  # MAV_PARAM_TYPE of the value (ArduPilot's own type for its parameters)
    doc: str
    read_only: bool = False
    autopilot: str | None = None  # only this personality has it ("ardupilot", "px4"); None: both


_REAL = mavlink.MAV_PARAM_TYPE_REAL32
_INT8 = mavlink.MAV_PARAM_TYPE_INT8
_INT16 = mavlink.MAV_PARAM_TYPE_INT16

SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("SYSID_THISMAV", 1, 1, 255, _INT16, "this vehicle's system id (read-only here)", read_only=True),
    ParamSpec("SYSID_MYGCS", 255, 1, 255, _INT16, "the ground station's system id (stored, not used)"),
    ParamSpec(
        "GUID_TIMEOUT",
        3.0,
        0.1,
        5.0,
        _REAL,
        "s: a velocity command older than this brakes to a hover",
        autopilot="ardupilot",
    ),
    ParamSpec("LOIT_BRK_ACCEL", 250.0, 25.0, 2000.0, _REAL, "cm/s/s: braking deceleration to a hover"),
    ParamSpec("WPNAV_SPEED_UP", 250.0, 10.0, 1000.0, _REAL, "cm/s: takeoff and maximum climb rate"),
    ParamSpec("WPNAV_SPEED_DN", 150.0, 10.0, 500.0, _REAL, "cm/s: maximum descent rate in velocity control"),
    ParamSpec("LAND_SPEED", 50.0, 30.0, 200.0, _REAL, "cm/s: descent rate when landing"),
    ParamSpec("RTL_SPEED", 0.0, 0.0, 2000.0, _REAL, "cm/s: RTL cruise speed; 0: the mission's v_max"),
    ParamSpec("DISARM_DELAY", 10, 0, 127, _INT8, "s: disarm when armed on the ground this long; 0: never"),
    ParamSpec("STUB_READY_S", 4.0, 0.0, 3600.0, _REAL, "s of simulated time after boot before the EKF is ready"),
    ParamSpec("STUB_BEAMS", 36, 4, 360, _INT16, "beams of the barrier sensor ring (from the mission)", read_only=True),
    ParamSpec(
        "COM_OF_LOSS_T",
        1.0,
        0.1,
        60.0,
        _REAL,
        "s (PX4): no setpoint this long in OFFBOARD: switch to AUTO.LOITER (hold)",
        autopilot="px4",
    ),
)
BY_NAME = {s.name: s for s in SPECS}
INDEX = {s.name: i for i, s in enumerate(SPECS)}


class ParamError(ValueError):
    """A parameter name or value the stub does not accept."""


def specs_for(autopilot: str) -> tuple[ParamSpec, ...]:
    """The parameters one personality lists and accepts (PARAM_REQUEST_LIST, PARAM_SET)."""
    return tuple(s for s in SPECS if s.autopilot in (None, autopilot))


def defaults() -> dict[str, float]:
    return {s.name: float(s.default) for s in SPECS}


def checked(name: str, value: float) -> float:
    """The value a parameter takes when set to ``value`` (integer types are rounded), or ParamError."""
    spec = BY_NAME.get(name)
    if spec is None:
        raise ParamError(f"unknown parameter {name!r} (known: {', '.join(BY_NAME)})")
    if not math.isfinite(value):
        raise ParamError(f"{name}: expected a finite number, got {value}")
    if spec.param_type != _REAL:
        value = float(round(value))
    if not spec.minimum <= value <= spec.maximum:
        raise ParamError(f"{name}: expected a value in [{spec.minimum:g}, {spec.maximum:g}], got {value:g}")
    return float(value)


def parse_assignment(text: str) -> tuple[str, float]:
    """``NAME=VALUE`` from the command line."""
    name, sep, raw = text.partition("=")
    name = name.strip().upper()
    if not sep:
        raise ParamError(f"expected NAME=VALUE, got {text!r}")
    try:
        value = float(raw)
    except ValueError:
        raise ParamError(f"{name}: expected a number, got {raw!r}") from None
    spec = BY_NAME.get(name)
    if spec is not None and spec.read_only:
        raise ParamError(f"{name} is read-only")
    return name, checked(name, value)

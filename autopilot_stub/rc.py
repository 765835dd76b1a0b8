"""The stub's stand-in for a pilot's RC transmitter: a mode switch flipped, or the motors killed, at a given time.

A real pilot takes a vehicle back through the RC receiver wired to the autopilot, not over any MAVLink link,
so no controller or ground station sees the command itself, only what the vehicle does next (its HEARTBEAT's
mode and armed state). ``--rc-switch I@T:MODE`` (autopilot-stub, swarm run) does that to vehicle I, T seconds
of simulated time after it began to fly on velocity setpoints (in the air, in GUIDED / OFFBOARD): for a swarm,
a few seconds before its law starts (it hovers on zero-velocity setpoints until every UAV is up). MODE is a
mode of the vehicle's autopilot as its ground stations name it (ArduPilot: LOITER, POSHOLD, BRAKE, LAND, RTL,
STABILIZE; PX4: AUTO.LOITER, AUTO.LAND, AUTO.RTL, POSCTL), or DISARM (the motor kill switch: disarmed in the
air, the vehicle drops where it is).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

DISARM = "DISARM"


@dataclass(frozen=True)
class RcSwitch:
    uav: int  # the vehicle, 1-based (its system id)
    at_s: float  # simulated seconds after its first velocity setpoint in the air
    mode: str  # a mode name of its autopilot, or DISARM


def parse(text: str) -> RcSwitch:
    """``I@T:MODE`` -> RcSwitch; ValueError with a one-line reason otherwise."""
    uav, _, rest = text.partition("@")
    at, _, mode = rest.partition(":")
    try:
        i, t = int(uav), float(at)
    except ValueError:
        i, t = 0, math.nan
    if i < 1 or not (math.isfinite(t) and t >= 0) or not mode.strip():
        raise ValueError(f"expected I@T:MODE (UAV number @ seconds : mode, e.g. 3@20:LOITER), got {text!r}")
    return RcSwitch(i, t, mode.strip().upper())

"""The pilot always wins: when a controller has let go of its vehicle for good.

A controller holds its vehicle from the moment it sees it in GUIDED (ArduPilot) / OFFBOARD (PX4), armed and in
the air: everything before that (asking for GUIDED, arming, the takeoff) is the controller's own doing and the
autopilot's answers to it. From then on the controller asks for no mode and no arming, so a heartbeat that
says another mode, or disarmed, means someone else did it: an RC pilot's mode switch, a ground station, the
autopilot's own failsafe. The controller then never commands the vehicle again (a pilot who took it must
not have to fight for it), and the swarm treats it as a vehicle that does not cooperate.

Pure: the controller feeds it what the newest HEARTBEAT says; no clock, no link.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

# ArduPilot Copter's custom modes (the names its ground stations show); PX4's main modes in bits 16-23 of
# custom_mode, AUTO's sub modes in bits 24-31.
COPTER_MODE_NAMES = {
    0: "STABILIZE",
    1: "ACRO",
    2: "ALT_HOLD",
    3: "AUTO",
    4: "GUIDED",
    5: "LOITER",
    6: "RTL",
    7: "CIRCLE",
    9: "LAND",
    16: "POSHOLD",
    17: "BRAKE",
    20: "GUIDED_NOGPS",
    21: "SMART_RTL",
}
COPTER_GUIDED = 4
PX4_MAIN_NAMES = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD", 7: "STABILIZED"}
PX4_AUTO_SUB_NAMES = {1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND", 8: "FOLLOW_TARGET"}
PX4_MAIN_OFFBOARD = 6
PX4_MAIN_AUTO = 4


class Reason(enum.StrEnum):
    PILOT_TAKEOVER = "pilot_takeover"  # the vehicle left GUIDED / OFFBOARD
    DISARMED = "disarmed"  # disarmed in flight (forced), or landed and disarmed by someone else


def is_guided(custom_mode: int, px4: bool) -> bool:
    """Is the vehicle in the mode a companion computer flies it in (GUIDED, OFFBOARD)?"""
    if px4:
        return (custom_mode >> 16) & 0xFF == PX4_MAIN_OFFBOARD
    return custom_mode == COPTER_GUIDED


def mode_name(custom_mode: int, px4: bool) -> str:
    """The mode as its autopilot's ground stations name it (the number where it is not known)."""
    if px4:
        main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        name = PX4_MAIN_NAMES.get(main, str(main))
        return f"{name}.{PX4_AUTO_SUB_NAMES.get(sub, str(sub))}" if main == PX4_MAIN_AUTO else name
    return COPTER_MODE_NAMES.get(custom_mode, str(custom_mode))


@dataclass(frozen=True)
class Custody:
    """Whether the controller holds its vehicle, and, once it has let go, why."""

    held: bool = False  # seen in GUIDED/OFFBOARD, armed and in the air: the controller flies it
    lost: Reason | None = None  # set once, never cleared: the controller has let go for good
    mode: str = ""  # the mode the vehicle was in when it was lost

    @property
    def commanding(self) -> bool:
        """May the controller send the vehicle anything that commands it (setpoints, modes, arming)?"""
        return self.lost is None


def watch(custody: Custody, *, custom_mode: int, armed: bool, airborne: bool, px4: bool) -> Custody:
    """The custody after one HEARTBEAT (``airborne``: the vehicle is at its altitude, as the controller judges
    it). Before the controller holds the vehicle nothing counts (the bring-up changes mode and arms); after it
    does, leaving GUIDED/OFFBOARD or being disarmed loses it. Disarmed wins when both happened (LAND ends
    disarmed: a takeover first, and so reported, if a heartbeat showed LAND before the touchdown)."""
    if custody.lost is not None:
        return custody
    guided = is_guided(custom_mode, px4)
    if not custody.held:
        return Custody(held=True) if guided and armed and airborne else custody
    if not armed:
        return Custody(held=True, lost=Reason.DISARMED, mode=mode_name(custom_mode, px4))
    if not guided:
        return Custody(held=True, lost=Reason.PILOT_TAKEOVER, mode=mode_name(custom_mode, px4))
    return custody

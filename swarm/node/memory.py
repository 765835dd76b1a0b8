"""In-memory transports for a controller under test: a peer bus and an autopilot, no socket, no process.

They stand behind the same protocols as the real adapters (swarm.node.transport), so a unit test drives the
whole :class:`~swarm.node.controller.Controller` on a :class:`~swarm.node.clock.FakeClock`. The peers are the
UDP endpoint minus its socket (encoded, decoded, screened and faulted as there). The autopilot is a small
copter of either dialect that answers the way ArduPilot and PX4 do where bring-up depends on it, flies its
velocity setpoints exactly (model (3)), and hands its telemetry to the real :class:`Telemetry` as pymavlink
messages, so that the controller reads it through the code it reads a real autopilot with.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

from swarm.core import frames
from swarm.mavlink.link import COPTER_MODES, PX4_MAIN_MODE_OFFBOARD, Telemetry, mavlink
from swarm.net.faults import LinkFaults
from swarm.node.clock import FakeClock
from swarm.node.transport import PeerEndpoint


class PeerBus:
    """The network between in-memory peers: every state sent reaches every other endpoint, in order, unless
    its sender is cut off (``cut``: a controller that fell silent, or whose network is down)."""

    def __init__(self) -> None:
        self.inboxes: dict[int, deque[bytes]] = {}
        self.cut: set[int] = set()

    def endpoint(
        self,
        uav: int,
        key: bytes | None = None,
        *,
        lockstep: bool = False,
        faults: LinkFaults | None = None,
        seed: int = 0,
    ) -> MemoryPeers:
        self.inboxes[uav] = deque()
        return MemoryPeers(self, uav, key, faults=faults, seed=seed, lockstep=lockstep)


class MemoryPeers(PeerEndpoint):
    """One UAV's endpoint on a :class:`PeerBus`."""

    def __init__(
        self,
        bus: PeerBus,
        uav: int,
        key: bytes | None,
        *,
        faults: LinkFaults | None = None,
        seed: int = 0,
        lockstep: bool = False,
    ) -> None:
        super().__init__(key, faults=faults, seed=seed, own=uav, lockstep=lockstep)
        self.bus = bus

    def _send_datagram(self, data: bytes) -> None:
        if self.own in self.bus.cut:
            return
        for uav, inbox in self.bus.inboxes.items():
            if uav != self.own and uav not in self.bus.cut:
                inbox.append(data)

    def _datagrams(self) -> Iterator[bytes]:
        inbox = self.bus.inboxes[self.own]
        while inbox:
            yield inbox.popleft()


# The dialects' setpoint timeout parameters at their defaults (GUID_TIMEOUT, COM_OF_LOSS_T).
_TIMEOUT_PARAM = {False: ("GUID_TIMEOUT", 3.0), True: ("COM_OF_LOSS_T", 1.0)}
_HEARTBEAT_PERIOD_S = 1.0
_TAKEOFF_CLIMB_M_S = 2.0  # ArduPilot's climb after NAV_TAKEOFF (WPNAV_SPEED_UP is 2.5 m/s; close enough)
_PX4_OFFBOARD_AFTER_S = 1.0  # PX4 takes OFFBOARD only after setpoints for this long


@dataclass
class MemoryAutopilot:
    """An autopilot in memory: one copter at the valley point ``start``, on the ground, disarmed, prearm
    checks passing. Its clock (``time_boot_ms``) ticks one period at a time: on the clock passed in every
    ``period_s``, and in lockstep at once when a setpoint answers the current step, as the stub does.

    ``online`` False cuts the link both ways (nothing arrives, nothing sent gets through), while the vehicle
    flies on its last setpoint until its setpoint timeout brakes it, as a real one does."""

    clock: FakeClock
    site: frames.Site
    start: tuple[float, float]  # valley frame, metres
    px4: bool = False
    period_s: float = 0.5
    lockstep: bool = False
    system_id: int = 1
    online: bool = True
    telemetry: Telemetry = field(default_factory=Telemetry)
    step: int = 0
    north_m: float = 0.0
    east_m: float = 0.0
    alt_m: float = 0.0
    vel_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_rad: float = 0.0
    armed: bool = False
    custom_mode: int = 0
    takeoff_alt_m: float | None = None
    sent: list[str] = field(default_factory=list)  # what the controller sent that got through, by kind
    _inbox: deque[Any] = field(default_factory=deque)
    _stepped_s: float = 0.0
    _heartbeat_s: float = -math.inf
    _setpoint_s: float | None = None  # when the last setpoint came (its timeout runs from there)
    _streamed_since_s: float | None = None  # PX4: when the setpoint stream began
    _answered: bool = False

    def __post_init__(self) -> None:
        self._encoder = mavlink.MAVLink(None, srcSystem=self.system_id, srcComponent=1)
        self._parser = mavlink.MAVLink(None)
        n, e = frames.valley_to_ned(self.site, self.start[0], self.start[1])
        self.north_m, self.east_m = float(n), float(e)
        self._stepped_s = self.clock.now()
        self._burst()

    # -- the vehicle -----------------------------------------------------------------------------

    @property
    def time_boot_ms(self) -> int:
        return round(self.step * self.period_s * 1000.0)

    def advance(self, now_s: float) -> None:
        """Fly on to ``now_s`` (poll does; a test does for a vehicle whose controller is frozen)."""
        while (self.lockstep and self._answered) or now_s >= self._stepped_s + self.period_s:
            self._answered = False
            self._stepped_s = now_s if self.lockstep else self._stepped_s + self.period_s
            timeout_s = _TIMEOUT_PARAM[self.px4][1]
            if self._setpoint_s is not None and now_s - self._setpoint_s > timeout_s:
                self.vel_ned_m_s = (0.0, 0.0, 0.0)  # no setpoint for its timeout: it brakes and holds
            self.step += 1
            if self.armed:
                vn, ve, vd = self.vel_ned_m_s
                self.north_m += vn * self.period_s
                self.east_m += ve * self.period_s
                if self.takeoff_alt_m is not None and self.alt_m < self.takeoff_alt_m:
                    self.alt_m = min(self.takeoff_alt_m, self.alt_m + _TAKEOFF_CLIMB_M_S * self.period_s)
                else:
                    self.alt_m = max(0.0, self.alt_m - vd * self.period_s)
            self._burst()

    def _burst(self) -> None:
        """One period's telemetry, the position last (as the stub and ArduPilot send it)."""
        now_s = self.clock.now()
        if now_s - self._heartbeat_s >= _HEARTBEAT_PERIOD_S:
            self._heartbeat_s = now_s
            base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED * self.armed)
            autopilot = mavlink.MAV_AUTOPILOT_PX4 if self.px4 else mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
            self._queue(
                mavlink.MAVLink_heartbeat_message(
                    mavlink.MAV_TYPE_QUADROTOR, autopilot, base, self.custom_mode, mavlink.MAV_STATE_ACTIVE, 3
                )
            )
            prearm = mavlink.MAV_SYS_STATUS_PREARM_CHECK
            self._queue(mavlink.MAVLink_sys_status_message(prearm, prearm, prearm, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0))
        t = self.time_boot_ms
        vn, ve, vd = self.vel_ned_m_s
        self._queue(mavlink.MAVLink_attitude_message(t, 0.0, 0.0, self.yaw_rad, 0.0, 0.0, 0.0))
        lat, lon = frames.ned_to_geodetic(self.site, self.north_m, self.east_m)
        self._queue(
            mavlink.MAVLink_global_position_int_message(
                t,
                round(float(lat) * 1e7),
                round(float(lon) * 1e7),
                round(self.alt_m * 1000.0),
                round(self.alt_m * 1000.0),
                round(vn * 100.0),
                round(ve * 100.0),
                round(vd * 100.0),
                round(math.degrees(self.yaw_rad) % 360.0 * 100.0),
            )
        )

    def _queue(self, msg: Any) -> None:
        if self.online:
            # Encoded and decoded, as it would cross a real link: a field out of its range fails here.
            (got,) = self._parser.parse_buffer(msg.pack(self._encoder))
            self._inbox.append(got)

    def _ack(self, command: int, result: int = mavlink.MAV_RESULT_ACCEPTED) -> None:
        self._queue(mavlink.MAVLink_command_ack_message(command, result))

    def _param_value(self, name: str, value: float) -> None:
        self._queue(mavlink.MAVLink_param_value_message(name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32, 1, 0))

    def _took(self, kind: str) -> bool:
        """Whether what the controller sent got through (recorded if it did)."""
        if self.online:
            self.sent.append(kind)
        return self.online

    # -- the transport (swarm.node.transport.AutopilotTransport) ---------------------------------------

    def fileno(self) -> int | None:
        return None

    def poll(self, now_s: float) -> int:
        self.advance(now_s)
        self.clock.wake_at(self._stepped_s + self.period_s)  # a controller asleep wakes for the next burst
        ours = 0
        while self._inbox:
            msg = self._inbox.popleft()
            if self.telemetry.system_id is None:
                self.telemetry.system_id = self.system_id
            self.telemetry.ingest(msg, now_s)
            ours += 1
        return ours

    def heartbeat(self) -> None:
        self._took("heartbeat")

    def timesync(self, now_s: float) -> int:
        stamp_ns = round(now_s * 1e9)
        self.telemetry.timesync_asked.append(stamp_ns)
        if self._took("timesync"):
            self._queue(mavlink.MAVLink_timesync_message(self.time_boot_ms * 1_000_000, stamp_ns))
        return stamp_ns

    def param_read(self, name: str) -> None:
        param, default = _TIMEOUT_PARAM[self.px4]
        if self._took("param_read") and name == param:
            self._param_value(name, default)

    def param_set(self, name: str, value: float) -> None:
        self.telemetry.params.pop(name, None)
        if self._took("param_set"):
            self._param_value(name, value)

    def request_interval(self, message_id: int, interval_s: float) -> None:
        self.telemetry.acks.pop(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, None)
        if self._took("request_interval"):
            self._ack(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL)

    def set_mode(self, custom_mode: int, custom_sub_mode: int = 0) -> None:
        self.telemetry.acks.pop(mavlink.MAV_CMD_DO_SET_MODE, None)
        if not self._took("set_mode"):
            return
        if self.px4:
            streamed = self._streamed_since_s is not None
            if custom_mode == PX4_MAIN_MODE_OFFBOARD and not (
                streamed and self.clock.now() - (self._streamed_since_s or 0.0) > _PX4_OFFBOARD_AFTER_S
            ):
                self._ack(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_RESULT_DENIED)  # not enough setpoints yet
                return
            self.custom_mode = (custom_mode << 16) | (custom_sub_mode << 24)
        else:
            self.custom_mode = custom_mode
        self._heartbeat_s = -math.inf  # the new mode shows in the next burst's HEARTBEAT
        self._ack(mavlink.MAV_CMD_DO_SET_MODE)

    def arm(self) -> None:
        self.telemetry.acks.pop(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, None)
        if not self._took("arm"):
            return
        guided = self.custom_mode == COPTER_MODES["GUIDED"] if not self.px4 else self._offboard
        self.armed = self.armed or guided
        self._heartbeat_s = -math.inf
        self._ack(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0 if guided else mavlink.MAV_RESULT_DENIED)

    @property
    def _offboard(self) -> bool:
        return (self.custom_mode >> 16) & 0xFF == PX4_MAIN_MODE_OFFBOARD

    def takeoff(self, altitude_m: float) -> None:
        self.telemetry.acks.pop(mavlink.MAV_CMD_NAV_TAKEOFF, None)
        if not self._took("takeoff"):
            return
        if self.armed and not self.px4:
            self.takeoff_alt_m = altitude_m
        self._ack(mavlink.MAV_CMD_NAV_TAKEOFF, 0 if self.armed else mavlink.MAV_RESULT_DENIED)

    def velocity(self, vel_ned_m_s: tuple[float, float, float], yaw_rad: float, time_boot_ms: int) -> None:
        if not self._took("velocity"):
            return
        now_s = self.clock.now()
        if self._streamed_since_s is None:
            self._streamed_since_s = now_s
        self._setpoint_s = now_s
        self.vel_ned_m_s = vel_ned_m_s
        self.yaw_rad = yaw_rad
        if self.takeoff_alt_m is not None and self.alt_m < self.takeoff_alt_m:
            self.takeoff_alt_m = None  # a setpoint ends ArduPilot's takeoff, as on the real one
        if time_boot_ms == self.time_boot_ms:
            self._answered = True

    def flush_log(self) -> None:
        pass

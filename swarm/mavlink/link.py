"""The MAVLink side of a controller: a telemetry cache (pure) and a thin adapter over pymavlink.

:class:`Telemetry` keeps the newest of each message a controller needs from its autopilot, with the
receive time passed in; it never touches a socket. :class:`MavLink` owns the pymavlink connection (any
URL pymavlink accepts: ``udpin:``, ``udpout:``, ``tcp:``, a serial device), filters messages to the one
vehicle it flies, feeds them to the cache, writes a ``.tlog`` and sends what the controller asks.
Nothing here assumes the autopilot stub: it speaks to ArduPilot Copter and PX4 as they are.

With a signing key, pymavlink signs every frame sent (MAVLink 2 signing), and only frames with a valid
signature are taken: unsigned, wrongly signed, replayed and stale ones are dropped and counted
(``signing_unsigned`` ...; their sum ``signing_rejected``). The check is swarm.net.signing's, not pymavlink's:
pymavlink records a stream's timestamp before it checks the signature, so one forged frame could make every
genuine one look replayed.
"""

from __future__ import annotations

import contextlib
import math
import struct
import sys
import time
from collections import Counter, deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v10 import ardupilotmega as mavlink1
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from swarm.mavlink import messages
from swarm.mavlink.messages import VELOCITY_YAW_MASK
from swarm.mavlink.timesync import TimeSync
from swarm.net.signing import Verifier, timestamp_now

__all__ = ["COPTER_MODES", "VELOCITY_YAW_MASK", "WANTED", "MavLink", "Telemetry", "connection", "mavlink"]

# The message definitions, MAVLink 2's (SETUP_SIGNING, the extensions), whatever the environment says.
DIALECTS = {1: mavlink1, 2: mavlink}

COPTER_MODES = {"STABILIZE": 0, "GUIDED": 4, "LOITER": 5, "RTL": 6, "LAND": 9, "BRAKE": 17}
PX4_MAIN_MODE_OFFBOARD = 6

# What the controller asks its autopilot to stream (message id -> why); real autopilots stream little unasked.
WANTED = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: "mode and armed state every step: a pilot's takeover is seen at once",
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: "position in the shared (geodetic) frame",
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: "position (float metres) and velocity",
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: "where the local frame sits on the Earth",
    mavlink.MAVLINK_MSG_ID_ATTITUDE: "yaw",
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: "prearm checks",
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: "landed state",
    mavlink.MAVLINK_MSG_ID_DISTANCE_SENSOR: "the barrier sensor's beams",
    mavlink.MAVLINK_MSG_ID_ADSB_VEHICLE: "nearby vehicles",
}
# Asked for once a second: SYSTEM_TIME pairs the autopilot's boot clock with GPS time (the clock the swarm
# stamps its states on); the pairing changes only with drift.
WANTED_EACH_SECOND = {mavlink.MAVLINK_MSG_ID_SYSTEM_TIME: "GPS time against time since boot"}
# SYSTEM_TIME.time_unix_usec before this (September 2001) is not GPS time: ArduPilot sends 0 without a fix,
# other autopilots their time since boot or a build date.
MIN_GPS_UNIX_US = 1_000_000_000_000_000


@dataclass(frozen=True)
class BeamReading:
    beam_id: int
    yaw_offset_rad: float  # clockwise from the vehicle's nose, as MAVLink orientations are
    distance_m: float | None  # None: nothing within range
    max_m: float
    time_boot_ms: int


@dataclass(frozen=True)
class Traffic:
    icao: int
    lat_deg: float
    lon_deg: float
    received_s: float
    position_seq: int  # our vehicle's position reports before it; the current burst's traffic has seq - 1
    speed_m_s: float = math.nan  # horizontal speed, when the report has a valid one
    yaw_rad: float = math.nan  # its course over ground, clockwise from north, when the report has a valid one


def beam_yaw_offset(orientation: int, quaternion: Any) -> float | None:
    """The beam's direction clockwise from the nose, from MAV_SENSOR_ROTATION (YAW_0..YAW_315 are
    0..7, 45 degrees apart) or CUSTOM (100) with the quaternion extension (w, x, y, z)."""
    if 0 <= orientation <= 7:
        return orientation * math.pi / 4
    if orientation == mavlink.MAV_SENSOR_ROTATION_CUSTOM and quaternion is not None and len(quaternion) == 4:
        w, x, y, z = (float(q) for q in quaternion)
        if not all(math.isfinite(v) for v in (w, x, y, z)) or (w, x, y, z) == (0.0, 0.0, 0.0, 0.0):
            return None
        return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return None


@dataclass
class Telemetry:
    """The newest state of one vehicle, as its autopilot reported it."""

    system_id: int | None = None
    autopilot: int | None = None
    base_mode: int = 0
    custom_mode: int = 0
    heartbeat_s: float | None = None  # when the last autopilot HEARTBEAT arrived
    armable: bool = False
    landed_state: int = 0
    position_time_ms: int | None = None
    position_received_s: float | None = None  # when the last GLOBAL_POSITION_INT arrived (controller clock)
    lat_deg: float = math.nan
    lon_deg: float = math.nan
    relative_alt_m: float = math.nan
    vel_ned_m_s: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    # GLOBAL_POSITION_INT's velocity (cm/s): it comes with the position, when LOCAL_POSITION_NED's is lost
    position_vel_ned_m_s: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    local_ned_m: tuple[float, float] = (math.nan, math.nan)  # LOCAL_POSITION_NED x (north), y (east)
    local_time_ms: int | None = None
    home: tuple[float, float, float, float] | None = None  # lat_deg, lon_deg, local north_m, local east_m
    position_seq: int = 0  # GLOBAL_POSITION_INT reports so far: ages what came with each burst
    yaw_rad: float = math.nan
    # The last few ATTITUDEs (time_boot_ms, yaw, yaw rate): a beam is turned by the yaw of its own time, and a
    # burst's messages may come in any order.
    yaws: deque[tuple[int, float, float]] = field(default_factory=lambda: deque(maxlen=8))
    beams: dict[int, BeamReading] = field(default_factory=dict)
    traffic: dict[int, Traffic] = field(default_factory=dict)
    acks: dict[int, int] = field(default_factory=dict)  # command id -> last MAV_RESULT
    params: dict[str, float] = field(default_factory=dict)  # PARAM_VALUEs seen, by name

    def yaw_at(self, time_ms: int, within_ms: float) -> float | None:
        """The yaw at ``time_ms``: an ATTITUDE of that time, else the nearest one within ``within_ms`` carried
        on at its yaw rate; None if none is that near."""
        best: tuple[int, float, float] | None = None
        for t, yaw, rate in self.yaws:
            if abs(t - time_ms) <= within_ms and (best is None or abs(t - time_ms) < abs(best[0] - time_ms)):
                best = (t, yaw, rate)
        if best is None:
            return None
        t, yaw, rate = best
        return yaw + rate * (time_ms - t) / 1000.0 if math.isfinite(rate) else yaw

    timesync: TimeSync = field(default_factory=TimeSync)  # the autopilot's boot clock on ours (TIMESYNC)
    gps_offset_us: int | None = None  # GPS time - time since boot (SYSTEM_TIME), None without GPS time
    timesync_asked: deque[int] = field(default_factory=lambda: deque(maxlen=8))  # our requests' ts1 (ns)
    statustext: str = ""  # the autopilot's last STATUSTEXT (why a mode changed, a failsafe, a refusal)
    counts: Counter[str] = field(default_factory=Counter)

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def is_px4(self) -> bool:
        return self.autopilot is not None and self.autopilot == int(mavlink.MAV_AUTOPILOT_PX4)

    def ingest(self, msg: Any, now_s: float) -> None:
        """Take one decoded message (already filtered to our vehicle)."""
        kind = msg.get_type()
        self.counts[kind] += 1
        if kind == "HEARTBEAT":
            self.autopilot, self.base_mode, self.custom_mode = msg.autopilot, msg.base_mode, msg.custom_mode
            self.heartbeat_s = now_s
        elif kind == "GLOBAL_POSITION_INT":
            self.position_seq += 1
            self.position_time_ms = int(msg.time_boot_ms)
            self.position_received_s = now_s
            self.timesync = self.timesync.seen(msg.time_boot_ms / 1000.0, now_s)
            self.lat_deg, self.lon_deg = msg.lat * 1e-7, msg.lon * 1e-7
            self.relative_alt_m = msg.relative_alt * 1e-3
            self.position_vel_ned_m_s = (msg.vx / 100.0, msg.vy / 100.0, msg.vz / 100.0)
            if int(msg.hdg) != 65535:
                # The heading that came with the position (ArduPilot and PX4 put the yaw there, in cdeg): the
                # ring can be placed when the burst's ATTITUDE is lost.
                self.yaws.append((int(msg.time_boot_ms), math.radians(int(msg.hdg) / 100.0), math.nan))
        elif kind == "LOCAL_POSITION_NED":
            self.vel_ned_m_s = (float(msg.vx), float(msg.vy), float(msg.vz))
            self.local_ned_m = (float(msg.x), float(msg.y))
            self.local_time_ms = int(msg.time_boot_ms)
        elif kind == "HOME_POSITION":
            if msg.latitude or msg.longitude:
                self.home = (msg.latitude * 1e-7, msg.longitude * 1e-7, float(msg.x), float(msg.y))
        elif kind == "ATTITUDE":
            self.yaw_rad = float(msg.yaw)
            self.yaws.append((int(msg.time_boot_ms), float(msg.yaw), float(msg.yawspeed)))
        elif kind == "SYS_STATUS":
            prearm = mavlink.MAV_SYS_STATUS_PREARM_CHECK
            self.armable = bool(msg.onboard_control_sensors_health & prearm) or not (
                msg.onboard_control_sensors_present & prearm
            )
        elif kind == "EXTENDED_SYS_STATE":
            self.landed_state = int(msg.landed_state)
        elif kind == "DISTANCE_SENSOR":
            offset = beam_yaw_offset(int(msg.orientation), getattr(msg, "quaternion", None))
            if offset is None or msg.max_distance == 0:
                self.counts["beam_unusable"] += 1
                return
            # A reading beyond max_distance (or below min_distance) means "nothing within range".
            cm = int(msg.current_distance)
            hit = None if cm > msg.max_distance or cm < msg.min_distance else cm / 100.0
            self.beams[int(msg.id)] = BeamReading(
                int(msg.id), offset, hit, msg.max_distance / 100.0, int(msg.time_boot_ms)
            )
        elif kind == "ADSB_VEHICLE":
            if msg.flags & mavlink.ADSB_FLAGS_VALID_COORDS:
                self.traffic[int(msg.ICAO_address)] = Traffic(
                    int(msg.ICAO_address),
                    msg.lat * 1e-7,
                    msg.lon * 1e-7,
                    now_s,
                    self.position_seq,
                    msg.hor_velocity / 100.0 if msg.flags & mavlink.ADSB_FLAGS_VALID_VELOCITY else math.nan,
                    math.radians(msg.heading / 100.0) if msg.flags & mavlink.ADSB_FLAGS_VALID_HEADING else math.nan,
                )
        elif kind == "SYSTEM_TIME":
            unix_us = int(msg.time_unix_usec)
            self.gps_offset_us = unix_us - int(msg.time_boot_ms) * 1000 if unix_us >= MIN_GPS_UNIX_US else None
        elif kind == "TIMESYNC":
            # An answer to ours carries our send time in ts1 and the autopilot's boot clock (ns) in tc1; tc1 = 0
            # is the autopilot's own request (PX4 and ArduPilot sync with a companion computer too): not ours.
            if msg.tc1 != 0:
                if int(msg.ts1) not in self.timesync_asked:
                    self.counts["timesync_not_ours"] += 1  # another client's request answered on this link
                    return
                self.timesync_asked.remove(int(msg.ts1))
                before = self.timesync.rejected
                self.timesync = self.timesync.add(msg.ts1 * 1e-9, msg.tc1 * 1e-9, now_s)
                if self.timesync.rejected != before:
                    self.counts["timesync_rejected"] += 1
        elif kind == "COMMAND_ACK":
            self.acks[int(msg.command)] = int(msg.result)
        elif kind == "PARAM_VALUE":
            value = float(msg.param_value)
            if math.isfinite(value):
                self.params[str(msg.param_id).rstrip("\x00")] = value
        elif kind == "STATUSTEXT":
            self.statustext = str(msg.text)[:50]

    def ring_complete(self, time_ms: int) -> bool:
        """Every beam seen so far has a reading of the same time as the position (lockstep)."""
        return bool(self.beams) and all(b.time_boot_ms == time_ms for b in self.beams.values())


def connection(url: str, *, mavlink_version: int = 2, **options: Any) -> Any:
    """A pymavlink connection (any URL and option of ``mavutil.mavlink_connection``, a .tlog included) that
    speaks MAVLink ``mavlink_version`` (1 or 2). pymavlink chooses the protocol from the MAVLINK20 environment
    variable when it is imported and builds each connection's encoder from that choice; here the caller
    chooses, per connection, and nothing reads or sets the variable (pymavlink still moves a version 1
    connection to 2 by itself when a MAVLink 2 frame arrives, as it always does)."""
    dialect = DIALECTS[mavlink_version]
    conn = mavutil.mavlink_connection(url, dialect="ardupilotmega", **options)
    if conn.WIRE_PROTOCOL_VERSION != dialect.WIRE_PROTOCOL_VERSION:
        robust = conn.mav.robust_parsing
        conn.mav = dialect.MAVLink(conn, srcSystem=conn.source_system, srcComponent=conn.source_component)
        conn.mav.robust_parsing = robust
        conn.WIRE_PROTOCOL_VERSION = dialect.WIRE_PROTOCOL_VERSION
    return conn


class MavLink:
    """One controller's link to its autopilot."""

    def __init__(
        self,
        url: str,
        *,
        baud: int = 57600,
        source_system: int = 255,
        source_component: int = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER,
        target_system: int | None = None,
        tlog: Path | None = None,
        signing_key: bytes | None = None,
        mavlink_version: int = 2,  # MAVLink 2 signs and carries the extensions this controller reads
    ) -> None:
        self.url = url
        self.conn = connection(
            url,
            mavlink_version=mavlink_version,
            baud=baud,
            source_system=source_system,
            source_component=source_component,
            autoreconnect=True,
        )
        self.telemetry = Telemetry(system_id=target_system)
        self._tlog = open(tlog, "ab") if tlog else None  # noqa: SIM115  # closed in close()
        self.tlog_error: str | None = None  # why the .tlog stopped being written, if it did
        self.verifier: Verifier | None = None
        if signing_key is not None:
            # pymavlink signs what we send; what arrives is checked by our verifier in poll(), so pymavlink
            # must let every frame through to it (its own check can be turned against the real autopilot).
            # Unsigned frames are not allowed: the verifier rejects them.
            self.verifier = Verifier(signing_key, timestamp_now())
            self.conn.setup_signing(signing_key, sign_outgoing=True, allow_unsigned_callback=_pass_to_verifier)

    def fileno(self) -> int | None:
        fd = getattr(self.conn, "fd", None)
        return fd if isinstance(fd, int) and fd >= 0 else None

    def poll(self, now_s: float, limit: int = 10_000) -> int:
        """Read every message waiting (non-blocking); return how many were ours."""
        ours = 0
        t = self.telemetry
        for _ in range(limit):
            try:
                msg = self.conn.recv_msg()
            except (OSError, ValueError, TypeError, IndexError) as exc:  # a broken frame must not stop us
                t.counts["recv_error"] += 1
                t.counts[f"recv_error:{type(exc).__name__}"] += 1
                continue
            if msg is None:
                break
            kind = msg.get_type()
            if kind == "BAD_DATA":
                t.counts["bad_data"] += 1
                continue
            if self.verifier is not None:
                reason = self.verifier.check(bytes(msg.get_msgbuf()))
                if reason is not None:
                    t.counts[f"signing_{reason}"] += 1
                    t.counts["signing_rejected"] += 1
                    continue
            src = msg.get_srcSystem()
            if t.system_id is None:
                # Our vehicle is the first autopilot that sends a HEARTBEAT (not a GCS, not us).
                if kind != "HEARTBEAT" or msg.type == mavlink.MAV_TYPE_GCS or msg.get_srcComponent() != 1:
                    continue
                t.system_id = src
            if src != t.system_id or msg.get_srcComponent() not in (1, mavlink.MAV_COMP_ID_AUTOPILOT1):
                t.counts["other_system"] += 1
                continue
            if self._tlog is not None:
                self._log(_tlog_record(msg))
            try:
                t.ingest(msg, now_s)
            except (ValueError, TypeError, AttributeError, IndexError, OverflowError):
                t.counts["bad_field"] += 1  # a well-framed message with nonsense in it: drop it, go on
                continue
            ours += 1
        return ours

    # -- sending ---------------------------------------------------------------------------------

    @property
    def target(self) -> int:
        return self.telemetry.system_id or 1

    def heartbeat(self) -> None:
        if self.verifier is not None:
            # Once a second: signing timestamps follow the wall clock, not only one tick per frame sent, or an
            # autopilot that reboots would take this link's frames for stale ones.
            now = timestamp_now()
            sign = self.conn.mav.signing
            sign.timestamp = max(int(sign.timestamp), now)
            self.verifier.timestamp = max(self.verifier.timestamp, now)
        self.conn.mav.send(messages.heartbeat())

    def command(self, command: int, *params: float) -> None:
        self.send_command(messages.command_long(self.target, command, *params))

    def send_command(self, msg: Any) -> None:
        """A COMMAND_LONG (built by swarm.mavlink.messages): its last acknowledgement is forgotten first, so the
        next COMMAND_ACK of that command is this one's."""
        self.telemetry.acks.pop(msg.command, None)
        self.conn.mav.send(msg)

    def timesync(self, now_s: float) -> int:
        """A TIMESYNC request stamped with the controller's clock (its stamp, ns, returned); the answer feeds
        ``telemetry.timesync``."""
        stamp_ns = round(now_s * 1e9)
        self.telemetry.timesync_asked.append(stamp_ns)
        self.conn.mav.send(messages.timesync(stamp_ns))
        return stamp_ns

    def param_read(self, name: str) -> None:
        """PARAM_REQUEST_READ by name; the PARAM_VALUE answer lands in ``telemetry.params``."""
        self.conn.mav.send(messages.param_request_read(self.target, name))

    def param_set(self, name: str, value: float) -> None:
        """PARAM_SET of a REAL32 parameter; the autopilot answers with the value it took (PARAM_VALUE)."""
        self.telemetry.params.pop(name, None)
        self.conn.mav.send(messages.param_set(self.target, name, value))

    def request_interval(self, message_id: int, interval_s: float) -> None:
        self.send_command(messages.set_message_interval(self.target, message_id, interval_s))

    def set_mode(self, custom_mode: int, custom_sub_mode: int = 0) -> None:
        self.send_command(messages.set_mode(self.target, custom_mode, custom_sub_mode))

    def arm(self) -> None:
        self.send_command(messages.arm(self.target))

    def takeoff(self, altitude_m: float) -> None:
        self.send_command(messages.takeoff(self.target, altitude_m))

    def velocity(self, vel_ned_m_s: tuple[float, float, float], yaw_rad: float, time_boot_ms: int) -> None:
        """A velocity + yaw setpoint in LOCAL_NED (messages.velocity_setpoint)."""
        self.conn.mav.send(messages.velocity_setpoint(self.target, vel_ned_m_s, yaw_rad, time_boot_ms))

    def _log(self, record: bytes) -> None:
        assert self._tlog is not None
        try:
            self._tlog.write(record)
        except OSError as exc:
            self._lose_log(exc)

    def _lose_log(self, exc: OSError) -> None:
        """The .tlog cannot be written (a full disk): it keeps what it has and we fly on without it: the
        record is not worth the vehicle."""
        self.tlog_error = f"{exc.strerror or exc}"
        tlog, self._tlog = self._tlog, None
        if tlog is not None:
            with contextlib.suppress(OSError):
                tlog.close()
        with contextlib.suppress(OSError):
            print(f"warning: the .tlog is no longer written: {self.tlog_error}", file=sys.stderr)

    def flush_log(self) -> None:
        if self._tlog is not None:
            try:
                self._tlog.flush()
            except OSError as exc:
                self._lose_log(exc)

    def close(self) -> None:
        self.flush_log()
        if self._tlog is not None:
            with contextlib.suppress(OSError):
                self._tlog.close()
            self._tlog = None
        self.conn.close()


def _pass_to_verifier(mav: Any, msg_id: int) -> bool:
    """pymavlink's allow_unsigned_callback: everything reaches MavLink.poll, whose verifier decides."""
    return True


def _tlog_record(msg: Any) -> bytes:
    """One .tlog record: a big-endian microsecond timestamp, then the raw frame (as mavlogdump reads)."""
    return struct.pack(">Q", int(time.time() * 1e6)) + bytes(msg.get_msgbuf())

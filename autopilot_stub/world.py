"""The world: the valley of a mission, every vehicle, the clock and the ground-truth record.

:class:`World` is synchronous and knows no sockets and no wall clock: bytes come in through
:meth:`World.receive`, MAVLink frames go out through the ``send(vehicle, link, frames)`` callback it is
given, and simulated time advances only when :meth:`World.advance` is called. :class:`Scheduler` decides
when to call it from the wall time it is passed:

- **real time** (``lockstep=False``): fine ticks of ``tick_us`` (the period T cut into equal ticks of at
  most 50 ms, so step boundaries fall on ticks) paced at ``speedup`` x real time. When the process cannot
  keep up it runs as fast as it can (simulated time then lags; ``overruns`` counts it);
- **lockstep**: while no vehicle is lockstepped (boot, EKF warm-up, arming, takeoff) the same fine ticks
  paced at ``speedup`` (the bring-up pace, default 5x there). A vehicle is lockstepped from its first
  accepted velocity setpoint (GUIDED, in the air; PX4: OFFBOARD, on the ground too) until it leaves
  GUIDED, lands, is disarmed or its setpoints time out (GUID_TIMEOUT; PX4: COM_OF_LOSS_T). PX4's
  setpoints before OFFBOARD do not lockstep: the world runs paced then (and while it steps whole steps
  for another vehicle, a setpoint every step counts as PX4's stream). While any vehicle is
  lockstepped, the world stops at every step boundary t_k (k T) and integrates the whole step k -> k+1
  at once (``dt = T``, model (3) exactly) as soon as every lockstepped vehicle has received a
  SET_POSITION_TARGET_LOCAL_NED whose ``time_boot_ms`` is >= t_k in ms, or when
  ``lockstep_timeout_s`` of wall time has passed (counted: ``lockstep_timeouts``, and a
  ``lockstep_timeout`` event naming the vehicles that were late; they fly their last setpoint). A vehicle
  whose first setpoint comes between two boundaries (the bring-up runs paced) flies as before until the next
  one, so its first lockstep step is a whole one however the wall clock timed that setpoint. While a
  vehicle is armed on the ground, lockstep steps are paced at ``speedup`` too: DISARM_DELAY (10 s) must
  not disarm it in the wall-clock second a controller written for real time takes to send its takeoff.

After every advance the world sends each link the telemetry due on it; rates are in simulated time and
aligned to multiples of their interval, so everything asked at the period T goes out once per step,
stamped ``time_boot_ms`` = t_k. HEARTBEAT also goes out at least once per wall second, so a ground
station's link stays up while the world waits. At every step boundary the world records every
vehicle's state and judges collisions (:mod:`autopilot_stub.truth`).
"""

from __future__ import annotations

import math
import struct
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import numpy.typing as npt
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot_stub import sensors
from autopilot_stub.codec import Decoder, DistanceSensorPacker, malformed, signing_rejected
from autopilot_stub.rc import RcSwitch
from autopilot_stub.truth import CollisionTracker, TruthLog
from autopilot_stub.vehicle import HOME_AMSL_M, PERSONALITIES, PX4_STREAM_GAP_US, US, Physical, Pose, Vehicle
from swarm.core import dynamics, frames, gps
from swarm.core.geometry import pairs_within, wrap
from swarm.core.wind import Wind, seed_sequence
from swarm.mission.loader import Mission
from swarm.net.signing import timestamp_now

FloatArray = npt.NDArray[np.float64]
M = mavlink

MAX_TICK_US = 50_000
# With `extreme_border_range: unlimited`, UAVs 1 and n see their own border this far (the largest
# distance DISTANCE_SENSOR's uint16 centimetres can carry, leaving max + 1 for "nothing").
UNLIMITED_RANGE_M = 655.0
DISTANCE_SENSOR_ID = M.MAVLINK_MSG_ID_DISTANCE_SENSOR
ADSB_ID = M.MAVLINK_MSG_ID_ADSB_VEHICLE
ADSB_FLAGS = (
    M.ADSB_FLAGS_VALID_COORDS
    | M.ADSB_FLAGS_VALID_ALTITUDE
    | M.ADSB_FLAGS_VALID_HEADING
    | M.ADSB_FLAGS_VALID_VELOCITY
    | M.ADSB_FLAGS_VALID_CALLSIGN
    | M.ADSB_FLAGS_SIMULATED
)

Send = Callable[[int, int, list[bytes]], None]


def tick_for(period_us: int) -> int:
    """The fine tick: the period cut into the fewest equal whole-microsecond ticks of at most 50 ms."""
    k = max(1, math.ceil(period_us / MAX_TICK_US))
    while period_us % k:
        k += 1
    return period_us // k


@dataclass(frozen=True)
class WorldConfig:
    vehicles: int
    params: dict[str, float]
    boot_unix_us: int = 0  # SYSTEM_TIME.time_unix_usec = this + simulated time
    lockstep: bool = True  # only for the events log: lockstep_join / lockstep_leave mean nothing otherwise
    autopilot: str = "ardupilot"  # the vehicles' personality: "ardupilot" or "px4"
    wind: Wind | None = None  # None or inactive: no wind
    wind_seed: int = 0
    gps_seed: int | None = None  # the seed of the GPS noise; None: the mission's faults.seed
    signing_key: bytes | None = None  # MAVLink 2 signing: sign everything sent, accept only signed frames
    rc_switches: tuple[RcSwitch, ...] = ()  # the pilots' RC stand-in (autopilot_stub.rc), each done once


class World:
    def __init__(self, mission: Mission, config: WorldConfig, send: Send, truth: TruthLog | None = None) -> None:
        n = config.vehicles
        if not 1 <= n <= mission.n:
            raise ValueError(f"vehicles: expected 1 to {mission.n} (the mission's UAVs), got {n}")
        self.mission = mission
        self.site = mission.site
        self.n = n
        self.lockstep = config.lockstep
        self.send = send
        self.truth = truth or TruthLog(None, None)
        self.period_us = round(mission.period_s * US)
        self.tick_us = tick_for(self.period_us)
        self.now_us = 0
        self.counters: Counter[str] = Counter()
        self.beams = mission.beams
        starts = mission.uavs[:n]
        personality = PERSONALITIES[config.autopilot]
        self.vehicles = [
            Vehicle(
                index=i,
                site=self.site,
                launch_x_m=s.x_m,
                launch_y_m=s.y_m,
                launch_heading_rad=s.heading_rad,
                beams=self.beams,
                boot_unix_us=config.boot_unix_us,
                param_values=config.params,
                personality=personality,
            )
            for i, s in enumerate(starts)
        ]
        self.state = dynamics.state_of(
            np.array([s.x_m for s in starts]),
            np.array([s.y_m for s in starts]),
            np.array([s.heading_rad for s in starts]),
        )
        self._last_dt_s = mission.period_s
        self._prev_heading = self.state.heading_rad.copy()
        self._limits = self._build_limits()
        self._rows_before: list[tuple[int, float, float, float, float, float, float]] | None = None
        self.wind = config.wind if config.wind is not None and config.wind.active else None
        self._wind_rngs = [np.random.default_rng(seed_sequence(config.wind_seed, i)) for i in range(n)]
        mean_x, mean_y = (
            frames.ned_to_valley(self.site, self.wind.mean_north_m_s, self.wind.mean_east_m_s)  # a vector: rotated
            if self.wind is not None
            else (0.0, 0.0)
        )
        self._wind_mean = (float(mean_x), float(mean_y))
        self._gust_x_m_s, self._gust_y_m_s = np.full(n, self._wind_mean[0]), np.full(n, self._wind_mean[1])
        # The mission's copter (vehicle.velocity_loop) instead of model (3), and its position noise (faults.gps).
        self.loop = mission.vehicle.velocity_loop if mission.vehicle is not None else None
        if self.loop is not None:
            self.state = replace(self.state, copter=dynamics.copter_of(self.state, self.loop))
        self.gps_noise = mission.gps
        gps_seed = mission.fault_seed if config.gps_seed is None else config.gps_seed
        self._gps_rngs = [np.random.default_rng(gps.seed_sequence(gps_seed, i)) for i in range(n)]
        self.gps_error = gps.no_error(n)
        # The barrier sensors' ranges are the mission's (one vehicle of a bigger mission sees R_s).
        ranges = np.array(mission.barrier_ranges_m if n == mission.n else (mission.sensing_radius_m,) * n)
        self.range_m = np.where(np.isinf(ranges), UNLIMITED_RANGE_M, ranges)
        self.decoders: dict[object, Decoder] = {}
        if config.signing_key is not None:
            # Signing timestamps start at the wall time of boot (given, so the world stays clock-free).
            start = timestamp_now(config.boot_unix_us / US)
            for v in self.vehicles:
                v.use_signing_key(config.signing_key, start)
        self._ring_packer = DistanceSensorPacker()
        beams = [sensors.beam_orientation(self.beams, j) for j in range(self.beams)]
        self._orientations = [o for o, _ in beams]
        self._quaternions = [q for _, q in beams]
        self.collisions = CollisionTracker(mission.valley, mission.safety_radius_m)
        self._origin = (self.site.origin_lat_deg, self.site.origin_lon_deg)
        self.rc_pending = [r for r in config.rc_switches if 1 <= r.uav <= n]
        self._record_step()

    # -- time ------------------------------------------------------------------------------------

    @property
    def step_index(self) -> int:
        return self.now_us // self.period_us

    @property
    def at_boundary(self) -> bool:
        return self.now_us % self.period_us == 0

    @property
    def lockstepped(self) -> list[Vehicle]:
        return [v for v in self.vehicles if v.lockstepped]

    def armed_on_ground(self) -> bool:
        """Is a vehicle armed and still on the ground (between arming and takeoff)?"""
        return any(v.armed and v.landed_state == M.MAV_LANDED_STATE_ON_GROUND for v in self.vehicles)

    def step_answered(self) -> bool:
        """Has every lockstepped vehicle a setpoint for the telemetry of now?"""
        now_ms = self.now_us // 1000
        return all(v.answered(now_ms) for v in self.vehicles if v.lockstepped)

    def lockstep_timed_out(self) -> None:
        now_ms = self.now_us // 1000
        late = [v.sysid for v in self.vehicles if v.lockstepped and not v.answered(now_ms)]
        self.counters["lockstep_timeouts"] += 1
        for v in self.vehicles:
            if v.sysid in late:
                v.counters["lockstep_late"] += 1
        self._event({"event": "lockstep_timeout", "uavs": late})

    # -- input -----------------------------------------------------------------------------------

    def receive(self, vehicle: int, link: int, data: bytes, *, decoder: object, datagram: bool, new_link: bool) -> bool:
        """Bytes from ``link`` for vehicle ``vehicle`` (0-based). ``decoder`` names the input stream (a
        socket or connection); with ``new_link`` the link is opened on the vehicle if the bytes hold a
        good message. Returns whether they did."""
        v = self.vehicles[vehicle]
        dec = self.decoders.get(decoder)
        if dec is None:
            dec = self.decoders[decoder] = Decoder(v.counters, v)  # v's key may change (SETUP_SIGNING)
        msgs = dec.feed(data, datagram=datagram)
        if not msgs:
            return False
        if new_link:
            self.open_link(vehicle, link)
        # While the world steps whole periods (lockstep, a vehicle lockstepped) a controller answering
        # every step streams as fast as it can: PX4's "more than 2 Hz" then means "every step".
        whole_steps = self.lockstep and any(x.lockstepped for x in self.vehicles)
        v.stream_gap_us = max(PX4_STREAM_GAP_US, self.period_us + 1) if whole_steps else PX4_STREAM_GAP_US
        for msg in msgs:
            v.handle(msg, link, self.now_us)
        self._drain(v)
        return True

    def signing_time(self, timestamp: int) -> None:
        """The wall time as a signing timestamp (the stub calls this about once a second): MAVLink signing
        wants timestamps that follow real time, not only one tick per frame sent, or a client that connects
        a minute later would take every frame for a stale one."""
        for v in self.vehicles:
            v.signing_clock(timestamp)

    def forget_decoder(self, decoder: object) -> None:
        self.decoders.pop(decoder, None)

    def open_link(self, vehicle: int, link: int) -> None:
        self.vehicles[vehicle].add_link(link, self.now_us)

    def close_link(self, vehicle: int, link: int) -> None:
        self.vehicles[vehicle].remove_link(link)

    # -- output ----------------------------------------------------------------------------------

    def _event(self, record: dict[str, Any]) -> None:
        self.truth.event({"event": record["event"], "step": self.step_index, "t_s": self.now_us / US, **record})

    def _drain(self, v: Vehicle) -> None:
        """Send what the vehicle answered, build what it was asked for, log its events."""
        for link, msg in v.outbox:
            try:
                data = v.pack(msg)
            except (struct.error, ValueError, OverflowError):
                # An answer whose fields do not fit the wire (built from a request's odd parameters): a bug
                # to count, never a reason to stop answering every vehicle.
                v.counters["unpackable_answers"] += 1
                continue
            for target in v.links if link is None else (link,):
                if target in v.links:
                    self.send(v.index, target, [data])
        v.outbox.clear()
        if v.requests:
            requests, v.requests = v.requests, []
            poses = self._poses([v.index])
            for link, msg_id in requests:
                if link in v.links:
                    self.send(v.index, link, self._build(v, msg_id, poses, {}))
        for ev in v.events:
            if self.lockstep or not str(ev["event"]).startswith("lockstep_"):
                self._event(ev)
        v.events.clear()

    def heartbeats(self) -> None:
        """A HEARTBEAT on every link now (the wall-clock floor of 1 Hz)."""
        for v in self.vehicles:
            if v.links:
                data = v.pack(v.heartbeat())
                for link in v.links:
                    self.send(v.index, link, [data])

    # -- flying ----------------------------------------------------------------------------------

    def _build_limits(self) -> dynamics.Limits:
        p = self.mission.law
        per = {
            name: np.array([v.params[name] for v in self.vehicles])
            for name in ("LOIT_BRK_ACCEL", "WPNAV_SPEED_UP", "WPNAV_SPEED_DN", "LAND_SPEED", "RTL_SPEED")
        }
        for v in self.vehicles:
            v.params_changed = False
        rtl = per["RTL_SPEED"] / 100.0
        return dynamics.Limits(
            speed_min_m_s=p.speed_min_m_s,
            speed_max_m_s=p.speed_max_m_s,
            max_turn_rad=p.max_turn_rad,
            period_s=self.mission.period_s,
            brake_m_s2=per["LOIT_BRK_ACCEL"] / 100.0,
            climb_m_s=per["WPNAV_SPEED_UP"] / 100.0,
            descent_m_s=per["WPNAV_SPEED_DN"] / 100.0,
            land_m_s=per["LAND_SPEED"] / 100.0,
            goto_speed_m_s=np.where(rtl > 0.0, rtl, math.inf),
        )

    def advance(self, dt_us: int) -> None:
        """Fly every vehicle for ``dt_us`` of simulated time, record a step boundary, send telemetry."""
        if any(v.params_changed for v in self.vehicles):
            self._limits = self._build_limits()
        if self.rc_pending:
            self._rc_switches()
        rows = [v.setpoint(self.now_us) for v in self.vehicles]
        if self.lockstep and dt_us != self.period_us and self._rows_before is not None:
            # A vehicle that joined the lockstep between two step boundaries (its first setpoint came while the
            # bring-up ran paced) flies as before until the boundary: the first step it flies is then a whole
            # one, whatever the wall clock took to bring that setpoint, and lockstep runs repeat.
            boundary_us = self.now_us - self.now_us % self.period_us
            for i, v in enumerate(self.vehicles):
                joined_us = v.lockstep_joined_us
                if v.lockstepped and joined_us is not None and joined_us > boundary_us:
                    rows[i] = self._rows_before[i]
        self._rows_before = rows
        cols = list(zip(*rows, strict=True))
        sp = dynamics.Setpoint(
            motion=np.array(cols[0], dtype=np.int8),
            vel_x_m_s=np.array(cols[1], dtype=float),
            vel_y_m_s=np.array(cols[2], dtype=float),
            climb_m_s=np.array(cols[3], dtype=float),
            target_x_m=np.array(cols[4], dtype=float),
            target_y_m=np.array(cols[5], dtype=float),
            target_alt_m=np.array(cols[6], dtype=float),
        )
        dt_s = dt_us / US if dt_us != self.period_us else self.mission.period_s
        self._prev_heading = self.state.heading_rad
        if self.gps_noise is not None and self.at_boundary:
            # One draw per control period a vehicle flies in GUIDED velocity control, from its own stream (as
            # the gusts): a bring-up of wall-clock length draws nothing, so lockstep repeats for a seed.
            drawn = (sp.motion == dynamics.Motion.VELOCITY) & (self.state.alt_m > 0.0)
            self.gps_error = gps.advance(self.gps_error, self._gps_rngs, drawn, self.mission.period_s, self.gps_noise)
        if self.loop is None:
            self.state = dynamics.step(self.state, sp, dt_s, self._limits)
            if self.wind is not None:
                self._blow(sp, dt_s)
        else:
            if self.wind is not None:
                self._gusts(sp)
            # With the loop the wind is a disturbance it fights, not a drift (dynamics.fly).
            self.state = dynamics.fly(self.state, sp, self._gust_x_m_s, self._gust_y_m_s, dt_s, self._limits, self.loop)
        self._last_dt_s = dt_s
        self.now_us += dt_us
        s = self.state
        for v, x, y, h, sp_, alt, climb in zip(
            self.vehicles,
            s.x_m.tolist(),
            s.y_m.tolist(),
            s.heading_rad.tolist(),
            s.speed_m_s.tolist(),
            s.alt_m.tolist(),
            s.climb_m_s.tolist(),
            strict=True,
        ):
            v.flown(Physical(x, y, h, sp_, alt, climb), self.now_us)
        for v in self.vehicles:
            if v.outbox or v.events or v.requests:
                self._drain(v)
        if self.at_boundary:
            self._record_step()
        self.counters["ticks"] += 1
        self.telemetry()

    def _rc_switches(self) -> None:
        """Flip the RC switches that are due (at a step boundary in lockstep: the step's telemetry shows it)."""
        for r in list(self.rc_pending):
            v = self.vehicles[r.uav - 1]
            since = v.first_setpoint_us
            if since is not None and self.now_us >= since + round(r.at_s * US):
                self.rc_pending.remove(r)
                v.rc_switch(r.mode, self.now_us)

    def _blow(self, sp: dynamics.Setpoint, dt_s: float) -> None:
        """Model (3)'s wind over this advance: the gusts carry the vehicles flying a velocity."""
        carried = self._gusts(sp)
        self.state = dynamics.drift(self.state, self._gust_x_m_s, self._gust_y_m_s, dt_s, carried)

    def _gusts(self, sp: dynamics.Setpoint) -> npt.NDArray[np.bool_]:
        """The wind of this advance (``_gust_*``) and who flies a velocity in it. A gust per control period,
        drawn as the period begins for each vehicle flying a velocity then, from that vehicle's own stream: a
        step flown in fine ticks or at once meets the same gust, and a vehicle's k-th velocity step the same
        one whenever it comes. A vehicle that starts flying a velocity within a period meets the mean wind
        until the next."""
        assert self.wind is not None
        carried = dynamics.velocity_flight(sp, self._limits)
        if self.at_boundary:
            self._gust_x_m_s[:], self._gust_y_m_s[:] = self._wind_mean
            for i in np.flatnonzero(carried).tolist():
                gx, gy = dynamics.wind_velocity(self._wind_rngs[i], 1, self.wind.sigma_m_s, *self._wind_mean)
                self._gust_x_m_s[i], self._gust_y_m_s[i] = float(gx[0]), float(gy[0])
        return carried

    def _record_step(self) -> None:
        s = self.state
        k = self.step_index
        self.truth.step(k, k * self.mission.period_s, s.x_m, s.y_m, s.heading_rad, s.speed_m_s)
        for ev in self.collisions.update(k, s.x_m, s.y_m):
            self._event(ev)

    # -- telemetry -------------------------------------------------------------------------------

    def _poses(self, which: list[int]) -> dict[int, Pose]:
        s = self.state
        idx = np.asarray(which, dtype=np.intp)
        x, y, h, v = s.x_m[idx], s.y_m[idx], s.heading_rad[idx], s.speed_m_s[idx]
        if self.gps_noise is not None:  # what the vehicle believes; the truth, the ring and collisions stay true
            x, y = x + self.gps_error.offset_x_m[idx], y + self.gps_error.offset_y_m[idx]
        north, east = frames.valley_to_ned(self.site, x, y)
        lat, lon = frames.ned_to_geodetic(self.site, north, east)
        yaw = frames.heading_to_yaw(self.site, h)
        if s.copter is None:
            vn, ve = frames.velocity_ned(self.site, h, v)
        else:  # a copter's velocity need not point where it faces
            vn, ve = frames.valley_to_ned(self.site, s.copter.vel_m_s[idx, 0], s.copter.vel_m_s[idx, 1])
        yaw_rate = -wrap(h - self._prev_heading[idx]) / self._last_dt_s
        ms = self.now_us // 1000
        out = {}
        for k, i in enumerate(which):
            out[i] = Pose(
                time_boot_ms=ms,
                north_m=float(north[k]),
                east_m=float(east[k]),
                alt_m=float(s.alt_m[i]),
                vel_north_m_s=float(vn[k]),
                vel_east_m_s=float(ve[k]),
                climb_m_s=float(s.climb_m_s[i]),
                yaw_rad=float(yaw[k]),
                yaw_rate_rad_s=float(yaw_rate[k]),
                lat_deg=float(lat[k]),
                lon_deg=float(lon[k]),
                speed_m_s=float(v[k]),
            )
        return out

    def telemetry(self) -> None:
        """Send every link the messages due on it now."""
        plans: list[tuple[Vehicle, dict[int, list[int]]]] = []
        ring_for: list[int] = []
        adsb = False
        for v in self.vehicles:
            plan = v.due(self.now_us)
            if plan:
                plans.append((v, plan))
                wanted = {m for ids in plan.values() for m in ids}
                if DISTANCE_SENSOR_ID in wanted:
                    ring_for.append(v.index)
                adsb = adsb or ADSB_ID in wanted
        if not plans:
            return
        need = sorted({v.index for v, _ in plans})
        extra: dict[str, Any] = {}
        if ring_for:
            s = self.state
            idx = np.asarray(ring_for, dtype=np.intp)
            r = sensors.ring(
                self.mission.valley, s.x_m[idx], s.y_m[idx], s.heading_rad[idx], self.beams, self.range_m[idx]
            )
            extra["ring"] = {i: r.distance_m[k] for k, i in enumerate(ring_for)}
        if adsb:
            pr = pairs_within(self.state.x_m, self.state.y_m, self.mission.sensing_radius_m)
            seen: dict[int, list[int]] = {}
            for i, j in zip(pr.i.tolist(), pr.j.tolist(), strict=True):
                seen.setdefault(i, []).append(j)
            extra["traffic"] = seen
            need = sorted(set(need) | {j for js in seen.values() for j in js})
        poses = self._poses(need)
        extra["adsb_msgs"] = {}
        for v, plan in plans:
            built: dict[int, list[bytes]] = {}
            for link, ids in plan.items():
                frames_out: list[bytes] = []
                for msg_id in ids:
                    data = built.get(msg_id)
                    if data is None:
                        data = built[msg_id] = self._build(v, msg_id, poses, extra)
                    frames_out.extend(data)
                if frames_out:
                    self.send(v.index, link, frames_out)

    def _build(self, v: Vehicle, msg_id: int, poses: dict[int, Pose], extra: dict[str, Any]) -> list[bytes]:
        """The packed frames of one message id of vehicle ``v`` now."""
        if v.index not in poses:
            poses.update(self._poses([v.index]))
        pose = poses[v.index]
        if msg_id == DISTANCE_SENSOR_ID:
            ring = extra.get("ring", {}).get(v.index)
            if ring is None:
                s = self.state
                i = v.index
                r = sensors.ring(
                    self.mission.valley,
                    s.x_m[i : i + 1],
                    s.y_m[i : i + 1],
                    s.heading_rad[i : i + 1],
                    self.beams,
                    self.range_m[i : i + 1],
                )
                ring = r.distance_m[0]
            cm, min_cm, max_cm = sensors.centimetres(ring, float(self.range_m[v.index]))
            return self._ring_packer.ring(
                v.mav,
                pose.time_boot_ms,
                min_cm,
                max_cm,
                cm.tolist(),
                M.MAV_DISTANCE_SENSOR_LASER,
                self._orientations,
                2.0 * math.pi / self.beams,  # each beam covers its share of the ring
                self._quaternions,
                100,  # signal quality: a perfect (simulated) reading
            )
        if msg_id == ADSB_ID:
            traffic = extra.get("traffic")
            if traffic is None:
                pr = pairs_within(self.state.x_m, self.state.y_m, self.mission.sensing_radius_m)
                traffic = {}
                for i, j in zip(pr.i.tolist(), pr.j.tolist(), strict=True):
                    traffic.setdefault(i, []).append(j)
            others = sorted(traffic.get(v.index, []))
            cache: dict[int, Any] = extra.setdefault("adsb_msgs", {})
            out = []
            for j in others:
                msg = cache.get(j)
                if msg is None:
                    if j not in poses:
                        poses.update(self._poses([j]))
                    msg = cache[j] = self._adsb(j, poses[j])
                out.append(v.pack(msg))
            return out
        return [v.pack(v.message(msg_id, pose, self.now_us, self._origin))]

    def _adsb(self, j: int, pose: Pose) -> Any:
        other = self.vehicles[j]
        course = pose.yaw_rad
        if self.loop is not None and pose.speed_m_s > 0.0:
            course = math.atan2(pose.vel_east_m_s, pose.vel_north_m_s)  # ADSB_VEHICLE.heading: over the ground
        hdg = round(math.degrees(course) * 100.0) % 36000
        return M.MAVLink_adsb_vehicle_message(
            other.sysid,
            round(pose.lat_deg * 1e7),
            round(pose.lon_deg * 1e7),
            M.ADSB_ALTITUDE_TYPE_GEOMETRIC,
            round((HOME_AMSL_M + pose.alt_m) * 1000.0),
            hdg,
            min(65535, round(pose.speed_m_s * 100.0)),
            max(-32768, min(32767, round(pose.climb_m_s * 100.0))),
            f"UAV{other.sysid}".encode(),
            M.ADSB_EMITTER_TYPE_UAV,
            0,
            ADSB_FLAGS,
            0,
        )

    # -- the end ---------------------------------------------------------------------------------

    def summary(self) -> dict[str, Any]:
        return {
            "world": dict(self.counters),
            "uav": {
                v.sysid: {
                    **dict(v.counters),
                    "malformed": malformed(v.counters),
                    "signing_rejected": signing_rejected(v.counters),
                }
                for v in self.vehicles
            },
        }

    def close(self, reason: str) -> None:
        for ev in self.collisions.close():
            self._event(ev)
        self._event({"event": "end", "reason": reason, "counters": self.summary()})
        self.truth.close()


class Scheduler:
    """When the world advances, from the wall time passed in (see the module's docstring)."""

    MAX_LAG_S = 0.2  # further behind real time than this: stop trying to catch up
    MAX_ADVANCES = 64  # per call, so input is read in between

    def __init__(self, world: World, *, lockstep: bool, speedup: float, lockstep_timeout_s: float) -> None:
        if not speedup > 0:
            raise ValueError("speedup must be > 0")
        self.world = world
        self.lockstep = lockstep
        self.speedup = speedup
        self.timeout_s = lockstep_timeout_s
        self.next_tick_wall: float | None = None
        self.deadline_wall: float | None = None
        self.last_heartbeat_wall: float | None = None
        self.sim_at_last_heartbeat_us = 0

    def run_due(self, wall_s: float) -> float:
        """Advance as far as ``wall_s`` allows; return how long to wait for input before calling again."""
        w = self.world
        self._heartbeat_floor(wall_s)
        for _ in range(self.MAX_ADVANCES):
            if self.lockstep and w.at_boundary and any(v.lockstepped for v in w.vehicles):
                if self.deadline_wall is None:
                    self.deadline_wall = wall_s + self.timeout_s
                if not w.step_answered():
                    if wall_s < self.deadline_wall:
                        return self.deadline_wall - wall_s
                    w.lockstep_timed_out()
                # While a vehicle sits armed on the ground, no faster than the bring-up pace either: a
                # controller written for real time would otherwise see DISARM_DELAY disarm it first.
                paced = w.armed_on_ground()
                if paced and self.next_tick_wall is not None and wall_s < self.next_tick_wall:
                    return self.next_tick_wall - wall_s
                self.deadline_wall = None
                w.advance(w.period_us)
                w.counters["lockstep_steps"] += 1
                self.next_tick_wall = wall_s + (w.period_us / US / self.speedup if paced else 0.0)
                continue
            self.deadline_wall = None
            if self.next_tick_wall is None:
                self.next_tick_wall = wall_s
            if wall_s < self.next_tick_wall:
                return self.next_tick_wall - wall_s
            w.advance(w.tick_us)
            self.next_tick_wall += w.tick_us / US / self.speedup
            if wall_s - self.next_tick_wall > self.MAX_LAG_S:
                w.counters["overruns"] += 1
                self.next_tick_wall = wall_s
        return 0.0

    def _heartbeat_floor(self, wall_s: float) -> None:
        if self.last_heartbeat_wall is None:
            self.last_heartbeat_wall = wall_s
            return
        if wall_s - self.last_heartbeat_wall >= 1.0:
            if self.world.now_us - self.sim_at_last_heartbeat_us < US:
                self.world.heartbeats()
            self.last_heartbeat_wall = wall_s
            self.sim_at_last_heartbeat_us = self.world.now_us


def wall_clock() -> float:
    return time.monotonic()

"""One UAV's controller process: the wiring of its decisions to an autopilot transport and a peer transport, on
the clock it is given (swarm.node.clock, swarm.node.transport).

Every control period it builds the law's observation from its autopilot's telemetry (position, the
DISTANCE_SENSOR ring, ADSB_VEHICLE traffic) and its peers' states (swarm.node.view), runs the same ``law.step``
as the in-process engine, and sends a SET_POSITION_TARGET_LOCAL_NED velocity + yaw setpoint.

Before that it brings its vehicle up the way the autopilot wants it (swarm.node.bringup: a state machine, a
dialect per autopilot family). Then it hovers (zero-velocity setpoints) until every UAV of the swarm says it is
airborne, and all start the law at the same step: the latest "airborne since" step of any UAV plus a small
margin. Its chain neighbours are those swarm.node.chain links it to.

Clocks (swarm.node.schedule): in lockstep the autopilot's ``time_boot_ms`` is the clock: a step is due when a
new position (and, with distance sensors, the whole ring) of a new time arrives, and the setpoint echoes that
time. On the wall clock each position report is answered as it arrives. Timeouts and retries always use the
clock passed in.

Timing (the wall clock; in lockstep every figure is 0 by construction: the world waits for the step's
setpoint, which acts from the step's position): TIMESYNC maps the autopilot's boot clock onto the
controller's (swarm/mavlink/timesync.py), so each step knows how old its telemetry is when it answers and the
latency until its setpoint acts (that age plus the one-way delay to the autopilot). A state sent to the
peers is stamped with the instant its position is for, on a clock all UAVs share: the autopilot's GPS
time (SYSTEM_TIME) where there is one, else the controller's wall clock. A peer's age is then how much
older its position is than ours (negative for a position ahead of our fix). With ``safety.prediction`` the
law and the safety filter see every UAV where it will be when the setpoint acts: this UAV carried along the
commands on their way to its autopilot over the latency, each neighbour along its own command over its age
plus that latency. A UAV flying on the wall clock broadcasts where it will be when its own setpoint acts
(stamped for then): its commands in flight, which no peer knows, carry it there (with a latency of periods
a peer would otherwise be placed along the wrong command). In lockstep the position is the step's.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import select
import sys
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from swarm.core import baseline, containment, estimate, frames, guard, law, plan, safety
from swarm.core.heading import wrap_angle
from swarm.core.law import Command, Role
from swarm.core.plan import Beacon, PlannerState
from swarm.core.sensing import border_points, split
from swarm.mavlink import takeover
from swarm.mavlink.link import (
    Telemetry,
)
from swarm.mavlink.timesync import Stat, TimeSync
from swarm.mission.loader import BorderSource, Mission
from swarm.net.peers import PeerTable, stamp_verdict
from swarm.net.protocol import PeerState, StateFlags
from swarm.node import bringup, chain, margins, planned, safety_step, schedule, view
from swarm.node.bringup import Phase
from swarm.node.clock import Clock, RealClock
from swarm.node.lag import LAG_MEMORY_PERIODS, PeerLag
from swarm.node.transport import AutopilotTransport, PeerTransport
from swarm.node.view import (
    RING_MEMORY_S,
    View,
    beams_in_valley_frame,
    map_borders,
    observation_for,
)

START_MARGIN_STEPS = 4
HEARTBEAT_PERIOD_S = 1.0
CONNECT_TIMEOUT_S = 60.0
AUTOPILOT_LOST_S = 3.0
SENT_KEPT = 16  # setpoints remembered for prediction: far more than a latency of a few periods needs
HOLD_MEMORY_S = 10.0  # a gap in the steps answered is forgotten over this time
SETPOINT_TAKES_S = 0.1  # share of a period an autopilot may take to fly a setpoint that reached it
SPEED_MATCH_M_S = 0.02  # a measured speed this close to a setpoint's is that setpoint (telemetry is in cm/s)
TIMESYNC_WINDOW = 8
# The coarsest autopilot clock we answer to: the stub's TIMESYNC answer carries the time of its last fine tick
# (at most 50 ms back); ArduPilot's and PX4's are microseconds.
TIMESYNC_RESOLUTION_S = 0.05  # exchanges: one per period while flying, so a few seconds of the autopilot's clock


@dataclass(frozen=True)
class ControllerConfig:
    mission: Mission
    uav: int  # 1-based, as in the paper
    mavlink_url: str
    peer_bind: tuple[str, int]
    peers: tuple[tuple[str, int], ...]  # every other UAV's peer address
    lockstep: bool = False
    speedup: float = 1.0
    tlog: Path | None = None
    peer_key: bytes | None = None
    peer_wait_s: float = 0.25  # lockstep: how long to wait for the chain neighbours' state of a step
    source_system: int = 255
    start_step: int | None = None  # start the law at this step instead of agreeing on one
    peer_max_age_s: float | None = None  # peer states older than this are stale (default max(3 T, 1 s))
    trace: Path | None = None  # a JSON line per flown step: belief, margins, the law's and the filter's command

    @property
    def role(self) -> Role:
        return Role(int(law.roles(self.mission.n)[self.uav - 1]))


@dataclass(frozen=True)
class StepTiming:
    """One step's timing, in the autopilot's seconds (all 0 in lockstep)."""

    telemetry_age_s: float = 0.0  # now minus when the position answered was measured
    latency_s: float = 0.0  # until the setpoint acts: the age plus the one-way delay to the autopilot
    sample_gps_s: float | None = None  # when the position was measured, in GPS time (None without GPS time)
    sample_wall_s: float = 0.0  # the same on this controller's wall clock


@dataclass
class Controller:
    cfg: ControllerConfig
    link: AutopilotTransport
    peer_io: PeerTransport
    clock: Clock = field(default_factory=RealClock)  # the only clock read (swarm.node.clock)
    events: TextIO = sys.stdout
    phase: Phase = Phase.CONNECTING
    table: PeerTable = field(init=False)
    command: Command = field(init=False)
    seq: int = 0
    sched: schedule.Schedule = field(default_factory=schedule.Schedule)  # when steps are due (swarm.node.schedule)
    next_heartbeat_s: float = 0.0
    next_retry_s: float = 0.0
    phase_since_s: float = 0.0
    airborne_since: dict[int, int] = field(default_factory=dict)
    start_step: int | None = None
    steps_flown: int = 0
    law_step0: int | None = None  # the autopilot step the law started at
    lost: bool = False
    links: tuple[int | None, int | None] = (None, None)  # the chain neighbours the law used last
    vanished_after_s: float = 5.0
    planner: PlannerState | None = None  # missions with a plan: this UAV's share of it
    beacon: Beacon | None = None  # what it decided last period, sent with its next states
    inbox: list[Beacon] = field(default_factory=list)  # peers' beacons not taken in yet
    heard_steps: dict[int, deque[int]] = field(default_factory=dict)  # each peer's last accepted steps
    contained: containment.Containment = field(default_factory=containment.Containment)
    timing: StepTiming = field(default_factory=StepTiming)  # this step's
    telemetry_age: Stat = field(default_factory=Stat)
    latency: Stat = field(default_factory=Stat)
    peer_age: Stat = field(default_factory=Stat)
    peer_lag: PeerLag = field(init=False)  # each peer link's usual age
    tally: safety.Tally = field(default_factory=safety.Tally)
    estimate: estimate.Estimate | None = None  # own position, with GPS noise declared (swarm.core.estimate)
    estimate_time_ms: int | None = None  # the position time of the fix it took in last
    last_velocity: tuple[float, float] | None = None  # the flown velocity at the last step (valley frame)
    answered_step: int | None = None  # the step last answered
    hold_periods: float = 1.0  # how many periods a command has lately had to fly before the next acted (decaying)
    lossy_until_step: int | None = None  # the link lost telemetry lately: until this step, plan for lost setpoints
    timeout_was_s: float | None = None  # the autopilot's setpoint timeout before bring-up set it (put back after)
    timeout_reported: bool = False  # the setpoint timeout is settled (the "setpoint_timeout" event is out)
    hover_step: int | None = None  # the first step answered hovering, before the law
    # The last step's predicted position, the velocity sent from it and when it acts (the autopilot's clock): where
    # the UAV should find itself next (the prediction error, a margin).
    expected: tuple[float, float, float, float, float] | None = None
    residual_m: float = 0.0  # the bound on how far off that has been (swarm.core.safety.residual_bound_m)
    # The setpoints on their way: (when each acts, on the autopilot's clock; its velocity, valley frame).
    sent: deque[tuple[float, float, float]] = field(default_factory=lambda: deque(maxlen=SENT_KEPT))
    timesync_waiting_ns: int | None = None  # that request's stamp, until its answer is in
    custody: takeover.Custody = field(
        default_factory=takeover.Custody
    )  # the pilot always wins (swarm.mavlink.takeover)
    custody_heartbeat_s: float | None = None  # the heartbeat the custody was last judged on
    released_at: dict[int, int] = field(default_factory=dict)  # peers whose controller let go: their first such step
    trace_out: TextIO | None = None  # cfg.trace, open
    fixes: dict[int, tuple[float, float]] = field(default_factory=dict)  # own position at each position time
    traced: dict[str, Any] = field(default_factory=dict)  # this step's trace line, filled as the step goes
    bring_up_config: bringup.BringUpConfig = field(init=False)
    pace: schedule.Pace = field(init=False)
    seeing: view.Seeing = field(init=False)

    def __post_init__(self) -> None:
        m = self.cfg.mission
        age = self.cfg.peer_max_age_s if self.cfg.peer_max_age_s is not None else max(2 * m.period_s, 1.0)
        # Silent this long, a peer has vanished (its neighbours re-link); shorter gaps are dead-reckoned.
        self.vanished_after_s = max(10 * m.period_s, 2.5 * age)
        self.table = PeerTable(own=self.cfg.uav, swarm_size=m.n, max_age_s=age)
        self.peer_lag = PeerLag(LAG_MEMORY_PERIODS * m.period_s)
        self.peer_io.screen = self.screen_stamp
        start = m.uavs[self.cfg.uav - 1]
        self.command = Command(np.array([start.heading_rad]), np.array([start.speed_m_s]))
        self.start_step = self.cfg.start_step
        if not m.plan.plain:
            self.planner = plan.initial_state(m.plan)
            self.beacon = Beacon(self.cfg.uav, -1, self.planner.heading.agreed, self.planner.law_on)
        # The autopilot's clock runs at the simulator's speed-up against ours (1 in the field).
        self.tel.timesync = TimeSync(rate=self.cfg.speedup, window=TIMESYNC_WINDOW, resolution_s=TIMESYNC_RESOLUTION_S)
        if self.cfg.trace is not None:
            self.trace_out = self.cfg.trace.open("w", encoding="utf-8")
        self.pace = schedule.Pace(self.cfg.lockstep, m.period_s, self.cfg.speedup)
        self.seeing = view.Seeing.of(m, self.cfg.uav, self.cfg.role, self.cfg.lockstep)
        self.bring_up_config = bringup.BringUpConfig(
            period_s=m.period_s,
            altitude_m=m.site.altitude_m,
            lockstep=self.cfg.lockstep,
            setpoint_timeout=m.safety.setpoint_timeout,
            auto_setpoint_timeout_s=safety.auto_setpoint_timeout_s(
                period_s=m.period_s,
                cruise_speed_m_s=m.law.cruise_speed_x_m_s,
                sensing_radius_m=m.sensing_radius_m,
                safety_radius_m=m.safety_radius_m,
                params=margins.safety_params(m),
            ),
        )

    # -- helpers --------------------------------------------------------------------------------

    @property
    def tel(self) -> Telemetry:
        return self.link.telemetry

    def emit(self, event: str, **data: Any) -> None:
        self.events.write(json.dumps({"event": event, "uav": self.cfg.uav, **data}) + "\n")
        self.events.flush()

    def set_phase(self, phase: Phase, now_s: float) -> None:
        if phase is not self.phase:
            self.phase = phase
            self.phase_since_s = now_s
            self.next_retry_s = now_s
            self.emit("phase", phase=phase.value)

    def step_index(self, time_ms: int) -> int:
        return round(time_ms / 1000.0 / self.cfg.mission.period_s)

    def position(self) -> tuple[float, float]:
        """Own position in the valley frame: the fix (:meth:`fix`), or with GPS noise declared this step's
        estimate from the fixes and the known motion (swarm.core.estimate)."""
        if self.estimate is not None:
            return float(self.estimate.x_m[0]), float(self.estimate.y_m[0])
        return self.fix()

    def update_estimate(self) -> None:
        """Once a step, with GPS/EKF noise declared (``faults.gps``): carry the estimate along the motion since
        the last step (the velocity telemetry's mean over the period for a copter, the command flown for model
        (3)) and move it a share of the way to the new fix."""
        m = self.cfg.mission
        if m.gps is None:
            return
        fx, fy = self.fix()
        now_ms = self.tel.position_time_ms
        # The motion since the fix last taken in, over the time between the two: a step whose report was lost
        # is two periods of motion, and a report answered again (its successor late) is none. Counted a period
        # each, a 10 % lossy link left the estimate metres behind.
        if now_ms is not None and self.estimate_time_ms is not None:
            dt_s = (now_ms - self.estimate_time_ms) / 1000.0
            if dt_s <= 0.0:
                return
        else:
            dt_s = m.period_s
        vel = self.flown_velocity()
        if margins.vehicle_loop(m) is not None and vel is not None:
            last = self.last_velocity if self.last_velocity is not None else vel
            mx, my = 0.5 * dt_s * (last[0] + vel[0]), 0.5 * dt_s * (last[1] + vel[1])
        else:
            h, v = float(self.command.heading_rad[0]), float(self.command.speed_m_s[0])
            mx, my = dt_s * v * math.cos(h), dt_s * v * math.sin(h)
        self.last_velocity = vel
        self.estimate_time_ms = now_ms
        self.estimate = estimate.update(
            self.estimate,
            np.array([fx]),
            np.array([fy]),
            np.array([mx]),
            np.array([my]),
            # The motion's error grows with the time it is carried over (a lost report: two periods of it).
            estimate.gain(m.gps.sigma_m, estimate.MOTION_ERROR_M * max(1.0, dt_s / m.period_s)),
        )

    def flown_velocity(self) -> tuple[float, float] | None:
        """The velocity the vehicle flies now, as its telemetry says, in the valley frame: LOCAL_POSITION_NED's
        (float m/s) when it is of the position's time, else the one that came with the position
        (GLOBAL_POSITION_INT's, in cm/s): a lost LOCAL_POSITION_NED left a period-old velocity, which the estimate
        carried for seconds."""
        tel = self.tel
        fresh = tel.local_time_ms is not None and tel.local_time_ms == tel.position_time_ms
        vn, ve = (
            tel.vel_ned_m_s[:2]
            if fresh or not math.isfinite(tel.position_vel_ned_m_s[0])
            else tel.position_vel_ned_m_s[:2]
        )
        if not (math.isfinite(vn) and math.isfinite(ve)):
            return None
        vx, vy = frames.ned_to_valley(self.cfg.mission.site, vn, ve)
        return float(vx), float(vy)

    def mark_lossy(self, step: int) -> None:
        """The link lost something at this step: plan for lost setpoints until it has been clean for HOLD_MEMORY_S."""
        self.lossy_until_step = step + math.ceil(HOLD_MEMORY_S / self.cfg.mission.period_s)

    def setpoint_missed(self) -> bool:
        """Did the setpoint that should fly by now not reach the vehicle? Model (3) takes a setpoint's speed at
        once, so a vehicle measured at another speed than the last one sent that acts before this position was
        measured flies an older one (the link lost it, or the autopilot timed out to a hover). A vehicle whose
        velocity lags its setpoints (a velocity loop) tells nothing this way."""
        m = self.cfg.mission
        if margins.vehicle_loop(m) is not None or self.tel.position_time_ms is None:
            return False
        sample_s = self.tel.position_time_ms / 1000.0
        # The setpoints that act within the last period and a half before the fix: on the wall clock one sent
        # late may act only after it (the older one still flies, which is no loss), so any of them will do.
        lo_s, hi_s = sample_s - 1.5 * m.period_s, sample_s - SETPOINT_TAKES_S * m.period_s
        acting = [c for c in self.sent if lo_s < c[0] <= hi_s]
        flown = self.flown_velocity()
        if not acting or flown is None:
            return False
        speed = math.hypot(*flown)
        return all(abs(speed - math.hypot(vx, vy)) > SPEED_MATCH_M_S for _, vx, vy in acting)

    def fix(self) -> tuple[float, float]:
        """The position the autopilot reports, in the valley frame: LOCAL_POSITION_NED (float metres) placed on
        the site by HOME_POSITION when both are fresh, else GLOBAL_POSITION_INT (whose 1e-7 degrees are ~1 cm)."""
        site, tel = self.cfg.mission.site, self.tel
        if tel.home is not None and tel.local_time_ms == tel.position_time_ms:
            home_lat, home_lon, home_n, home_e = tel.home
            hn, he = frames.geodetic_to_ned(site, home_lat, home_lon)
            n = float(hn) + tel.local_ned_m[0] - home_n
            e = float(he) + tel.local_ned_m[1] - home_e
        else:
            n_a, e_a = frames.geodetic_to_ned(site, tel.lat_deg, tel.lon_deg)
            n, e = float(n_a), float(e_a)
        x, y = frames.ned_to_valley(site, n, e)
        return float(x), float(y)

    def heading(self) -> float:
        if math.isfinite(self.tel.yaw_rad):
            return float(frames.yaw_to_heading(self.cfg.mission.site, self.tel.yaw_rad))
        return float(self.command.heading_rad[0])

    def airborne(self) -> bool:
        return bringup.airborne(self.tel, self.cfg.mission.site.altitude_m)

    # -- the loop -------------------------------------------------------------------------------

    def begin(self, now_s: float) -> None:
        """Say where it starts; then :meth:`tick` (and :meth:`wait` between) until done."""
        self.phase_since_s = now_s
        self.emit("phase", phase=self.phase.value)

    def run(self, stop: Callable[[], bool] = lambda: False) -> int:
        start = self.clock.now()
        self.begin(start)
        while self.phase is not Phase.DONE and not stop():
            now = self.clock.now()
            if self.phase is Phase.CONNECTING and now - start > CONNECT_TIMEOUT_S:
                self.emit(
                    "error", reason=f"no autopilot heartbeat on {self.cfg.mavlink_url} in {CONNECT_TIMEOUT_S:g} s"
                )
                return 3
            self.wait(now)
            self.tick(self.clock.now())
        self.restore_setpoint_timeout()
        self.link.flush_log()
        if self.trace_out is not None:
            self.trace_out.close()
        return 0

    def wait(self, now_s: float) -> None:
        """Until data comes or a deadline of ours (swarm.node.schedule.wait)."""
        fds = [f for f in (self.peer_io.fileno(), self.link.fileno()) if f is not None]
        fd = self.link.fileno()
        setpoints = self.phase in self.dialect.setpoints_in
        deadlines = (self.next_heartbeat_s, self.next_retry_s)
        w = schedule.wait(self.sched, now_s, self.phase, setpoints, deadlines, self.pace)
        timeout = w.timeout_s
        if w.answering:
            # On the wall clock a flying controller answers each position report as it comes: it sleeps through
            # the quiet part of the period, then waits for the report.
            if w.quiet_until_s is not None and now_s < w.quiet_until_s:
                self.clock.sleep(min(timeout, w.quiet_until_s - now_s))
                return
            if self.wait_data(fds, timeout):
                if self.sched.woke_s is None:
                    self.sched = dataclasses.replace(self.sched, woke_s=self.clock.now())
                # The rest of the burst, read in one go; but a TIMESYNC answer is timed by when it is read.
                if self.timesync_waiting_ns not in self.tel.timesync_asked:
                    self.clock.sleep(min(0.002, 0.05 * self.pace.wall_period_s))
            return
        if fd is None:  # a serial port: poll
            timeout = min(timeout, 0.005)
        self.wait_data(fds, timeout)

    def wait_data(self, fds: list[int], timeout_s: float) -> bool:
        """Wait until one of ``fds`` has data or ``timeout_s`` has passed; whether data came. Transports without a
        descriptor (in memory) wake their fake clock when their data comes (swarm.node.clock.FakeClock)."""
        if not fds:
            self.clock.sleep(timeout_s)
            return False
        with contextlib.suppress(InterruptedError):
            ready, _, _ = select.select(fds, [], [], timeout_s)
            return bool(ready)
        return False

    def tick(self, now_s: float) -> None:
        self.link.poll(now_s)
        clock = self.peer_clock(now_s)
        for msg, received_s in self.peer_io.receive(clock):
            if self.table.ingest(msg, received_s).value != "accepted":
                continue
            if msg.flags & StateFlags.NOT_COOPERATING:
                self.released_at.setdefault(msg.sender, msg.step)
            self.heard_steps.setdefault(msg.sender, deque(maxlen=4)).append(msg.step)
            if msg.flags & StateFlags.AIRBORNE:
                self.airborne_since.setdefault(msg.sender, msg.step)
            if msg.beacon is not None and self.planner is not None:
                self.inbox.append(msg.beacon)
        if now_s >= self.next_heartbeat_s:
            self.link.heartbeat()
            self.next_heartbeat_s = now_s + HEARTBEAT_PERIOD_S
            if not self.cfg.lockstep and self.phase is not Phase.CONNECTING:
                self.link.timesync(now_s)
        if self.sched.timesync_due_s is not None and now_s >= self.sched.timesync_due_s:
            # Asked as the quiet part of the period ends, so that its answer finds the controller awake
            # (waiting for the next report) and its arrival is timed right.
            self.sched = dataclasses.replace(self.sched, timesync_due_s=None)
            self.timesync_waiting_ns = self.link.timesync(now_s)
        self.watch_autopilot(now_s)
        self.watch_custody(now_s)
        self.bring_up(now_s)
        # The phases with setpoints are the dialect's (ArduPilot's takeoff is cut short by one, PX4 climbs on them).
        if self.phase in self.dialect.setpoints_in:
            self.control(now_s)

    def watch_autopilot(self, now_s: float) -> None:
        hb = self.tel.heartbeat_s
        lost = hb is not None and now_s - hb > AUTOPILOT_LOST_S
        if lost != self.lost:
            self.lost = lost
            self.emit("autopilot_lost" if lost else "autopilot_back", after_s=round(now_s - (hb or now_s), 2))

    def watch_custody(self, now_s: float) -> None:
        """The pilot always wins (swarm.mavlink.takeover): from the first heartbeat that shows the vehicle taken from
        the controller (another mode, or disarmed, once the controller had it in GUIDED, armed, in the air), the
        vehicle is watched and its state shared, and never commanded again."""
        tel = self.tel
        if tel.heartbeat_s is None or tel.heartbeat_s == self.custody_heartbeat_s:
            return
        self.custody_heartbeat_s = tel.heartbeat_s
        if self.phase not in (Phase.CLIMBING, Phase.HOVER, Phase.FLYING):
            return
        was = self.custody
        self.custody = takeover.watch(
            was, custom_mode=tel.custom_mode, armed=tel.armed, airborne=self.airborne(), px4=self.dialect.px4
        )
        lost = self.custody.lost
        if lost is None or was.lost is not None:
            return
        m = self.cfg.mission
        k = self.step_index(tel.position_time_ms or 0)
        x, y = self.fix()
        north, east = frames.geodetic_to_ned(m.site, tel.lat_deg, tel.lon_deg)
        boot_s = (tel.position_time_ms or 0) / 1000.0
        self.emit(
            lost.value,
            mode=self.custody.mode,
            armed=tel.armed,
            step=k,
            time_s=None if self.law_step0 is None else round(boot_s - self.law_step0 * m.period_s, 3),
            autopilot_time_s=round(boot_s, 3),
            x=round(x, 2),
            y=round(y, 2),
            north=round(float(north), 2),
            east=round(float(east), 2),
            alt_m=round(tel.relative_alt_m, 2),
            text=tel.statustext,
            phase=self.phase.value,
            wall_time=self.clock.wall(),
        )
        self.sched = schedule.drop_pending(
            self.sched
        )  # a lockstep step waiting for the neighbours is not answered either
        self.set_phase(Phase.RELEASED, now_s)
        self.link.flush_log()

    def watch_step(self, time_ms: int, now_s: float) -> None:
        """A step of a released vehicle: nothing is sent to it (its state went to the peers already). Its flight
        ends when the mission's does, so its figures still reach the runner."""
        m = self.cfg.mission
        if self.law_step0 is None:
            return
        self.steps_flown += 1
        k = self.step_index(time_ms)
        if self.steps_flown % 20 == 0:
            self.link.flush_log()
            x, y = self.fix()
            self.emit("progress", step=k, flown=self.steps_flown, x=round(x, 2), y=round(y, 2))
        if self.steps_flown >= m.steps or (self.cfg.lockstep and k - self.law_step0 + 1 >= m.steps):
            self.link.flush_log()
            self.emit_done(released=None if self.custody.lost is None else self.custody.lost.value)
            self.set_phase(Phase.DONE, now_s)

    def released(self, j: int) -> bool:
        """Has peer j's controller let go of its vehicle (its states say NOT_COOPERATING)? (swarm.node.chain)"""
        return chain.released(
            self.released_at.get(j), self.step_index(self.tel.position_time_ms or 0), self.cfg.lockstep
        )

    def out_of_swarm(self, j: int) -> bool:
        """Not in the chain any more: its controller vanished, or let go of its vehicle (which the filter still
        keeps clear of, as a vehicle that does not cooperate)."""
        return self.vanished(j) or self.released(j)

    def stamp_clock(self, st: PeerState) -> float | None:
        """Now on the clock a peer's stamp is on (the protocol's time_s: simulated time in lockstep, GPS time,
        the sender's wall clock); None while this controller cannot read that clock."""
        tel = self.tel
        if self.cfg.lockstep:
            return None if tel.position_time_ms is None else tel.position_time_ms / 1000.0
        if st.flags & StateFlags.GPS_TIME:
            if tel.gps_offset_us is None or tel.position_time_ms is None or tel.position_received_s is None:
                return None
            since_s = (self.clock.now() - tel.position_received_s) * self.cfg.speedup
            return (tel.position_time_ms * 1000 + tel.gps_offset_us) * 1e-6 + since_s
        return self.clock.wall()

    def screen_stamp(self, st: PeerState) -> str | None:
        """The peer socket's screen: a stamp outside the window around our clock is refused (swarm.net.peers)."""
        return stamp_verdict(st.time_s, self.stamp_clock(st))

    def rejected_counts(self) -> dict[str, dict[str, int]]:
        """The messages refused, by why (result.json's ``rejected``): peer datagrams that did not decode, were
        not signed with the swarm's key, had a stamp outside the window, or were older than what was taken;
        MAVLink frames that failed the signature check."""
        peer = {k: v for k, v in self.peer_io.bad.items() if k not in ("send", "recv")}
        for verdict in ("old", "unknown"):
            if self.table.counts[verdict]:
                peer[verdict] = self.table.counts[verdict]
        mav = {k: v for k, v in self.tel.counts.items() if k.startswith("signing_") and k != "signing_rejected"}
        return {"peer": dict(sorted(peer.items())), "mavlink": dict(sorted(mav.items()))}

    # -- bring-up -------------------------------------------------------------------------------

    def bring_up(self, now_s: float) -> None:
        """One step of bring-up (swarm.node.bringup), its actions carried out in order."""
        was = bringup.BringUp(
            self.phase, self.phase_since_s, self.next_retry_s, self.timeout_was_s, self.timeout_reported
        )
        state, actions = bringup.next_phase(was, self.tel, now_s, self.bring_up_config)
        self.next_retry_s, self.timeout_was_s, self.timeout_reported = (
            state.retry_s,
            state.timeout_was_s,
            state.timeout_settled,
        )
        link = self.link
        for action in actions:
            match action:
                case bringup.RequestInterval(message_id, interval_s):
                    link.request_interval(message_id, interval_s)
                case bringup.SetMode(custom_mode):
                    link.set_mode(custom_mode)
                case bringup.Arm():
                    link.arm()
                case bringup.Takeoff(altitude_m):
                    link.takeoff(altitude_m)
                case bringup.ReadParam(name):
                    link.param_read(name)
                case bringup.SetParam(name, value):
                    link.param_set(name, value)
                case bringup.Emit(event, data):
                    self.emit(event, **data)
                case bringup.Count(name):
                    self.table.counts[name] += 1
        self.set_phase(state.phase, now_s)

    @property
    def dialect(self) -> bringup.Dialect:
        """How this autopilot is flown (from its HEARTBEAT; ArduPilot's until one has come)."""
        return bringup.dialect_for(self.tel.autopilot)

    def setpoint_timeout_s(self) -> float:
        """How long the autopilot flies a setpoint before it brakes: what it said, else its dialect's default."""
        value = self.tel.params.get(self.dialect.setpoint_timeout_param)
        return self.dialect.setpoint_timeout_default_s if value is None or value <= 0.0 else value

    def restore_setpoint_timeout(self) -> None:
        """Put back the setpoint timeout bring-up changed (ArduPilot keeps parameters over a reboot)."""
        name = self.dialect.setpoint_timeout_param
        now = self.tel.params.get(name)
        if self.timeout_was_s is not None and now is not None and abs(now - self.timeout_was_s) > 1e-3:
            with contextlib.suppress(OSError):  # an autopilot already gone keeps what it has
                self.link.param_set(name, self.timeout_was_s)
                self.emit("setpoint_timeout_restored", param=name, now_s=self.timeout_was_s)

    # -- control --------------------------------------------------------------------------------

    def due(self, now_s: float) -> int | None:
        """The telemetry time (ms) of a step to answer now, or None (swarm.node.schedule)."""
        t = self.tel.position_time_ms
        ring = self.cfg.mission.border_source is BorderSource.DISTANCE_SENSOR
        # Lockstep: a step waits for the whole ring of its time (but PX4's stream before OFFBOARD does not).
        ring_ready = not (ring and self.phase is not Phase.STREAMING) or (t is not None and self.tel.ring_complete(t))
        self.sched, t, answer = schedule.due(self.sched, t, now_s, self.phase, ring_ready, self.pace)
        if answer is not None:
            self.table.counts["ticks"] += 1
            if answer.stale:
                self.table.counts["stale_ticks"] += 1
            else:
                self.table.counts["answer_delay_us"] += round(answer.delay_s * 1e6 * self.cfg.speedup)  # autopilot s
                self.table.counts["late_ticks"] += answer.late(self.pace)
        return t

    def control(self, now_s: float) -> None:
        if self.sched.pending_ms is not None:
            ready = self.neighbours_in(self.sched.pending_ms)
            self.sched, waited, timed_out = schedule.settle_pending(self.sched, now_s, ready)
            self.table.counts["neighbour_wait_timeout"] += timed_out
            if waited is not None:
                self.act(waited, now_s)
            return
        t = self.due(now_s)
        if t is None:
            return
        if self.lost:
            # No heartbeat from the autopilot: do not steer a vehicle we cannot see; its own failsafe
            # (GUIDED timeout) holds it, and we resume when it is back.
            self.table.counts["skipped_autopilot_lost"] += 1
            return
        self.sched = schedule.answered(self.sched, t)
        k = self.step_index(t)
        if self.phase is Phase.FLYING and self.answered_step is not None and k > self.answered_step:
            # A step whose telemetry never came: the setpoint before was held (by the autopilot, or by a relay
            # answering for us) for every period in between. The filter plans each command for as long.
            gap = float(k - self.answered_step)
            self.hold_periods = max(
                gap, 1.0 + (self.hold_periods - 1.0) * math.exp(-self.cfg.mission.period_s / HOLD_MEMORY_S)
            )
            if gap >= 2.0:
                self.mark_lossy(k)
        self.answered_step = k
        self.timing = self.measure(now_s)
        self.update_estimate()
        if self.phase is Phase.FLYING and self.setpoint_missed():
            self.table.counts["setpoints_missed"] += 1
            self.mark_lossy(k)
        self.broadcast(k, now_s)
        agreeing = self.phase in (Phase.HOVER, Phase.RELEASED)  # a released UAV still knows when the flight ends
        if agreeing and self.start_step is None and len(self.airborne_since) == self.cfg.mission.n:
            self.start_step = max(self.airborne_since.values()) + START_MARGIN_STEPS
            self.emit("law_start_agreed", step=self.start_step)
        if self.phase is Phase.HOVER and self.hover_step is None:
            self.hover_step = k
        # In lockstep the law's first command answers a step of a vehicle already lockstepped by a hover
        # setpoint: the autopilot then flies it for that whole step, however late the bring-up brought it.
        joined = not self.cfg.lockstep or (self.hover_step is not None and k > self.hover_step)
        if self.phase is Phase.HOVER and self.start_step is not None and k >= self.start_step and joined:
            self.set_phase(Phase.FLYING, now_s)
            self.law_step0 = k
            self.emit("law_start", step=k, time_ms=t, wall_time=self.clock.wall())
        if self.phase is Phase.RELEASED and self.law_step0 is None and k >= (self.start_step or math.inf):
            self.law_step0 = k  # released before the law started: its flight still ends with the others'
        if self.phase is Phase.FLYING and self.cfg.lockstep and not self.neighbours_in(t):
            self.sched = schedule.hold_for_neighbours(self.sched, t, now_s, self.cfg.peer_wait_s)
            return
        self.act(t, now_s)

    def neighbours_in(self, time_ms: int) -> bool:
        """Has the state of this step arrived from every UAV the law waits for (swarm.node.chain.waited_for)?"""
        return chain.all_in(self.peer_io.arrived, self.step_index(time_ms), self.waited_for())

    def waited_for(self) -> list[int]:
        m = self.cfg.mission
        return chain.waited_for(self.cfg.uav, m.n, self.cfg.role, self.planner is not None, self.out_of_swarm)

    def vanished(self, j: int) -> bool:
        """Heard once, silent for ``vanished_after_s`` now: in lockstep in steps (swarm.node.chain)."""
        if self.cfg.lockstep:
            k = self.step_index(self.tel.position_time_ms or 0)
            return chain.vanished_by_steps(
                self.heard_steps.get(j, ()), k, self.cfg.mission.period_s, self.vanished_after_s
            )
        age = None if self.table.newest(j) is None else self.table.age(j, self.peer_clock(self.clock.now()))
        return chain.vanished_by_age(age, self.vanished_after_s)

    def chain_neighbours(self) -> list[int]:
        return chain.chain_neighbours(self.cfg.uav, self.cfg.mission.n, self.cfg.role, self.out_of_swarm)

    def broadcast(self, step: int, now_s: float) -> None:
        released = self.phase is Phase.RELEASED
        # A released vehicle: where it is and what it flies as measured (no command of ours moves it).
        x, y = self.fix() if released else self.position()
        heading, speed = float(self.command.heading_rad[0]), float(self.command.speed_m_s[0])
        if released:
            vel = self.flown_velocity() or (0.0, 0.0)
            heading, speed = math.atan2(vel[1], vel[0]), math.hypot(vel[0], vel[1])
        flags = StateFlags.NONE
        if self.airborne() and self.phase in (Phase.HOVER, Phase.FLYING, Phase.RELEASED):
            flags |= StateFlags.AIRBORNE
            self.airborne_since.setdefault(self.cfg.uav, step)
        if self.phase is Phase.FLYING:
            flags |= StateFlags.FLYING_LAW
        if released:
            flags |= StateFlags.NOT_COOPERATING
        if self.lost:
            flags |= StateFlags.AUTOPILOT_LOST
        # Flying on the wall clock, where the vehicle will be when this step's setpoint acts (and the vehicle has
        # followed it): its commands in flight carry it there, which no peer knows; from that instant it flies
        # the command sent. A peer with a latency of periods would otherwise be placed along the wrong command.
        m = self.cfg.mission
        ahead_s = 0.0
        if self.phase is Phase.FLYING and not self.cfg.lockstep and m.safety.prediction:
            ahead_s = self.timing.latency_s
            response_s = margins.response_time_s(m)
            x, y = self.predicted_self(x, y, ahead_s, response_s)
            ahead_s += response_s
        # The instant the position is for, on the clock the swarm shares (the module's docstring): when it was
        # measured, or that much later.
        if self.cfg.lockstep:
            stamp = step * m.period_s
        elif self.timing.sample_gps_s is not None:
            stamp = self.timing.sample_gps_s + ahead_s
            flags |= StateFlags.GPS_TIME
        else:
            stamp = self.timing.sample_wall_s + ahead_s / self.cfg.speedup
        self.peer_io.send(
            PeerState(
                self.cfg.uav,
                self.seq,
                step,
                stamp,
                x,
                y,
                heading,
                speed,
                flags,
                self.tel.system_id or 0,
                self.beacon,
            )
        )
        self.seq += 1

    def view(self, now_s: float) -> View:
        m = self.cfg.mission
        mx, my = self.position()
        if m.border_source is BorderSource.MAP:
            borders = map_borders(m, mx, my)
            feet = [p for p in (borders.upper, borders.lower) if p is not None]
            feet.sort(key=lambda p: math.hypot(p[0] - mx, p[1] - my))
        else:
            if self.tel.position_time_ms is not None:
                self.fixes[self.tel.position_time_ms] = (mx, my)
                for old in [k for k in self.fixes if k < self.tel.position_time_ms - 1000.0 * RING_MEMORY_S]:
                    del self.fixes[old]
            ring = beams_in_valley_frame(
                self.tel,
                self.heading(),
                within_ms=500.0 * m.period_s,
                site=m.site,
                fixes=self.fixes,
                velocity=self.flown_velocity(),
            )
            feet = border_points(mx, my, ring, m.sensing_radius_m)
            # With a plan the borders are told apart by where they lie from the main heading (planned.py).
            borders = split(mx, my, feet)
        # The instant this step's setpoint will act, counted from when the position was measured, and how long
        # the vehicle then takes to follow it: where the law and the filter see every UAV.
        lead = self.timing.latency_s if m.safety.prediction else 0.0
        response = margins.response_time_s(m) if m.safety.prediction else 0.0
        x, y = self.predicted_self(mx, my, lead, response)
        lead += response  # the neighbours: along what they fly, all the way
        k = self.step_index(self.tel.position_time_ms or 0)
        newest = {j: st for j in range(1, m.n + 1) if j != self.cfg.uav and (st := self.table.newest(j)) is not None}
        ages = {j: self.peer_age_s(st, k) for j, st in newest.items()}
        step_s = (self.tel.position_time_ms or 0) / 1000.0
        for peer, state in newest.items():
            self.peer_lag.observe(peer, state.seq, step_s, ages[peer])
        if self.cfg.lockstep:
            # By the steps the states are of, not by when they came: a lockstep run must not depend on timing.
            # A link that delays every state makes them all that much older: fresh is by the age beyond its lag.
            fresh = {
                j: st for j, st in newest.items() if ages[j] - self.peer_lag.lag_s(j, step_s) <= self.table.max_age_s
            }
        else:
            fresh = {j: st for j in newest if (st := self.table.fresh(j, self.peer_clock(now_s))) is not None}
        others = view.fuse(
            self.seeing,
            self.tel,
            (mx, my),
            (x, y),
            lead,
            newest,
            ages,
            fresh,
            set(self.waited_for()),
            self.cooperating,
            self.released,
            lambda j, age_s: self.peer_lag.missed(j, step_s, age_s, m.period_s),
        )
        self.table.counts["peer_missed_step"] += others.missed_steps
        if self.phase is Phase.FLYING:
            for age_s in others.ages_s:
                self.peer_age = self.peer_age.add(age_s)
        heard = others.heard
        prev_j, next_j = chain.links(self.cfg.uav, m.n, self.cfg.role, self.out_of_swarm)
        if (prev_j, next_j) != self.links:
            if chain.relinked(self.links, (prev_j, next_j), self.cfg.uav):
                self.emit("relinked", prev=prev_j, next=next_j)
            self.links = (prev_j, next_j)
        return View(
            x,
            y,
            borders,
            others.sensed,
            None if prev_j is None else heard.get(prev_j),
            None if next_j is None else heard.get(next_j),
            others.partner,
            feet,
            others.stopped,
            others.near,
            None if (x, y) == (mx, my) else (mx, my),
        )

    def cooperating(self, st: PeerState) -> bool:
        """A peer (its state fresh) that flies the law, and so runs the safety filter too. Its state of the
        agreed start step was sent just before it began to fly: it counts."""
        if st.flags & (StateFlags.AUTOPILOT_LOST | StateFlags.NOT_COOPERATING):
            return False
        starting = self.start_step is not None and st.step >= self.start_step and st.flags & StateFlags.AIRBORNE
        return bool(st.flags & StateFlags.FLYING_LAW or starting)

    def predicted_self(self, x_m: float, y_m: float, lead_s: float, response_s: float) -> tuple[float, float]:
        """Where this UAV will be when this step's setpoint acts: carried along the command it flies until
        then over ``lead_s``, and, a vehicle being slow to follow a new setpoint, along its measured velocity
        for its response time."""
        if lead_s != 0.0:
            sample_s = (self.tel.position_time_ms or 0) / 1000.0
            dx, dy = self.motion_s(sample_s, sample_s + lead_s)
            x_m, y_m = x_m + dx, y_m + dy
        vn, ve = self.tel.vel_ned_m_s[0], self.tel.vel_ned_m_s[1]
        if response_s > 0.0 and math.isfinite(vn) and math.isfinite(ve):
            vx, vy = frames.ned_to_valley(self.cfg.mission.site, vn, ve)
            x_m, y_m = x_m + float(vx) * response_s, y_m + float(vy) * response_s
        return x_m, y_m

    def motion_s(self, start_s: float, end_s: float) -> tuple[float, float]:
        """How far the commands sent will have moved the vehicle between two instants of the autopilot's clock:
        each flies from when it acts (its position's measurement time plus its latency, as measured when it was
        sent) until the next acts. With a latency longer than a period, more than one command is on its way."""
        h, v = float(self.command.heading_rad[0]), float(self.command.speed_m_s[0])
        sent = list(self.sent) or [(start_s, v * math.cos(h), v * math.sin(h))]
        dx = dy = 0.0
        for k, (acts_s, vx, vy) in enumerate(sent):
            lo = start_s if k == 0 else max(start_s, acts_s)
            hi = end_s if k + 1 == len(sent) else min(end_s, sent[k + 1][0])
            if hi > lo:
                dx, dy = dx + vx * (hi - lo), dy + vy * (hi - lo)
        return dx, dy

    def measure(self, now_s: float) -> StepTiming:
        """This step's timing (the module's docstring says what each figure is). Without a TIMESYNC answer
        yet the position counts as measured when it arrived (the downlink's delay is then missed)."""
        if self.cfg.lockstep:
            return StepTiming()
        tel = self.tel
        sample_boot_s = (tel.position_time_ms or 0) / 1000.0
        now_boot_s = tel.timesync.remote_at(now_s)
        sample_local_s = tel.timesync.local_at(sample_boot_s)
        if now_boot_s is None or sample_local_s is None:
            self.table.counts["steps_without_timesync"] += 1
            sample_local_s = tel.position_received_s if tel.position_received_s is not None else now_s
            age_s = (now_s - sample_local_s) * self.cfg.speedup
        else:
            age_s = now_boot_s - sample_boot_s
        latency_s = age_s + (tel.timesync.one_way_s or 0.0)
        gps_s = None
        if tel.gps_offset_us is not None and tel.position_time_ms is not None:
            gps_s = (tel.position_time_ms * 1000 + tel.gps_offset_us) * 1e-6
        return StepTiming(
            age_s,
            latency_s,
            gps_s,
            self.clock.wall() - (now_s - sample_local_s),
        )

    def peer_clock(self, now_s: float) -> float:
        """The clock peer states age on, in the autopilot's seconds (what the ages and fault delays are
        stated in): simulated time in lockstep (a wall second is many steps there), the wall clock times the
        simulator's speed-up otherwise (1 in the field)."""
        return (self.tel.position_time_ms or 0) / 1000.0 if self.cfg.lockstep else now_s * self.cfg.speedup

    def peer_age_s(self, st: PeerState, step: int) -> float:
        """How much older a peer's position is than ours (this step's; negative for one it broadcast ahead, for
        when its setpoint acts), in the autopilot's seconds: in steps
        of the shared clock in lockstep; in the field by the measurement times both stamp, on GPS time or,
        without it, on the controllers' wall clocks (as well synchronised as those are). A peer on GPS time
        while we have none: how long ago its state came."""
        if self.cfg.lockstep:
            return max(0.0, (step - st.step) * self.cfg.mission.period_s)
        t = self.timing
        if not st.flags & StateFlags.GPS_TIME:
            age_s = (t.sample_wall_s - st.time_s) * self.cfg.speedup
        elif t.sample_gps_s is not None:
            age_s = t.sample_gps_s - st.time_s
        else:
            self.table.counts["peer_age_by_arrival"] += 1
            age_s = self.table.age(st.sender, self.peer_clock(self.clock.now()))
        return min(max(age_s, -5.0), 5.0)

    def steer(self, step: int, now_s: float) -> View:
        """This period's command (into ``self.command``), and the view it came from."""
        m = self.cfg.mission
        if self.planner is not None:
            # As the engine: the peers' beacons of the last period first, then sense in the frame that gives.
            self.planner = plan.receive(self.planner, m.plan, self.inbox, step)
            self.inbox = []
        v = self.view(now_s)
        if m.baseline is not None:
            self.command = baseline.command(1, m.plan.heading.initial_rad, m.baseline.speed_m_s)
        elif self.planner is None:
            self.command = law.step(observation_for(v, self.cfg.role, self.command), m.law)
        else:
            self.command = self.planned_command(v, step)
        return v

    def planned_command(self, v: View, step: int) -> Command:
        m = self.cfg.mission
        assert self.planner is not None
        was = self.planner
        bv = planned.border_view(m, was, uav=self.cfg.uav, x_m=v.x_m, y_m=v.y_m, sensed=v.border_feet)
        nan = (math.nan, math.nan)
        prev, nxt, partner = v.prev or nan, v.next or nan, v.partner or nan
        nb = planned.Neighbours(
            np.array([prev[0]]),
            np.array([prev[1]]),
            np.array([nxt[0]]),
            np.array([nxt[1]]),
            np.array([partner[0]]),
            np.array([partner[1]]),
            np.zeros(len(v.uavs), dtype=np.intp),
            np.array([u[0] for u in v.uavs], dtype=float),
            np.array([u[1] for u in v.uavs], dtype=float),
        )
        (self.planner,), (self.beacon,), command, guarded = planned.period(
            [was],
            m,
            step=step,
            uav=[self.cfg.uav],
            x_m=np.array([v.x_m]),
            y_m=np.array([v.y_m]),
            heading_rad=self.command.heading_rad,
            speed_m_s=self.command.speed_m_s,
            view=bv,
            neighbours=nb,
        )
        now = self.planner
        if now.heading.agreed != was.heading.agreed:
            h = now.heading.agreed
            self.emit("main_heading", step=step, epoch=h.epoch, heading_rad=h.heading_rad, proposer=h.proposer)
        if now.law_on and not was.law_on:
            self.emit("plan_law_on", step=step)
        if bool(guarded[0]):
            self.table.counts["guarded"] += 1
        return command

    def contain(self, v: View, frame_rad: float) -> None:
        """Whether the UAV is outside the valley now, from where it was measured (swarm/core/containment.py)."""
        m = self.cfg.mission
        was = self.contained.outside
        x, y = v.measured_m
        # A crossed border out of sight is flown back to for as long as crossing the sensor's range at the
        # way-back speed takes.
        memory = math.ceil(m.sensing_radius_m / (m.law.cruise_speed_x_m_s * m.period_s))
        self.contained = containment.update(self.contained, x, y, v.border_feet, frame_rad, memory)
        if self.contained.outside != was:
            self.emit("outside" if self.contained.outside else "back_inside", x=round(x, 2), y=round(y, 2))

    def way_back(self, before: Command) -> Command:
        """The command, or while the UAV is outside the valley the way back in."""
        m = self.cfg.mission
        back = containment.way_back_rad(self.contained)
        if back is None:
            return self.command
        self.table.counts["steps_outside"] += 1
        h0 = float(before.heading_rad[0])
        turn = max(-m.law.max_turn_rad, min(m.law.max_turn_rad, wrap_angle(back - h0)))
        speed = min(m.law.speed_max_m_s, max(m.law.speed_min_m_s, m.law.cruise_speed_x_m_s))
        return Command(np.array([wrap_angle(h0 + turn)]), np.array([speed]))

    def safe(self, v: View, before: Command, frame_rad: float) -> Command:
        """The law's command through the safety filter (swarm.node.safety_step), with this step's measurements."""
        k = self.step_index(self.tel.position_time_ms or 0)
        out = safety_step.filter_step(
            self.cfg.mission,
            v,
            self.command,
            before,
            frame_rad,
            contained=self.contained,
            position_time_s=(self.tel.position_time_ms or 0) / 1000.0,
            latency_s=self.timing.latency_s,
            hold_periods=self.hold_periods,
            lossy=self.lossy_until_step is not None and k <= self.lossy_until_step,
            setpoint_timeout_s=self.setpoint_timeout_s(),
            expected=self.expected,
            residual_m=self.residual_m,
            flown_velocity=self.flown_velocity(),
            heading_rad=self.heading(),
            lockstep=self.cfg.lockstep,
            trace=self.trace_out is not None,
        )
        self.residual_m = out.residual_m
        self.traced.update(out.trace)
        below_min = float(out.command.speed_m_s[0]) < self.cfg.mission.law.speed_min_m_s
        self.tally = self.tally.add(out.corrected, out.correction_m_s, out.infeasible, below_min)
        self.table.counts["safety"] += out.corrected
        return out.command

    def act(self, time_ms: int, now_s: float) -> None:
        m = self.cfg.mission
        if self.phase is Phase.RELEASED:
            self.watch_step(time_ms, now_s)
            return
        if self.phase is Phase.FLYING:
            before = self.command
            self.telemetry_age = self.telemetry_age.add(self.timing.telemetry_age_s)
            self.latency = self.latency.add(self.timing.latency_s)
            v = self.steer(self.step_index(time_ms), now_s)
            frame = m.plan.heading.initial_rad if self.planner is None else self.planner.frame_rad
            self.contain(v, frame)
            law_flies = m.baseline is None and (self.planner is None or self.planner.law_on)
            if m.safety.filter and law_flies:
                self.command = self.safe(v, before, frame)
            elif v.stopped and not m.safety.filter:
                self.command, avoided = guard.avoid_stopped(
                    x_m=v.x_m,
                    y_m=v.y_m,
                    before=before,
                    command=self.command,
                    frame_rad=frame,
                    stopped=v.stopped,
                    law=m.law,
                    safety_radius_m=m.safety_radius_m,
                    period_s=m.period_s,
                )
                if avoided:
                    self.table.counts["avoided_stopped"] += 1
            self.command = self.way_back(before)
            heading, speed = float(self.command.heading_rad[0]), float(self.command.speed_m_s[0])
            vn, ve = frames.velocity_ned(m.site, heading, speed)
            yaw = float(frames.heading_to_yaw(m.site, heading))
            self.link.velocity((float(vn), float(ve), self.climb_rate()), yaw, time_ms)
            acts_s = time_ms / 1000.0 + self.timing.latency_s
            self.sent.append((acts_s, speed * math.cos(heading), speed * math.sin(heading)))
            self.expected = (v.x_m, v.y_m, speed * math.cos(heading), speed * math.sin(heading), acts_s)
            self.steps_flown += 1
            if self.trace_out is not None:
                mx, my = v.measured_m
                self.trace_out.write(
                    json.dumps(
                        {
                            "step": self.step_index(time_ms),
                            "time_ms": time_ms,
                            "x": round(v.x_m, 3),
                            "y": round(v.y_m, 3),
                            "measured": [round(mx, 3), round(my, 3)],
                            "latency_s": round(self.timing.latency_s, 4),
                            "telemetry_age_s": round(self.timing.telemetry_age_s, 4),
                            "command": [round(heading, 4), round(speed, 4)],
                            **self.traced,
                        }
                    )
                    + "\n"
                )
                self.traced = {}
            if self.steps_flown % 20 == 0 or self.steps_flown == 1:
                self.link.flush_log()  # a killed controller leaves a tlog up to the last 20 steps
                if self.trace_out is not None:
                    self.trace_out.flush()
                x, y = v.measured_m
                k = self.step_index(time_ms)
                self.emit("progress", step=k, flown=self.steps_flown, x=round(x, 2), y=round(y, 2))
            # In lockstep the mission lasts its steps of the autopilot's clock, however many of them reached
            # us (a lossy link drops some); on the wall clock every tick is a step.
            last = self.law_step0 is not None and self.step_index(time_ms) - self.law_step0 + 1 >= m.steps
            if self.steps_flown >= m.steps or (self.cfg.lockstep and last):
                self.link.flush_log()
                extra: dict[str, Any] = {}
                if self.planner is not None:
                    walls = plan.virtual_walls(self.planner, m.plan)
                    extra["virtual_borders"] = [[list(p) for p in w.points] for w in walls]
                self.emit_done(**extra)
                self.set_phase(Phase.DONE, now_s)
            return
        # Hold: zero horizontal velocity, the current yaw; PX4 climbs to the mission altitude this way.
        yaw = self.tel.yaw_rad if math.isfinite(self.tel.yaw_rad) else 0.0
        vd = self.climb_rate() if self.phase not in (Phase.STREAMING, Phase.ARMING) else 0.0
        self.link.velocity((0.0, 0.0, vd), yaw, time_ms)

    def emit_done(self, **extra: Any) -> None:
        """The "done" event: steps flown, counters, timing, the filter's tally, what was rejected."""
        self.emit(
            "done",
            flown=self.steps_flown,
            counts={**self.table.counts, **self.peer_io.bad, **self.peer_io.fault_counts()},
            link=dict(self.tel.counts),
            timing=self.timing_figures(),
            safety=self.tally.as_dict(),
            rejected=self.rejected_counts(),
            **extra,
        )

    def timing_figures(self) -> dict[str, Any]:
        """The "done" event's ``timing`` (result.json's ``timing.per_uav``), in the autopilot's seconds."""
        ts = self.tel.timesync
        clock = "gps" if self.tel.gps_offset_us is not None else "wall"
        return {
            "clock": "lockstep" if self.cfg.lockstep else clock,
            "telemetry_age_s": self.telemetry_age.as_dict(),
            "latency_s": self.latency.as_dict(),
            "peer_age_s": self.peer_age.as_dict(),
            "one_way_s": None if ts.one_way_s is None else round(ts.one_way_s, 6),
            "round_trip_min_s": None if ts.round_trip_s is None else round(ts.round_trip_s, 6),
            "timesync_exchanges": len(ts.exchanges),
        }

    def climb_rate(self) -> float:
        """Down-velocity that holds the mission altitude (a gentle P loop; zero on the stub)."""
        err = self.cfg.mission.site.altitude_m - self.tel.relative_alt_m
        if not math.isfinite(err):
            return 0.0
        return float(-np.clip(0.8 * err, -1.5, 1.5)) if abs(err) > 0.05 else 0.0

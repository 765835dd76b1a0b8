"""The view: what one UAV sees at one step, fused from its own telemetry, its peers' states, the ADS-B traffic its
autopilot reports and dead reckoning, in the valley frame; and the law's observation made of it.

Pure: :func:`fuse` takes the telemetry's traffic, the peers' states with their ages, and what the chain says
(whom the step waited for, who let go of its vehicle) and gives the vehicles the law and the safety filter see;
the controller gathers those inputs (its peer table, its clock) and keeps the counts it returns. The ring of
range beams is turned into the valley frame here too (:func:`beams_in_valley_frame`).

In lockstep everything is decided by the steps states are of and by this telemetry burst, never by when
packets came: a run must not depend on process timing.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass, field

import numpy as np

from swarm.core import frames, law
from swarm.core.law import Command, Role
from swarm.core.sensing import Beam, BorderPoints
from swarm.mavlink.link import Telemetry, Traffic
from swarm.mission.loader import Mission
from swarm.net.protocol import PeerState


@dataclass(frozen=True)
class Near:
    """A vehicle within R_s (valley frame, where it will be when this step's setpoint acts, with prediction)."""

    x_m: float
    y_m: float
    vel_x_m_s: float
    vel_y_m_s: float
    age_s: float  # how much older what we know of its position is than our own (0: the sensor's, this burst)
    speed_m_s: float
    cooperating: bool  # it flies the law (and the filter): a fresh state, FLYING_LAW, its autopilot not lost


@dataclass(frozen=True)
class View:
    """One UAV's picture of the world at one step, in the valley frame."""

    x_m: float
    y_m: float
    borders: BorderPoints
    uavs: list[tuple[float, float]]  # other UAVs it senses
    prev: tuple[float, float] | None  # chain neighbours, as heard
    next: tuple[float, float] | None
    partner: tuple[float, float] | None  # the other extreme UAV, while linked
    border_feet: list[tuple[float, float]] = field(default_factory=list)  # every sensed border point, nearest first
    stopped: list[tuple[float, float]] = field(default_factory=list)  # sensed vehicles that hover: obstacles
    near: list[Near] = field(default_factory=list)  # the vehicles of ``uavs``, as the safety filter takes them
    measured: tuple[float, float] | None = None  # where the telemetry put the UAV (x_m, y_m: predicted), if not there

    @property
    def measured_m(self) -> tuple[float, float]:
        return self.measured if self.measured is not None else (self.x_m, self.y_m)

    @property
    def partner_x_m(self) -> float | None:
        return None if self.partner is None else self.partner[0]


def observation_for(view: View, role: Role, previous: Command) -> law.Observation:
    """The law's observation of one UAV (a batch of one)."""
    nan = math.nan
    up = view.borders.upper or (nan, nan)
    low = view.borders.lower or (nan, nan)
    prev = view.prev or (nan, nan)
    nxt = view.next or (nan, nan)
    return law.observe(
        x_m=[view.x_m],
        y_m=[view.y_m],
        heading_rad=previous.heading_rad,
        speed_m_s=previous.speed_m_s,
        role=[int(role)],
        upper_x_m=[up[0]],
        upper_y_m=[up[1]],
        lower_x_m=[low[0]],
        lower_y_m=[low[1]],
        prev_x_m=[prev[0]],
        prev_y_m=[prev[1]],
        next_x_m=[nxt[0]],
        next_y_m=[nxt[1]],
        partner_x_m=[nan if view.partner_x_m is None else view.partner_x_m],
        uav_owner=np.zeros(len(view.uavs), dtype=np.intp),
        uav_x_m=[u[0] for u in view.uavs],
        uav_y_m=[u[1] for u in view.uavs],
    )


def predicted(st: PeerState, age_s: float) -> tuple[float, float]:
    """A peer's position carried forward along its last command (dead reckoning) over ``age_s``: a late
    or lost message then costs an extrapolation error, not a whole step of stale position."""
    return (
        st.x_m + st.speed_m_s * age_s * math.cos(st.heading_rad),
        st.y_m + st.speed_m_s * age_s * math.sin(st.heading_rad),
    )


def traffic_velocity(site: frames.Site, tr: Traffic) -> tuple[float, float, float]:
    """A traffic report's velocity in the valley frame and its speed; 0 where the report has none."""
    if not (math.isfinite(tr.speed_m_s) and math.isfinite(tr.yaw_rad)):
        return 0.0, 0.0, 0.0
    vn, ve = tr.speed_m_s * math.cos(tr.yaw_rad), tr.speed_m_s * math.sin(tr.yaw_rad)
    vx, vy = frames.ned_to_valley(site, vn, ve)
    return float(vx), float(vy), tr.speed_m_s


def _fix_at(fixes: dict[int, tuple[float, float]], time_ms: int) -> tuple[float, float] | None:
    """Where the UAV was at ``time_ms``: its fix then, or between the fixes before and after (a position report
    that came but was not answered, a newer one already in)."""
    if time_ms in fixes:
        return fixes[time_ms]
    before = max((k for k in fixes if k < time_ms), default=None)
    after = min((k for k in fixes if k > time_ms), default=None)
    if before is None or after is None:
        return None
    w = (time_ms - before) / (after - before)
    (x0, y0), (x1, y1) = fixes[before], fixes[after]
    return x0 + w * (x1 - x0), y0 + w * (y1 - y0)


# A beam lost since (its datagram lost, a burst or two in a row) is still seen for this long from where it was
# taken: the border it hit has not moved, and the UAV's estimate of its own motion over it is good to decimetres.
RING_MEMORY_S = 2.0


def beams_in_valley_frame(
    tel: Telemetry,
    heading_rad: float,
    within_ms: float | None = None,
    site: frames.Site | None = None,
    fixes: dict[int, tuple[float, float]] | None = None,
    velocity: tuple[float, float] | None = None,
) -> list[Beam]:
    """The ring in beam-id order, each beam's direction turned into the valley frame.

    With ``within_ms`` and the ``site``, each beam is placed by the yaw of its own time (the messages of a burst
    come in any order, and a beam turned by another time's yaw shows a border below as one ahead); a beam
    measured further than ``within_ms`` from the position reads as unknown, unless ``fixes`` (where the UAV was
    at each position time, valley frame) has where it was taken from, up to RING_MEMORY_S back: its hit, a point
    of the border, is then seen from where the UAV is now (the position's own time:
    ``fixes[tel.position_time_ms]``), and the ring is put in the order of the bearings. Where that position
    report was lost, the UAV was where its ``velocity`` (valley frame) brings it back to from here."""
    t = tel.position_time_ms
    here = None if fixes is None or t is None else fixes.get(t)
    out = []
    moved = False
    placed: dict[int, tuple[float, float] | None] = {}
    for _, b in sorted(tel.beams.items()):
        # A beam yaw_offset radians clockwise from the nose points at heading - offset (headings CCW).
        if within_ms is None or site is None or t is None:
            out.append(Beam(heading_rad - b.yaw_offset_rad, b.distance_m))
            continue
        # The yaw may not have come yet (a burst read as it arrives): the last one, a period old, carried on at
        # its yaw rate.
        yaw = tel.yaw_at(b.time_boot_ms, 3.0 * within_ms)
        if yaw is None:
            out.append(Beam(heading_rad - b.yaw_offset_rad, None))
            continue
        direction = float(frames.yaw_to_heading(site, yaw)) - b.yaw_offset_rad
        if b.time_boot_ms == t or (abs(b.time_boot_ms - t) <= within_ms and here is None):
            out.append(Beam(direction, b.distance_m))
            continue
        age_ms = t - b.time_boot_ms
        if fixes is None or age_ms > RING_MEMORY_S * 1000.0:
            then = None
        else:
            if b.time_boot_ms not in placed:  # a burst's beams share their time: one look-up each
                placed[b.time_boot_ms] = _fix_at(fixes, b.time_boot_ms)
            then = placed[b.time_boot_ms]
        if then is None and here is not None and velocity is not None and abs(age_ms) <= 3.0 * within_ms:
            back_s = age_ms / 1000.0
            then = (here[0] - velocity[0] * back_s, here[1] - velocity[1] * back_s)
        if here is None or then is None or b.distance_m is None:
            # Taken from somewhere else, unknown where: it would show a border where there is none.
            out.append(Beam(direction, None))
            continue
        hx = then[0] + b.distance_m * math.cos(direction) - here[0]
        hy = then[1] + b.distance_m * math.sin(direction) - here[1]
        out.append(Beam(math.atan2(hy, hx), math.hypot(hx, hy)))
        moved = True
    if moved:
        # Hits seen from elsewhere are in another order around the UAV: the ring in the order of their bearings.
        out.sort(key=lambda b: b.direction_rad % (2.0 * math.pi))
    return out


def map_borders(mission: Mission, x_m: float, y_m: float) -> BorderPoints:
    """Barrier-sensor readings synthesised from borders known in advance (``sensing.borders: map``)."""
    r = mission.sensing_radius_m
    pts = []
    for border in (mission.valley.upper, mission.valley.lower):
        near = border.nearest(np.array([x_m]), np.array([y_m]), r)
        ok = bool(np.isfinite(near.distance_m[0]))
        pts.append((float(near.x_m[0]), float(near.y_m[0])) if ok else None)
    return BorderPoints(pts[0], pts[1])


@dataclass(frozen=True)
class Seeing:
    """What the view needs of the mission and of this UAV, fixed for a flight."""

    uav: int
    n: int
    role: Role
    lockstep: bool
    site: frames.Site
    sensing_radius_m: float  # R_s
    sync_range_m: float  # the extreme UAVs' partner is heard within this range
    speed_min_m_s: float  # v_min: a vehicle flying the law never goes slower

    @classmethod
    def of(cls, mission: Mission, uav: int, role: Role, lockstep: bool) -> Seeing:
        return cls(
            uav,
            mission.n,
            role,
            lockstep,
            mission.site,
            mission.sensing_radius_m,
            mission.sync_range_m,
            mission.law.speed_min_m_s,
        )


@dataclass(frozen=True)
class Others:
    """The other vehicles as this UAV sees them at one step."""

    sensed: list[tuple[float, float]]  # every vehicle within R_s, the sensor's first
    near: list[Near]  # the same, as the safety filter takes them (a vehicle that missed a step twice)
    stopped: list[tuple[float, float]]  # sensed vehicles that hover: obstacles
    heard: dict[int, tuple[float, float]]  # each peer where its state or the sensor puts it
    partner: tuple[float, float] | None  # the other extreme UAV, while linked
    missed_steps: int  # traffic of peers that missed a step (the "peer_missed_step" count)
    ages_s: list[float] = field(default_factory=list)  # the ages of the peer states taken (the peer_age figure)


def fuse(
    see: Seeing,
    tel: Telemetry,
    measured: tuple[float, float],
    at: tuple[float, float],
    lead_s: float,
    newest: Mapping[int, PeerState],
    ages_s: Mapping[int, float],
    fresh: Mapping[int, PeerState],
    waited: Collection[int],
    cooperating: Callable[[PeerState], bool],
    released: Callable[[int], bool],
    missed_step: Callable[[int, float], bool],
) -> Others:
    """The other vehicles, from the sensor first and then the network. ``measured`` is where the telemetry puts
    this UAV, ``at`` where the law sees it (predicted over ``lead_s`` with prediction on); ``newest`` each peer's
    newest state, ``ages_s`` how much older its position is than ours, ``fresh`` the states young enough to use;
    ``waited`` the peers this step waited for (lockstep); ``cooperating`` whether a peer flies the law and its
    filter; ``released`` whether a peer's controller let go of its vehicle; ``missed_step`` whether a state that old
    means the peer missed a step (its age beyond its link's usual lag, swarm.node.lag)."""
    site = see.site
    mx, my = measured
    x, y = at
    lead = lead_s
    by_sysid = {st.autopilot_sysid: j for j, st in newest.items() if st.autopilot_sysid}
    # The barrier sensor first: the traffic reports of this telemetry burst (what the autopilot saw at
    # this step, whoever's controller is alive), so a lockstep run does not depend on packet timing.
    sensed: list[tuple[float, float]] = []
    near: list[Near] = []
    seen: dict[int, tuple[float, float]] = {}  # moving vehicles, by ICAO address (its system id)
    stopped: list[tuple[float, float]] = []
    missed_steps = 0
    for icao, tr in tel.traffic.items():
        if icao == tel.system_id or tr.position_seq < tel.position_seq - 1:
            continue
        n, e = frames.geodetic_to_ned(site, tr.lat_deg, tr.lon_deg)
        tx, ty = (float(v) for v in frames.ned_to_valley(site, n, e))
        if math.hypot(tx - mx, ty - my) > see.sensing_radius_m:
            continue
        # A vehicle flying the law never goes slower than v_min; one that hovers has lost its
        # controller and is an obstacle, not a neighbour.
        if tr.speed_m_s < 0.5 * see.speed_min_m_s:
            stopped.append((tx, ty))
            near.append(Near(tx, ty, 0.0, 0.0, 0.0, 0.0, False))
            sensed.append((tx, ty))
            continue
        j = by_sysid.get(icao)
        st = None if j is None else fresh.get(j)
        if st is not None and not see.lockstep:  # a peer: it says what it flies
            vx, vy = st.speed_m_s * math.cos(st.heading_rad), st.speed_m_s * math.sin(st.heading_rad)
            speed = st.speed_m_s
        else:
            # Only the sensor sees it, or lockstep: what the sensor says it flies, from this burst like its
            # position (whether the peer's state of this very step is in yet is a race).
            vx, vy, speed = traffic_velocity(site, tr)
        # A peer whose last state is older than a step (beyond its link's usual lag, swarm.node.lag) did
        # not answer it: its vehicle flies a setpoint not planned for now, and once none has reached it for
        # the autopilot's timeout it brakes where it is. Not our partner in the barrier then, and kept clear
        # of where it is as well as of where it goes. In lockstep only the peers waited for have a state of
        # each step for certain (or its wait timed out): another's may merely not have been read yet, and a
        # run must not depend on that.
        missed = j is not None and j in ages_s and missed_step(j, ages_s[j]) and (not see.lockstep or j in waited)
        if missed:
            missed_steps += 1
            near.append(Near(tx, ty, 0.0, 0.0, 0.0, 0.0, False))
        if st is not None and j is not None and not see.lockstep and ages_s[j] <= 0.0:
            # Its state is for an instant no earlier than this burst (where it will be once its own setpoint
            # acts, broadcast): that, carried along the command it sends, beats the sensor's fix carried
            # along it, which misses the commands still on their way to its autopilot.
            tx, ty = predicted(st, ages_s[j] + lead)
        elif lead != 0.0:
            tx, ty = tx + vx * lead, ty + vy * lead
        seen[icao] = (tx, ty)
        sensed.append((tx, ty))
        near.append(Near(tx, ty, vx, vy, 0.0, speed, st is not None and cooperating(st) and not missed))
    heard: dict[int, tuple[float, float]] = {}
    taken_ages: list[float] = []
    for j, last in newest.items():
        if ages_s[j] > 0 and last.autopilot_sysid in seen:
            # Its message of this step is late or lost (or it fell silent), but the sensor shows its
            # vehicle now (peers say their autopilot's system id): the sensor's position, not a guess.
            heard[j] = seen[last.autopilot_sysid]
            continue
        st = fresh.get(j)
        if st is not None:
            heard[j] = predicted(st, ages_s[j] + lead)
            taken_ages.append(ages_s[j])
    # Then the network: peers within R_s that the sensor does not show (no ADS-B on board, say).
    for j, pos in heard.items():
        close = math.hypot(pos[0] - x, pos[1] - y) <= see.sensing_radius_m
        if close and all(math.hypot(pos[0] - s[0], pos[1] - s[1]) > 1.0 for s in sensed):
            sensed.append(pos)
            st = fresh[j]  # a sensor position is in ``sensed`` already: this one came from the state
            vx, vy = st.speed_m_s * math.cos(st.heading_rad), st.speed_m_s * math.sin(st.heading_rad)
            near.append(Near(pos[0], pos[1], vx, vy, ages_s[j], st.speed_m_s, cooperating(st)))
    partner = None
    if see.role is not Role.MIDDLE:
        other = see.n if see.uav == 1 else 1
        close = other in heard and math.hypot(heard[other][0] - x, heard[other][1] - y) <= see.sync_range_m
        if close and not released(other):
            partner = heard[other]
    return Others(sensed, near, stopped, heard, partner, missed_steps, taken_ages)

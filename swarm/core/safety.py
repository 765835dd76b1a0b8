"""The safety filter: the smallest change to the law's velocity command that keeps every barrier (beyond the paper).

The paper's law has no margin (the regular mission passes its 4.1 m passage with 2.06 m between UAVs against
2 R_p = 2) and assumes that every UAV flies its command at once from exactly where it was measured. Neither holds
in a real flight. After the law, each UAV's command goes through this filter, in both engines and in every
controller, as a control barrier function in discrete time, one small quadratic programme per UAV:

    minimise |u - u_law|^2 over the velocity u (valley frame) such that, for every barrier k, a_k . u >= b_k,

with u within the turn limit of the heading flown last and within 90 degrees of the main heading (a cone: two
half-planes through the origin) and at most v_max. A copter may fly slower than the law's v_min, down to a hover.

The barriers, each a half-plane in u, with h the room left (metres) and gamma the gain (1/s, in (0, 1/T]): the
room may shrink by at most gamma T of itself in one period, h(k+1) >= (1 - gamma T) h(k):

- a sensed border point q with inward normal n (from the border towards the UAV): h = n . (p - q) - (R_p + e_i),
  a_k = n, b_k = -gamma h. A UAV driven at a border stops short of it.
- a cooperating neighbour j (it runs this filter too), n the unit vector from j to i:
  h = |p_i - p_j| - (2 R_p + e_i + e_j). Each UAV takes half of the pair's constraint about the two UAVs' mean
  reference velocity (the velocities both flew last, which both know), as ORCA and the decentralised barrier
  certificates of the Robotarium do: a_k = n, b_k = n . (v_i + v_j) / 2 - gamma h / 2. If both keep theirs, the
  pair's room keeps n . (u_i - u_j) >= -gamma h, with no coordination.
- a neighbour that does not cooperate (a hovering vehicle whose controller died, one a pilot flies, one whose state
  is too old): this UAV takes all of it, b_k = n . v_j - gamma h with v_j its velocity as known (0 hovering).

The distance is convex in the positions, so the linearised condition is sufficient: a step that keeps it keeps
the true distance at least as large. The margins e are what the UAV knows it does not know (its own position
uncertainty, latency and peer age times speed, the disturbance bound over the gain): :func:`own_margin_m`,
:func:`peer_margin_m`. Without faults, in lockstep, they are all 0 and the barriers are the paper's Condition 1.

A command that keeps every barrier comes back unchanged, bit for bit. Otherwise the exact optimum of the 2-D QP
is found by enumeration (the unconstrained optimum, the projections onto each constraint line and the
intersections of every two: the optimum of a convex QP in the plane is one of them). Where no velocity within the
limits keeps every barrier, the UAV takes the safest: all barriers relaxed by the least common amount that makes
them feasible (found by bisection), and the closest velocity to the law's within that.

Pure and vectorised over UAVs; constraint rows are given as (owner, ...) arrays like the law's sensed UAVs.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from swarm.core.law import Command

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
BoolArray = npt.NDArray[np.bool_]

HALF_PI = 0.5 * math.pi
TINY_SPEED_M_S = 1e-6  # below this a velocity is a hover (its direction is rounding)
BISECTIONS = 24
BIG = 1e9  # a barrier's b that always holds (a row left out)
SPEED_EDGES = 3  # tangents of the v_max disk across the turn cone (at most 90 degrees: 15 degrees off each)


@dataclass(frozen=True)
class SafetyParams:
    safety_radius_m: float  # R_p
    speed_max_m_s: float  # v_max
    max_turn_rad: float  # dtheta_max per period
    period_s: float  # T
    gain_per_s: float  # gamma, in (0, 1/T]: the share of the room a period may use up
    # How far the vehicle goes before it stops when told to, against its speed: (speeds, distances), increasing;
    # None: at once (model (3)). With it, every barrier is kept at the stopping point too (see stopping_lead_s).
    stopping: tuple[tuple[float, ...], tuple[float, ...]] | None = None

    def __post_init__(self) -> None:
        if not 0.0 < self.gain_per_s * self.period_s <= 1.0 + 1e-12:
            raise ValueError(f"gain_per_s must be in (0, 1/T] = (0, {1.0 / self.period_s:g}], got {self.gain_per_s}")


@dataclass(frozen=True)
class Neighbours:
    """Sensed UAVs, one row per (owner, other UAV): the other's position (predicted to the actuation time), its
    velocity, the uncertainty of its position beyond R_p, and whether it runs this filter too."""

    owner: IntArray
    x_m: FloatArray
    y_m: FloatArray
    vel_x_m_s: FloatArray
    vel_y_m_s: FloatArray
    margin_m: FloatArray
    cooperating: BoolArray

    @staticmethod
    def none() -> Neighbours:
        e = np.zeros(0)
        return Neighbours(np.zeros(0, dtype=np.intp), e, e, e, e, e, np.zeros(0, dtype=bool))


@dataclass(frozen=True)
class BorderPoints:
    """Sensed border points, one row per (owner, point), with the border's inward unit normal there (from the
    border into the valley). A NaN normal means "from the point towards the UAV" (a UAV inside the valley)."""

    owner: IntArray
    x_m: FloatArray
    y_m: FloatArray
    normal_x: FloatArray
    normal_y: FloatArray

    @staticmethod
    def none() -> BorderPoints:
        e = np.zeros(0)
        return BorderPoints(np.zeros(0, dtype=np.intp), e, e, e, e)

    @staticmethod
    def toward_uav(owner: IntArray, x_m: FloatArray, y_m: FloatArray) -> BorderPoints:
        nan = np.full(np.shape(x_m), np.nan)
        return BorderPoints(np.asarray(owner, dtype=np.intp), np.asarray(x_m), np.asarray(y_m), nan, nan.copy())


@dataclass(frozen=True)
class Obstacles:
    """Every barrier of a batch as one table (what :func:`filter_command` works on), one row per (owner,
    obstacle): a sensed UAV or a border point. ``kind``: COOPERATING, ALONE (a UAV that does not cooperate) or
    BORDER. ``normal`` is the unit vector from the obstacle towards the side the UAV must stay on (NaN: from the
    obstacle towards the UAV); ``base_m`` the distance to keep before margins (2 R_p for a UAV, R_p for a
    border); ``margin_m`` the obstacle's own uncertainty (a border's is 0)."""

    owner: IntArray
    x_m: FloatArray
    y_m: FloatArray
    normal_x: FloatArray
    normal_y: FloatArray
    vel_x_m_s: FloatArray
    vel_y_m_s: FloatArray
    margin_m: FloatArray
    base_m: FloatArray
    kind: npt.NDArray[np.int8]

    @staticmethod
    def of(neighbours: Neighbours, borders: BorderPoints, safety_radius_m: float) -> Obstacles:
        nb, bd = neighbours, borders
        k, m = nb.owner.size, bd.owner.size
        nan = np.full(k, np.nan)
        zero = np.zeros(m)
        return Obstacles(
            np.concatenate((nb.owner, bd.owner)).astype(np.intp, copy=False),
            np.concatenate((nb.x_m, bd.x_m)),
            np.concatenate((nb.y_m, bd.y_m)),
            np.concatenate((nan, bd.normal_x)),
            np.concatenate((nan, bd.normal_y)),
            np.concatenate((nb.vel_x_m_s, zero)),
            np.concatenate((nb.vel_y_m_s, zero)),
            np.concatenate((nb.margin_m, zero)),
            np.concatenate((np.full(k, 2.0 * safety_radius_m), np.full(m, safety_radius_m))),
            np.concatenate((np.where(nb.cooperating, COOPERATING, ALONE), np.full(m, BORDER))).astype(np.int8),
        )


COOPERATING, ALONE, BORDER = 0, 1, 2


@dataclass(frozen=True)
class Filtered:
    """The filter's answer for every UAV of the batch."""

    command: Command
    corrected: BoolArray  # the law's command broke a barrier and was changed
    correction_m_s: FloatArray  # |u - u_law|
    infeasible: BoolArray  # no command within the limits kept every barrier: the safest was taken


def own_margin_m(
    *,
    position_uncertainty_m: float | FloatArray = 0.0,
    latency_s: float | FloatArray = 0.0,
    speed_m_s: float | FloatArray = 0.0,
    disturbance_m_s: float | FloatArray = 0.0,
    gain_per_s: float = 1.0,
    extra_m: float = 0.0,
) -> FloatArray:
    """A UAV's own uncertainty beyond R_p: its position's, the way it may have moved in the latency it could not
    predict away, and what a disturbance can push it in the time the barrier gives it (a disturbance d per
    period shrinks the room by d T each period, which the barrier gives back at gamma T h: the room settles at
    -d / gamma without this term)."""
    return np.asarray(
        position_uncertainty_m
        + np.asarray(latency_s) * np.asarray(speed_m_s)
        + np.asarray(disturbance_m_s) / gain_per_s
        + extra_m,
        dtype=np.float64,
    )


def peer_margin_m(
    *, position_uncertainty_m: float | FloatArray, age_s: float | FloatArray, speed_m_s: float | FloatArray
) -> FloatArray:
    """The uncertainty of another UAV's position: its own, and how far it may have strayed from its predicted
    position in the age of what we know of it."""
    return np.asarray(position_uncertainty_m + np.asarray(age_s) * np.asarray(speed_m_s), dtype=np.float64)


def _wrap(a: FloatArray) -> FloatArray:
    return np.asarray(np.remainder(a + math.pi, 2.0 * math.pi) - math.pi, dtype=np.float64)


def barrier_rows(
    *,
    x_m: FloatArray,
    y_m: FloatArray,
    vel_x_m_s: FloatArray,
    vel_y_m_s: FloatArray,
    own_margin: FloatArray,
    obstacles: Obstacles,
    params: SafetyParams,
    border_margin: FloatArray | None = None,
) -> tuple[IntArray, FloatArray, FloatArray, FloatArray, FloatArray, BoolArray]:
    """Every barrier as a row (owner, a_x, a_y, b, give, wall): a_x u_x + a_y u_y >= b keeps it; ``give`` is how
    much lower b would be without the row's margins (only R_p, or 2 R_p, to keep); ``wall``: a border's."""
    g = params.gain_per_s
    ob = obstacles
    i = ob.owner
    kind = ob.kind
    with np.errstate(all="ignore"):
        dx, dy = x_m[i] - ob.x_m, y_m[i] - ob.y_m
        d = np.hypot(dx, dy)
        # From the obstacle towards the UAV unless the row gives its normal; at d = 0 that is no direction (NaN:
        # the row is dropped).
        nx, ny = dx / d, dy / d
        given = ob.normal_x == ob.normal_x  # not NaN
        if given.any():
            nx, ny = np.where(given, ob.normal_x, nx), np.where(given, ob.normal_y, ny)
        mine = own_margin[i]
        if border_margin is not None:
            mine = np.where(kind == BORDER, border_margin[i], mine)
        margin = mine + ob.margin_m
        g_room = g * (nx * dx + ny * dy - (ob.base_m + margin))
        v_other = nx * ob.vel_x_m_s + ny * ob.vel_y_m_s
        # Cooperating: half about the mean reference velocity; alone and borders: all of it.
        coop = kind == COOPERATING
        b = v_other - g_room
        give = np.full(i.size, g)
        if coop.any():
            v_own = nx * vel_x_m_s[i] + ny * vel_y_m_s[i]
            b = np.where(coop, 0.5 * (v_own + v_other - g_room), b)
            give = np.where(coop, 0.5 * g, give)
        give = give * margin
    # Rows that are not finite (NaN: not sensed) hold whatever the command; :func:`_usable` drops them.
    return i, nx, ny, b, give, kind == BORDER


def _usable(
    owner: IntArray, ax: FloatArray, ay: FloatArray, b: FloatArray, give: FloatArray, wall: BoolArray
) -> tuple[IntArray, FloatArray, FloatArray, FloatArray, FloatArray, BoolArray]:
    ok = np.isfinite(ax) & np.isfinite(ay) & np.isfinite(b) & np.isfinite(give)
    return owner[ok], ax[ok], ay[ok], b[ok], give[ok], wall[ok]


def filter_command(
    *,
    x_m: FloatArray,
    y_m: FloatArray,
    command: Command,
    heading_before_rad: FloatArray,
    speed_before_m_s: FloatArray,
    frame_rad: FloatArray,
    own_margin: FloatArray,
    params: SafetyParams,
    neighbours: Neighbours | None = None,
    borders: BorderPoints | None = None,
    obstacles: Obstacles | None = None,
    active: BoolArray | None = None,
    vel_x_m_s: FloatArray | None = None,
    vel_y_m_s: FloatArray | None = None,
    border_margin: FloatArray | None = None,
) -> Filtered:
    """The command every UAV of the batch flies: the law's ``command`` where it keeps every barrier, else the
    smallest change that does. Positions are where each UAV will be when its command acts (predicted); the
    reference velocity of a UAV is the one it flew last (``heading_before_rad``, ``speed_before_m_s``), from
    which the turn limit counts too; ``vel_*`` the velocity it flies now, as measured (default: that reference),
    whose stopping point the barriers keep too when ``params.stopping`` says it cannot stop at once. The
    barriers: ``obstacles``, or ``neighbours`` and ``borders``. UAVs not ``active`` are left alone.
    ``border_margin``: each UAV's own margin to the borders, where it differs from ``own_margin`` (borders
    sensed from the UAV, by range, carry none of its position's error)."""
    n = x_m.size
    if obstacles is None:
        obstacles = Obstacles.of(
            Neighbours.none() if neighbours is None else neighbours,
            BorderPoints.none() if borders is None else borders,
            params.safety_radius_m,
        )
    h0, v0 = command.heading_rad, command.speed_m_s
    ref_x = speed_before_m_s * np.cos(heading_before_rad)
    ref_y = speed_before_m_s * np.sin(heading_before_rad)
    ux0, uy0 = v0 * np.cos(h0), v0 * np.sin(h0)
    owner, ax, ay, b, give, wall = barrier_rows(
        x_m=x_m,
        y_m=y_m,
        vel_x_m_s=ref_x,
        vel_y_m_s=ref_y,
        own_margin=own_margin,
        obstacles=obstacles,
        params=params,
        border_margin=border_margin,
    )
    if params.stopping is not None:
        # A vehicle that cannot stop at once: every barrier kept at the point where it would stop if told to
        # now, which moves as its commands do (for a first-order lag p + tau v moves exactly at u).
        vx = ref_x if vel_x_m_s is None else vel_x_m_s
        vy = ref_y if vel_y_m_s is None else vel_y_m_s
        lead = stopping_lead_s(np.hypot(vx, vy), params)
        ob = obstacles
        other = stopping_lead_s(np.hypot(ob.vel_x_m_s, ob.vel_y_m_s), params)
        # A border point is the foot of the border's normal seen from where the UAV is: the border's line there
        # (not the point) is what the stopping point must stay behind.
        given = ob.normal_x == ob.normal_x
        with np.errstate(all="ignore"):
            fx, fy = x_m[ob.owner] - ob.x_m, y_m[ob.owner] - ob.y_m
            fd = np.hypot(fx, fy)
            line = (ob.kind == BORDER) & ~given & (fd > 0.0)
            nx = np.where(line, fx / np.where(fd > 0.0, fd, 1.0), ob.normal_x)
            ny = np.where(line, fy / np.where(fd > 0.0, fd, 1.0), ob.normal_y)
        moved = Obstacles(
            ob.owner,
            ob.x_m + other * ob.vel_x_m_s,
            ob.y_m + other * ob.vel_y_m_s,
            nx,
            ny,
            ob.vel_x_m_s,
            ob.vel_y_m_s,
            ob.margin_m,
            ob.base_m,
            ob.kind,
        )
        rows = barrier_rows(
            x_m=x_m + lead * vx,
            y_m=y_m + lead * vy,
            vel_x_m_s=ref_x,
            vel_y_m_s=ref_y,
            own_margin=own_margin,
            obstacles=moved,
            params=params,
            border_margin=border_margin,
        )
        owner, ax, ay, b, give, wall = (
            np.concatenate((a, c)) for a, c in zip((owner, ax, ay, b, give, wall), rows, strict=True)
        )
    slack = ax * ux0[owner] + ay * uy0[owner] - b
    broken_rows = slack < -1e-9 * (1.0 + np.abs(b))
    none = np.zeros(n, dtype=bool)
    if not broken_rows.any():
        return Filtered(command, none, np.zeros(n), none)
    broken = none.copy()
    broken[owner[broken_rows]] = True
    if active is not None:
        broken &= active
    if not broken.any():
        return Filtered(command, none, np.zeros(n), none)
    owner, ax, ay, b, give, wall = _usable(owner, ax, ay, b, give, wall)

    idx = np.flatnonzero(broken)
    m = idx.size
    # This UAV's rows, ranked within their owner, into a (m, K) table padded with rows that always hold.
    where = np.full(n, -1, dtype=np.intp)
    where[idx] = np.arange(m)
    sel = np.flatnonzero(where[owner] >= 0)
    row_of = where[owner[sel]]
    order = np.argsort(row_of, kind="stable")
    sel, row_of = sel[order], row_of[order]
    counts = np.bincount(row_of, minlength=m)
    starts = np.concatenate(([0], np.cumsum(counts)[:-1]))
    rank = np.arange(sel.size) - starts[row_of]
    k_barriers = int(counts.max(initial=0))
    K = k_barriers + 2 + SPEED_EDGES
    A = np.zeros((m, K, 2))
    B = np.full((m, K), -1.0)
    G = np.zeros((m, K))
    barrier = np.zeros((m, K), dtype=bool)
    walls = np.zeros((m, K), dtype=bool)
    A[row_of, rank, 0], A[row_of, rank, 1], B[row_of, rank] = ax[sel], ay[sel], b[sel]
    G[row_of, rank] = give[sel]
    walls[row_of, rank] = wall[sel]
    barrier[row_of, rank] = True
    # The cone of headings the UAV may fly: the turn limit from its last heading, within 90 degrees of the main
    # heading (if its last heading is already beyond that, the turn limit alone).
    f = frame_rad[idx]
    rel = _wrap(heading_before_rad[idx] - f)
    lo = np.maximum(rel - params.max_turn_rad, -HALF_PI)
    hi = np.minimum(rel + params.max_turn_rad, HALF_PI)
    bad = lo > hi
    lo = np.where(bad, rel - params.max_turn_rad, lo) + f
    hi = np.where(bad, rel + params.max_turn_rad, hi) + f
    c = k_barriers
    A[:, c, 0], A[:, c, 1], B[:, c] = -np.sin(lo), np.cos(lo), 0.0
    A[:, c + 1, 0], A[:, c + 1, 1], B[:, c + 1] = np.sin(hi), -np.cos(hi), 0.0
    # v_max: the disk's tangents across the cone (a polygon a few per cent beyond it; the answer is scaled back).
    for e in range(SPEED_EDGES):
        theta = lo + (hi - lo) * (e + 0.5) / SPEED_EDGES
        A[:, c + 2 + e, 0], A[:, c + 2 + e, 1] = -np.cos(theta), -np.sin(theta)
        B[:, c + 2 + e] = -params.speed_max_m_s
    u0 = np.stack((ux0[idx], uy0[idx]), axis=1)

    u, ok = _solve(u0, A, B)
    infeasible = ~ok
    if infeasible.any():
        # The safest, first: give up the same share of every margin, the least that makes the barriers feasible
        # (what is uncertain goes before R_p itself).
        bad_rows = np.flatnonzero(infeasible)
        Ab, Bb, Gb = A[bad_rows], B[bad_rows], G[bad_rows]
        _, bare = _solve(u0[bad_rows], Ab, Bb - Gb)
        share_lo, share_hi = np.zeros(bad_rows.size), np.ones(bad_rows.size)
        for _ in range(BISECTIONS):
            mid = 0.5 * (share_lo + share_hi)
            _, fits = _solve(u0[bad_rows], Ab, Bb - mid[:, None] * Gb)
            share_hi = np.where(fits, mid, share_hi)
            share_lo = np.where(fits, share_lo, mid)
        ub, fits = _solve(u0[bad_rows], Ab, Bb - share_hi[:, None] * Gb)
        fits &= bare
        u[bad_rows] = np.where(fits[:, None], ub, u[bad_rows])
        B[bad_rows] = Bb - np.where(fits, share_hi, 1.0)[:, None] * Gb
        still = bad_rows[~fits]
    else:
        still = np.zeros(0, dtype=np.intp)
    if still.size:
        # Then, with no margin left: relax the barriers by the least common amount s that makes them feasible;
        # the other UAVs' first, if the borders alone can be kept (a neighbour takes its half of a pair, a
        # wall gives nothing). At u = 0 (a hover) the cone holds and a barrier needs s >= b_k: s = max(b) is
        # always enough.
        bad_rows = still
        Ab, Bb = A[bad_rows], B[bad_rows]
        u_walls, walls_hold = _solve(u0[bad_rows], Ab, np.where(barrier[bad_rows] & ~walls[bad_rows], -BIG, Bb))
        bar = barrier[bad_rows] & ~(walls[bad_rows] & walls_hold[:, None])
        # Enough: where the walls alone hold, at their answer every other barrier relaxed by what it misses there
        # holds too; elsewhere at the hover.
        at = np.where(walls_hold[:, None], u_walls, 0.0)
        miss = Bb - np.einsum("mkc,mc->mk", Ab, at)
        s_lo = np.zeros(bad_rows.size)
        s_hi = np.maximum(0.0, np.where(bar, miss, -np.inf).max(axis=1)) + 1e-9
        for _ in range(BISECTIONS):
            mid = 0.5 * (s_lo + s_hi)
            _, fits = _solve(u0[bad_rows], Ab, Bb - np.where(bar, mid[:, None], 0.0))
            s_hi = np.where(fits, mid, s_hi)
            s_lo = np.where(fits, s_lo, mid)
        ub, fits = _solve(u0[bad_rows], Ab, Bb - np.where(bar, s_hi[:, None], 0.0))
        u[bad_rows] = np.where(fits[:, None], ub, 0.0)
    speed = np.hypot(u[:, 0], u[:, 1])
    # At most v_max: scaling towards the hover keeps the cone and every barrier with b <= 0 (all of them while
    # the UAV has room and its neighbours do not come at it).
    over = speed > params.speed_max_m_s
    scale = np.where(over, params.speed_max_m_s / np.where(speed > 0.0, speed, 1.0), 1.0)
    u *= scale[:, None]
    speed = speed * scale
    if over.any():
        # Scaled back to v_max: a barrier that wanted more (a neighbour coming at the UAV faster than it can flee)
        # may no longer hold; that is no longer a feasible answer.
        held = np.einsum("mkc,mc->mk", A, u) >= B - _tolerance(B)
        infeasible |= ~np.all(held | ~barrier, axis=1)
    hover = speed < TINY_SPEED_M_S
    new_heading = np.where(hover, h0[idx], np.arctan2(u[:, 1], u[:, 0]))
    new_speed = np.where(hover, 0.0, speed)
    heading = h0.copy()
    out_speed = v0.copy()
    heading[idx], out_speed[idx] = new_heading, new_speed
    correction = np.zeros(n)
    correction[idx] = np.hypot(u[:, 0] - u0[:, 0], u[:, 1] - u0[:, 1])
    inf_all = np.zeros(n, dtype=bool)
    inf_all[idx] = infeasible
    return Filtered(Command(heading, out_speed), broken, correction, inf_all)


def stopping_lead_s(speed_m_s: FloatArray, params: SafetyParams) -> FloatArray:
    """The time that, times a vehicle's velocity, reaches the point where it stops when told to (0 at once)."""
    if params.stopping is None:
        return np.zeros(np.shape(speed_m_s))
    speeds, dists = params.stopping
    v = np.asarray(speed_m_s, dtype=np.float64)
    d = np.interp(v, speeds, dists)
    with np.errstate(all="ignore"):
        out: FloatArray = np.where(v > 1e-9, d / np.where(v > 1e-9, v, 1.0), 0.0)
    return out


def blind_speed_m_s(*, sensing_radius_m: float, safety_radius_m: float, blind_s: float, params: SafetyParams) -> float:
    """The highest speed a command may ask for when it may be flown blind for ``blind_s`` (its successors lost on
    the way) before the autopilot brakes: two such vehicles just beyond each other's sensing range, both flown
    head-on at it and then stopping, close in by twice their run and keep 2 R_p. Neighbours within range and
    sensed borders are the barriers' (planned for as long); this bounds what the UAV cannot see."""
    room_m = 0.5 * (sensing_radius_m - 2.0 * safety_radius_m)
    if room_m <= 0.0:
        return 0.0
    if params.stopping is None:
        return min(params.speed_max_m_s, room_m / blind_s)
    return _blind_speed_stopping(room_m, blind_s, params)


@functools.lru_cache(maxsize=32)
def _blind_speed_stopping(room_m: float, blind_s: float, params: SafetyParams) -> float:
    """A vehicle that takes time to stop: its run blind and then its stopping distance, increasing in speed (the
    same for every step of a mission: asked every period a link is lossy)."""
    speeds = np.linspace(0.0, params.speed_max_m_s, 251)
    run = speeds * blind_s + stopping_lead_s(speeds, params) * speeds
    return float(speeds[np.flatnonzero(run <= room_m)[-1]])


def _tolerance(b: FloatArray) -> FloatArray:
    return np.asarray(1e-9 * (1.0 + np.abs(b)), dtype=np.float64)


def _solve(u0: FloatArray, A: FloatArray, B: FloatArray) -> tuple[FloatArray, BoolArray]:
    """Per row: the point closest to u0 with A[k] . u >= B[k] for every k (A's rows unit or zero), and whether
    there is one. Exact: the optimum is u0, a projection onto one constraint line or a vertex of two. A feasible
    projection onto a line that u0 breaks is the optimum (the feasible set lies in that half-plane, whose
    nearest point it is), so the vertices are only enumerated for the rows where none is."""
    tol = _tolerance(B)
    s0 = np.einsum("mkc,mc->mk", A, u0) - B
    proj = u0[:, None, :] - s0[:, :, None] * A
    cand = np.concatenate((u0[:, None, :], proj), axis=1)  # (m, 1 + K, 2)
    # Feasible to rounding, not to the enumeration's tolerance: a projection just past another line within it is
    # not the optimum (the vertex there is), and the enumeration below decides those.
    exact = 1e-12 * (1.0 + np.abs(B))
    fits = np.all(np.einsum("mkc,mjc->mjk", A, cand) - B[:, None, :] >= -exact[:, None, :], axis=2)
    fits[:, 1:] &= s0 < -tol  # only the lines u0 breaks
    cost = np.where(fits, np.sum((cand - u0[:, None, :]) ** 2, axis=2), np.inf)
    best = np.argmin(cost, axis=1)
    rows = np.arange(B.shape[0])
    u = cand[rows, best]
    ok = np.isfinite(cost[rows, best])
    if not ok.all():
        rest = np.flatnonzero(~ok)
        u[rest], ok[rest] = _vertices(u0[rest], A[rest], B[rest])
    return u, ok


def _vertices(u0: FloatArray, A: FloatArray, B: FloatArray) -> tuple[FloatArray, BoolArray]:
    """:func:`_solve` by enumeration of every candidate: u0, the projections and the vertices of every two lines."""
    m, K = B.shape
    proj = u0[:, None, :] + (B - np.einsum("mkc,mc->mk", A, u0))[:, :, None] * A
    iu, ju = np.triu_indices(K, 1)
    a1, a2, b1, b2 = A[:, iu], A[:, ju], B[:, iu], B[:, ju]
    det = a1[..., 0] * a2[..., 1] - a1[..., 1] * a2[..., 0]
    with np.errstate(all="ignore"):
        vx = (b1 * a2[..., 1] - b2 * a1[..., 1]) / det
        vy = (a1[..., 0] * b2 - a2[..., 0] * b1) / det
    corner = np.abs(det) > 1e-12
    vertices = np.stack((np.where(corner, vx, np.nan), np.where(corner, vy, np.nan)), axis=2)
    cand = np.concatenate((u0[:, None, :], proj, vertices), axis=1)  # (m, C, 2)
    slack = np.einsum("mkc,mjc->mjk", A, cand) - B[:, None, :]  # (m, C, K)
    fits = np.all(slack >= -_tolerance(B)[:, None, :], axis=2)  # NaN candidates fail
    cost = np.where(fits, np.sum((cand - u0[:, None, :]) ** 2, axis=2), np.inf)
    best = np.argmin(cost, axis=1)
    ok = np.isfinite(cost[np.arange(m), best])
    return cand[np.arange(m), best].copy(), ok


@dataclass(frozen=True)
class SafetyConfig:
    """The mission's ``safety:`` section. None: derived from the mission (see :meth:`params`)."""

    filter: bool = True  # run the filter after the law
    prediction: bool = True  # evaluate the law and the filter where each UAV will be when its command acts
    gain_per_s: float | None = None  # gamma; default 1 / (2 T): a period may use up half the room left
    position_uncertainty_m: float | None = None  # own position; default from the mission's declared GPS noise
    disturbance_m_s: float | None = None  # velocity disturbance bound; default from the declared wind gusts
    margin_m: float = 0.0  # a fixed extra margin, beyond R_p
    response_time_s: float | None = None  # the vehicle's velocity response; default the declared vehicle model's
    # The autopilot's setpoint timeout (GUID_TIMEOUT, COM_OF_LOSS_T): "keep" leaves it (read, and planned for),
    # "auto" shortens a longer one at bring-up (auto_setpoint_timeout_s), seconds set it (setpoint_timeout_target_s).
    setpoint_timeout: float | Literal["auto", "keep"] = "keep"

    def gain(self, period_s: float) -> float:
        return self.gain_per_s if self.gain_per_s is not None else 0.5 / period_s


# A setpoint every period; one may come a period late on a loaded companion computer and one more may be lost,
# and neither should brake the vehicle: three periods at least.
SETPOINT_TIMEOUT_MIN_PERIODS = 3
SETPOINT_TIMEOUT_MAX_S = 5.0  # ArduPilot's GUID_TIMEOUT range ends here
SETPOINT_TIMEOUT_MATCH_S = 1e-3  # a parameter read back this close to the one set is it (REAL32)


def auto_setpoint_timeout_s(
    *, period_s: float, cruise_speed_m_s: float, sensing_radius_m: float, safety_radius_m: float, params: SafetyParams
) -> float:
    """The setpoint timeout ``auto`` sets: the longest whole number of periods for which a command may fly blind
    and still ask for the cruise speed (:func:`blind_speed_m_s`), and at least SETPOINT_TIMEOUT_MIN_PERIODS. Longer
    lets a lost link fly a stale command longer and caps every command below the cruise; shorter brakes the
    vehicle (an abrupt stop its neighbours must absorb) after fewer lost setpoints in a row."""
    n = SETPOINT_TIMEOUT_MIN_PERIODS
    while (n + 1) * period_s <= SETPOINT_TIMEOUT_MAX_S:
        blind = blind_speed_m_s(
            sensing_radius_m=sensing_radius_m,
            safety_radius_m=safety_radius_m,
            blind_s=(n + 1) * period_s,
            params=params,
        )
        if blind < cruise_speed_m_s:
            break
        n += 1
    return n * period_s


def setpoint_timeout_target_s(
    setting: float | Literal["auto", "keep"], current_s: float | None, auto_s: float
) -> float | None:
    """The setpoint timeout to set on the autopilot at bring-up, or None to leave it. A lost link flies the last
    setpoint that got through until this timeout brakes the vehicle, and the controller plans every command on
    a lossy link for that long (and caps its speed by it: :func:`blind_speed_m_s`); "auto" (``auto_s``, from
    :func:`auto_setpoint_timeout_s`) only ever shortens it: the vehicle then also stops sooner when its
    controller is gone."""
    if setting == "keep":
        return None
    if setting == "auto":
        if current_s is not None and current_s <= auto_s + SETPOINT_TIMEOUT_MATCH_S:
            return None
        return auto_s
    if current_s is not None and abs(current_s - setting) <= SETPOINT_TIMEOUT_MATCH_S:
        return None
    return float(setting)


OFF = SafetyConfig(filter=False, prediction=False)


@dataclass(frozen=True)
class Tally:
    """How often and by how much the filter acted on one UAV over a flight."""

    steps: int = 0  # periods the filter ran
    interventions: int = 0  # periods it changed the law's command
    max_correction_m_s: float = 0.0
    infeasible: int = 0  # periods no command kept every barrier (the safest was flown)
    below_min_speed: int = 0  # periods flown slower than the law's v_min (a copter may hover)

    def add(self, corrected: bool, correction_m_s: float, infeasible: bool, slow: bool) -> Tally:
        return Tally(
            self.steps + 1,
            self.interventions + int(corrected),
            max(self.max_correction_m_s, float(correction_m_s)),
            self.infeasible + int(infeasible),
            self.below_min_speed + int(slow),
        )

    def as_dict(self) -> dict[str, float | int]:
        return {
            "steps": self.steps,
            "interventions": self.interventions,
            "max_correction_m_s": round(self.max_correction_m_s, 6),
            "infeasible": self.infeasible,
            "below_min_speed": self.below_min_speed,
        }

    @staticmethod
    def from_dict(d: dict[str, object]) -> Tally:
        def num(key: str) -> float:
            v = d.get(key, 0)
            return float(v) if isinstance(v, int | float) else 0.0

        return Tally(
            int(num("steps")),
            int(num("interventions")),
            num("max_correction_m_s"),
            int(num("infeasible")),
            int(num("below_min_speed")),
        )


def summary(per_uav: dict[int, Tally], enabled: bool) -> dict[str, object]:
    """result.json's ``safety``: the totals, the largest correction, and each UAV's tally."""
    tallies = list(per_uav.values())
    return {
        "filter": enabled,
        "interventions": sum(t.interventions for t in tallies),
        "max_correction_m_s": round(max((t.max_correction_m_s for t in tallies), default=0.0), 6),
        "infeasible": sum(t.infeasible for t in tallies),
        "below_min_speed": sum(t.below_min_speed for t in tallies),
        "per_uav": {str(k): t.as_dict() for k, t in sorted(per_uav.items())},
    }


RESIDUAL_MEMORY_S = 10.0  # a bound on the prediction error forgets a past error over this time


def residual_bound_m(bound_m: FloatArray, residual_m: FloatArray, period_s: float) -> FloatArray:
    """The bound on how far a UAV's own prediction of its motion has been off lately: the newest error, or the
    old bound decaying over RESIDUAL_MEMORY_S. Measured in flight, per UAV: the prediction (the believed position
    of the last period carried by its command for T) against where it then finds itself covers what the
    prediction leaves out, whatever it is: the vehicle's lag, wind, latency that varies, position noise."""
    keep = math.exp(-period_s / RESIDUAL_MEMORY_S)
    out: FloatArray = np.fmax(np.asarray(residual_m, dtype=np.float64), keep * np.asarray(bound_m, dtype=np.float64))
    return out


def residual_margin_m(residual_bound: FloatArray, params: SafetyParams) -> FloatArray:
    """The margin a prediction error of up to ``residual_bound`` a period calls for: each period the room may
    come out that much short of the barrier's (1 - gamma T) h, so it settles at -residual / (gamma T) without it."""
    out: FloatArray = np.asarray(residual_bound, dtype=np.float64) / (params.gain_per_s * params.period_s)
    return out

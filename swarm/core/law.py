"""The control law of Shi & Qin (2016), eqs. (11)-(15), as one pure, vectorised step.

``step(observation, params) -> Command`` computes, for every UAV of a batch at once, the heading and
speed of the next control period from what that UAV senses and hears. It has no clock, no sockets,
no logging and no randomness: the in-process engine calls it with a batch of n UAVs, a controller
process with a batch of one.

Frame: the valley frame (x along the valley, y across it, metres), headings in radians counter-
clockwise from +x. Relative angles (bearings) are measured from the UAV's own heading, counter-
clockwise. The readings of the garbled equations follow ``shared/paper/NOTES.md``; every alternative
reading there is a named option of :class:`LawParams`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum, StrEnum
from functools import cached_property

import numpy as np
import numpy.typing as npt

from swarm.core.expr import constant
from swarm.core.geometry import wrap

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
RoleArray = npt.NDArray[np.int8]
BoolArray = npt.NDArray[np.bool_]

HALF_PI = 0.5 * math.pi


class Role(IntEnum):
    """A UAV's place in the chain; the value is the paper's sign function s(i)."""

    UPPER = 1  # UAV 1, follows the upper border f_1
    MIDDLE = 0  # UAVs 2..n-1
    LOWER = -1  # UAV n, follows the lower border f_n


# 0-d arrays: comparing a numpy array with an IntEnum member costs several microseconds, with a plain int
# about 0.2 us more than with a 0-d array (numpy converts a Python number on every call). The same goes
# for the float constants of the law: on a few UAVs that is a third of an operation's cost.
_UPPER, _LOWER = np.array(int(Role.UPPER), dtype=np.int8), np.array(int(Role.LOWER), dtype=np.int8)
_ZERO, _HALF, _ONE, _TINY, _PI, _INF = (constant(v) for v in (0.0, 0.5, 1.0, 1e-12, math.pi, math.inf))
_HALF_PI, _MINUS_HALF_PI = constant(HALF_PI), constant(-HALF_PI)


class Timing(StrEnum):
    """When the heading and speed computed at step k are flown.

    ``immediate`` (default): during step k, x(k+1) uses them. ``delayed``: during step k+1, the
    literal reading of eq. (3), and the honest model of a real autopilot's latency; with it the
    middle UAVs of the regular mission oscillate and crash.
    """

    IMMEDIATE = "immediate"
    DELAYED = "delayed"


class OwnBorderTerm(StrEnum):
    """The extreme UAVs' own-border term of eq. (14).

    ``spring`` (default): (pi + theta_if, r_m - d_if), a spring holding the UAV at r_m from its
    border. ``literal``: (theta_if, r_m - d_if) as printed; it pushes every UAV out of the valley.
    """

    SPRING = "spring"
    LITERAL = "literal"


class CruiseDirection(StrEnum):
    """The direction of the middle UAVs' (0, v0x) term of eq. (15).

    ``heading`` (default): angle 0 relative to the UAV's heading (straight on). ``valley_x``: along
    the valley's +x axis, i.e. at relative angle -heading.
    """

    HEADING = "heading"
    VALLEY_X = "valley_x"


@dataclass(frozen=True)
class LawParams:
    spacing_m: float  # R_m
    repulsion_radius_m: float  # r_m
    speed_min_m_s: float  # v_min
    speed_max_m_s: float  # v_max
    cruise_speed_x_m_s: float  # v0x
    max_turn_rad: float  # dtheta_max
    sync_gain_per_s: float = 0.0  # l: extreme UAVs' x-synchronisation gain while linked
    spacing_factor: float = 1.0 / math.sqrt(2.0)  # the factor on R_m in eq. (15)
    own_border_term: OwnBorderTerm = OwnBorderTerm.SPRING
    cruise_direction: CruiseDirection = CruiseDirection.HEADING
    timing: Timing = Timing.IMMEDIATE
    # A resultant within this angle of straight behind turns the UAV left (counter-clockwise). The
    # direction of such a reversal is arbitrary in the paper (atan2 picks it from the sign of a tiny y);
    # fixing it keeps centimetre-level noise (a position in 1e-7 degrees) from flipping whole formations.
    reverse_deadband_rad: float = 0.05

    @cached_property
    def _constants(self) -> _Constants:
        """The parameters as the law's array operations take them, made once per parameter set."""
        return _Constants(
            *(
                constant(v)
                for v in (
                    self.repulsion_radius_m,
                    self.speed_min_m_s,
                    self.speed_max_m_s,
                    self.cruise_speed_x_m_s,
                    self.spacing_factor * self.spacing_m,
                    math.pi - self.reverse_deadband_rad,
                    self.max_turn_rad,
                    -self.max_turn_rad,
                )
            )
        )


@dataclass(frozen=True)
class _Constants:
    """LawParams as 0-d arrays (see _ZERO)."""

    repulsion_radius_m: FloatArray
    speed_min_m_s: FloatArray
    speed_max_m_s: FloatArray
    cruise_speed_x_m_s: FloatArray
    rest_m: FloatArray  # R_m * spacing_factor: where a middle UAV rests from its neighbours' midpoint
    reverse_rad: FloatArray  # pi - reverse_deadband_rad
    max_turn_rad: FloatArray
    minus_max_turn_rad: FloatArray


@dataclass(frozen=True)
class Observation:
    """What each UAV of a batch knows at step k. NaN means "not sensed" / "not heard".

    Per UAV, shape (n,): its own state and role, the nearest point of each border (distance and
    bearing) when its barrier sensor sees it, the positions of its chain neighbours i-1 and i+1 as
    heard over the network, and for an extreme UAV the x of the other extreme UAV while linked.
    Per sensed UAV, shape (m,): the index of the UAV that senses it, distance and bearing.
    """

    x_m: FloatArray
    y_m: FloatArray
    heading_rad: FloatArray
    speed_m_s: FloatArray
    role: RoleArray
    upper_distance_m: FloatArray
    upper_bearing_rad: FloatArray
    lower_distance_m: FloatArray
    lower_bearing_rad: FloatArray
    prev_x_m: FloatArray
    prev_y_m: FloatArray
    next_x_m: FloatArray
    next_y_m: FloatArray
    partner_x_m: FloatArray
    uav_owner: IntArray
    uav_distance_m: FloatArray
    uav_bearing_rad: FloatArray

    @property
    def size(self) -> int:
        return int(self.heading_rad.size)


@dataclass(frozen=True)
class Command:
    """Heading (valley frame) and speed to fly in the next control period, per UAV."""

    heading_rad: FloatArray
    speed_m_s: FloatArray


def _nan(n: int) -> FloatArray:
    return np.full(n, np.nan)


def _as_f(a: npt.ArrayLike) -> FloatArray:
    return np.asarray(a, dtype=np.float64)


def _opt(a: npt.ArrayLike | None, n: int) -> FloatArray:
    """An optional input: omitted is "not sensed" (NaN)."""
    return _nan(n) if a is None else _as_f(a)


def observe(
    *,
    x_m: npt.ArrayLike,
    y_m: npt.ArrayLike,
    heading_rad: npt.ArrayLike,
    speed_m_s: npt.ArrayLike,
    role: npt.ArrayLike,
    upper_x_m: npt.ArrayLike | None = None,
    upper_y_m: npt.ArrayLike | None = None,
    lower_x_m: npt.ArrayLike | None = None,
    lower_y_m: npt.ArrayLike | None = None,
    prev_x_m: npt.ArrayLike | None = None,
    prev_y_m: npt.ArrayLike | None = None,
    next_x_m: npt.ArrayLike | None = None,
    next_y_m: npt.ArrayLike | None = None,
    partner_x_m: npt.ArrayLike | None = None,
    uav_owner: npt.ArrayLike | None = None,
    uav_x_m: npt.ArrayLike | None = None,
    uav_y_m: npt.ArrayLike | None = None,
) -> Observation:
    """Build an :class:`Observation` from absolute positions (valley frame): the sensed border points,
    the sensed UAVs' positions and the neighbours' positions. Distances and bearings are computed here,
    once, for the engine and the controller alike. Omitted inputs are "not sensed"."""
    x, y, h = _as_f(x_m), _as_f(y_m), _as_f(heading_rad)
    n = x.size
    ux, uy, lx, ly = _opt(upper_x_m, n), _opt(upper_y_m, n), _opt(lower_x_m, n), _opt(lower_y_m, n)
    owner = np.zeros(0, dtype=np.intp) if uav_owner is None else np.asarray(uav_owner, dtype=np.intp)
    ox = np.zeros(0) if uav_x_m is None else _as_f(uav_x_m)
    oy = np.zeros(0) if uav_y_m is None else _as_f(uav_y_m)
    # One batch of sightings, each seen from the UAV at seer: every UAV's upper and lower border points,
    # then every sensed UAV. On a few UAVs each array operation costs far more than its arithmetic.
    every = np.arange(n)
    seer = np.concatenate((every, every, owner))
    dx = np.concatenate((ux, lx, ox)) - x[seer]
    dy = np.concatenate((uy, ly, oy)) - y[seer]
    with np.errstate(all="ignore"):  # NaN is "not sensed"; inf is nonsense the law discards
        d = np.hypot(dx, dy)
        b = wrap(np.arctan2(dy, dx) - h[seer])
    up, low, uav = slice(0, n), slice(n, 2 * n), slice(2 * n, None)
    return Observation(
        x_m=x,
        y_m=y,
        heading_rad=h,
        speed_m_s=_as_f(speed_m_s),
        role=np.asarray(role, dtype=np.int8),
        upper_distance_m=d[up],
        upper_bearing_rad=b[up],
        lower_distance_m=d[low],
        lower_bearing_rad=b[low],
        prev_x_m=_opt(prev_x_m, n),
        prev_y_m=_opt(prev_y_m, n),
        next_x_m=_opt(next_x_m, n),
        next_y_m=_opt(next_y_m, n),
        partner_x_m=_opt(partner_x_m, n),
        uav_owner=owner,
        uav_distance_m=d[uav],
        uav_bearing_rad=b[uav],
    )


def delta(angle_rad: FloatArray, magnitude: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Operator Delta (eq. 11) for one polar pair per UAV; :func:`step` sums its pairs as Cartesian
    vectors first and then calls :func:`polar` once."""
    return polar(magnitude * np.cos(angle_rad), magnitude * np.sin(angle_rad))


def polar(sum_x: FloatArray, sum_y: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Angle and magnitude of summed vectors. A zero (or non-finite) sum has angle 0: the UAV keeps
    its heading. This also catches atan2(-0.0, -0.0) = -pi, which would turn it by a full step."""
    mag = np.hypot(sum_x, sum_y)
    ok = (mag > _ZERO) & (mag < _INF)
    return np.where(ok, np.arctan2(sum_y, sum_x), _ZERO), np.where(ok, mag, _ZERO)


def clamp(a: FloatArray, lo: float | FloatArray, hi: float | FloatArray) -> FloatArray:
    """Operator T (eq. 12)."""
    return np.maximum(lo, np.minimum(hi, a))


def _finite_or(a: FloatArray, default: float | FloatArray) -> FloatArray:
    return np.where(np.isfinite(a), a, default)


def _push(distance: FloatArray, bearing: FloatArray, keep: BoolArray, r_m: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The vectors (pi + bearing, max(0, r_m - d)) of eq. (13), Cartesian, in the UAV's frame, where ``keep``;
    zero elsewhere and for what is not sensed (NaN)."""
    # -max(0, r_m - d) is min(0, d - r_m), to the bit; fmin ignores NaN: an unsensed distance gives 0.
    m = np.fmin(_ZERO, distance - r_m)
    # A bearing that is not finite gives no push.
    m = np.where(np.isfinite(bearing) & keep, m, _ZERO)
    b = np.where(m < _ZERO, bearing, _ZERO)
    return m * np.cos(b), m * np.sin(b)


def collision_factor(obs: Observation, params: LawParams) -> tuple[FloatArray, FloatArray]:
    """Eq. (13) as a Cartesian sum per UAV (relative frame): away from every sensed UAV and from
    every sensed border other than an extreme UAV's own."""
    n = obs.size
    owner = obs.uav_owner
    every = np.arange(n)
    # One batch of pushes, summed per UAV in this order: the sensed UAVs (those of an owner out of range
    # dropped), then each UAV's upper and lower border points (an extreme UAV's own one dropped: eq. (14)
    # has a term of its own for it).
    keep = np.concatenate(((owner >= 0) & (owner < n), obs.role != _UPPER, obs.role != _LOWER))
    px, py = _push(
        np.concatenate((obs.uav_distance_m, obs.upper_distance_m, obs.lower_distance_m)),
        np.concatenate((obs.uav_bearing_rad, obs.upper_bearing_rad, obs.lower_bearing_rad)),
        keep,
        params._constants.repulsion_radius_m,
    )
    slot = np.where(keep, np.concatenate((owner, every, every)), 0)
    cx = np.bincount(slot, weights=px, minlength=n).astype(np.float64, copy=False)
    cy = np.bincount(slot, weights=py, minlength=n).astype(np.float64, copy=False)
    return cx, cy


def step(obs: Observation, params: LawParams) -> Command:
    """One control period for every UAV of the batch: eqs. (14) for roles UPPER/LOWER, (15) for MIDDLE.

    Any input is accepted: non-finite own state is replaced (heading 0, speed v_min) and non-finite
    sensed values count as not sensed, so the command is always within the limits.
    """
    # Garbage in (inf, NaN) must not even warn: it is handled below, value by value.
    with np.errstate(all="ignore"):
        return _step(obs, params)


def _step(obs: Observation, p: LawParams) -> Command:
    heading = _finite_or(obs.heading_rad, _ZERO)
    c = p._constants
    speed = _finite_or(obs.speed_m_s, c.speed_min_m_s)
    role = obs.role
    upper = role == _UPPER
    extreme = upper | (role == _LOWER)
    v0x = c.cruise_speed_x_m_s

    cx, cy = collision_factor(obs, p)

    # Extreme UAVs (eq. 14): a spring to the own border at r_m, and the tangent along it.
    own_d = np.where(upper, obs.upper_distance_m, obs.lower_distance_m)
    own_b = np.where(upper, obs.upper_bearing_rad, obs.lower_bearing_rad)
    has_own = extreme & np.isfinite(own_d) & np.isfinite(own_b)
    own_b = np.where(has_own, own_b, _ZERO)
    if p.own_border_term is OwnBorderTerm.SPRING:
        spring = np.where(has_own, own_d - c.repulsion_radius_m, _ZERO)  # (pi + b, r_m - d) is (b, d - r_m)
    else:
        spring = np.where(has_own, c.repulsion_radius_m - own_d, _ZERO)
    cos_b, sin_b = np.cos(own_b), np.sin(own_b)
    # (b - s pi/2, v0x) with s = +1 for UAV 1, -1 for UAV n (the role's value): the border's normal turned
    # by -s 90 deg.
    tangent = v0x * (role * has_own)
    ex = spring * cos_b + tangent * sin_b
    ey = spring * sin_b - tangent * cos_b

    # Middle UAVs (eq. 15): hold R_m * factor from the neighbours' midpoint, and cruise.
    pit_x = obs.x_m - _HALF * (obs.prev_x_m + obs.next_x_m)
    pit_y = obs.y_m - _HALF * (obs.prev_y_m + obs.next_y_m)
    has_chain = ~extreme & np.isfinite(pit_x) & np.isfinite(pit_y)
    pit_x = np.where(has_chain, pit_x, _ZERO)
    pit_y = np.where(has_chain, pit_y, _ZERO)
    pit = np.hypot(pit_x, pit_y)
    # The pair (arg(p_it) - heading, m) in the UAV's frame: the unit vector of p_it rotated by -heading.
    # Without a chain p_it is zero, and so is the pair.
    scale = (c.rest_m - pit) / np.where(pit > _ZERO, pit, _ONE)
    cos_h, sin_h = np.cos(heading), np.sin(heading)
    mx = scale * (pit_x * cos_h + pit_y * sin_h)
    my = scale * (pit_y * cos_h - pit_x * sin_h)
    if p.cruise_direction is CruiseDirection.HEADING:
        mx = mx + v0x
    else:
        mx = mx + v0x * cos_h
        my = my - v0x * sin_h

    turn, magnitude = polar(cx + np.where(extreme, ex, mx), cy + np.where(extreme, ey, my))
    turn = np.where(np.abs(turn) > c.reverse_rad, _PI, turn)
    new_heading = clamp(heading + clamp(turn, c.minus_max_turn_rad, c.max_turn_rad), _MINUS_HALF_PI, _HALF_PI)

    v_extreme = _HALF * (speed + v0x / np.maximum(np.cos(new_heading), _TINY))
    if p.sync_gain_per_s != 0.0:  # l = 0 adds nothing
        sync = obs.partner_x_m - obs.x_m
        v_extreme = v_extreme + p.sync_gain_per_s * np.where(np.isfinite(sync), sync, _ZERO)
    v_middle = magnitude * np.cos(turn) / np.maximum(np.cos(new_heading - heading), _TINY)
    # fmax and fmin drop NaN: a speed that is not a number is v_min.
    v = np.fmin(c.speed_max_m_s, np.fmax(c.speed_min_m_s, np.where(extreme, v_extreme, v_middle)))
    return Command(heading_rad=new_heading, speed_m_s=v)


def flown(previous: Command, new: Command, params: LawParams) -> Command:
    """The command flown during step k under ``params.timing`` (see :class:`Timing`)."""
    return new if params.timing is Timing.IMMEDIATE else previous


def roles(n: int) -> RoleArray:
    """UAV 1 (index 0) follows the upper border, UAV n the lower one, the rest are middle UAVs."""
    r = np.zeros(n, dtype=np.int8)
    if n >= 1:
        r[0] = Role.UPPER
    if n >= 2:
        r[-1] = Role.LOWER
    return r

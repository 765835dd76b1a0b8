"""Back into the valley: a UAV that finds itself outside flies straight back in (beyond the paper).

The law assumes every UAV is inside. Once a gust, a late setpoint or a lost link has carried one across a
border, its barrier sensor still sees that border, but from the outside: on the wrong side of its main
heading, so the law takes it for the other border and its collision factor pushes the UAV further out.
It never comes back (measured: wind gusts of 0.1 m/s put UAV 3 of the regular mission 4 m out for the
rest of the flight).

A controller knows no map, only what it senses, so it keeps each border point it senses, matched from step
to step (the same border's foot moves at most as far as the UAV did, plus the border's bend), with two things
learnt where it first saw it, from the inside: which border it is (the upper one lies to the left of the
valley's main heading, the lower one to its right, as the law takes them) and the inward normal there (from
the border into the valley). A UAV sees the upper border to its right, or the lower one to its left, only from
outside. Where a border bends across the valley (its point near the main heading, ahead or behind), the side
says nothing and the remembered normal tells instead: on its inward side the UAV is inside. Only the range
sensor's readings enter this (where the border is from the UAV), never the position's own noise, and a foot
refined from a few beams may be off by tens of centimetres and still be on the right side. While outside it
flies along the inward normal of the crossed border (as turned by the turn limit) until it sees that border
from the inside again.

The same normals orient the safety filter's border barriers (swarm/core/safety.py), so that a UAV just outside is
pushed back in, not further out.

Pure functions, frozen state, valley frame, metres.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

Line = tuple[float, float, float, float]  # foot x, foot y, inward normal x, y (unit)

# A foot sensed this near the remembered one (beyond what the UAV moved since) is the same border's: the
# valley's borders are never this close to each other where UAVs fly (2 R_p at the least, R_p >= 1 m).
SAME_BORDER_M = 2.0
# Nearer than this to its border the direction from the foot to the UAV is mostly the sensor's rounding and
# the foot's refinement (centimetres): the remembered normal is kept.
NORMAL_MIN_M = 0.1
# A border point more than 17 degrees off the main heading, seen from the UAV, lies on one side of it: the
# upper border's to the left, the lower border's to the right, from inside. Nearer the heading it is where a
# border bends across the valley, and the remembered normal tells the side instead.
SIDE_COS = 0.3
FORGET_STEPS = 4  # blind this many steps in a row, the borders seen before are forgotten


@dataclass(frozen=True)
class Seen:
    """A border point as last sensed: the line there, where the UAV was, how many steps ago."""

    line: Line
    x_m: float
    y_m: float
    steps_ago: int = 0
    # The same border as sensed before (its own ``before`` dropped): how the UAV's clearance to it changed, which
    # the range sensor measures free of the position's error.
    before: Seen | None = None
    label: int = 0  # which border: +1 the upper (left of the main heading), -1 the lower, 0 not told yet


@dataclass(frozen=True)
class Containment:
    seen: tuple[Seen, ...] = ()  # this step's feet first, in their order, then the recently sensed ones
    crossed: Line | None = None  # while outside: the border crossed, its foot as last sensed
    current: int = 0  # how many of ``seen`` were sensed this step
    crossed_label: int = 0  # the crossed border's label (Seen.label)

    @property
    def outside(self) -> bool:
        return self.crossed is not None

    @property
    def current_seen(self) -> tuple[Seen, ...]:
        return self.seen[: self.current]

    @property
    def barrier_lines(self) -> tuple[Line, ...]:
        """What the safety filter keeps clear of: this step's lines and those of the borders seen in the last
        few steps but not in this one (a border does not move; for a few steps the position's drift is small
        against the margins)."""
        return tuple(s.line for s in self.seen)

    @property
    def lines(self) -> tuple[Line, ...]:
        """This step's feet with their inward normals, in the order of the feet given to :func:`update`."""
        return tuple(s.line for s in self.seen[: self.current])


def _match(seen: Sequence[Seen], foot: tuple[float, float], x_m: float, y_m: float) -> int | None:
    """The remembered point nearest ``foot``, if it can be the same border's (every foot takes its own nearest:
    a ring often shows one border's foot twice). What is remembered is one sensing's points (and the crossed
    border's): the nearest of them is the same border's, even after a few blind steps."""
    best, best_d = None, math.inf
    for k, s in enumerate(seen):
        d = math.hypot(foot[0] - s.line[0], foot[1] - s.line[1])
        moved = math.hypot(x_m - s.x_m, y_m - s.y_m)
        if d <= SAME_BORDER_M + moved and d < best_d:
            best, best_d = k, d
    return best


def update(
    state: Containment,
    x_m: float,
    y_m: float,
    feet: Sequence[tuple[float, float]],
    frame_rad: float = 0.0,
    crossed_memory_steps: int = 20,
) -> Containment:
    """The state after this step's sensing: ``feet`` are the feet of the normals to the borders sensed
    now (:func:`swarm.core.sensing.border_points`), from where the UAV was measured (``x_m``, ``y_m``); ``frame_rad``
    the valley's main heading here (the upper border lies to its left, as the law takes it);
    ``crossed_memory_steps`` how long a crossed border out of sight is flown back to."""
    if not feet:
        # Blind this step (the ring's readings lost or stale): keep what was seen, for a few steps, so that
        # the border seen next is told by it, not taken for new and seen from the inside.
        kept = tuple(
            Seen(s.line, s.x_m, s.y_m, s.steps_ago + 1, label=s.label)
            for s in state.seen
            if s.steps_ago + 1 < (crossed_memory_steps if s.line == state.crossed else FORGET_STEPS)
        )
        still = state.crossed if any(s.line == state.crossed for s in kept) else None
        return Containment(kept, still, 0, state.crossed_label if still is not None else 0)
    remembered = list(state.seen)
    if state.crossed is not None and not any(s.line == state.crossed for s in remembered):
        remembered.append(Seen(state.crossed, x_m, y_m, label=state.crossed_label))
    left_x, left_y = -math.sin(frame_rad), math.cos(frame_rad)
    matched: set[int] = set()
    now: list[Seen] = []
    inside_now: list[bool] = []
    crossed: Seen | None = None
    for fx, fy in feet:
        rx, ry = x_m - fx, y_m - fy  # from the border to the UAV: the sensor's own reading
        d = math.hypot(rx, ry)
        k = _match(remembered, (fx, fy), x_m, y_m)
        prev = None if k is None else remembered[k]
        # Which side of the UAV the border lies on, across the main heading: +1 left, -1 right, 0 ahead or
        # behind (there a border bends across the valley and its side says nothing).
        across = -(rx * left_x + ry * left_y) / d if d > 0.0 else 0.0
        side = 1 if across >= SIDE_COS else -1 if across <= -SIDE_COS else 0
        label = 0 if prev is None else prev.label
        # Two witnesses: the side of the main heading the border lies on (the upper border to the left, the
        # lower one to the right, seen from inside; wrong where the main heading turns before the border
        # does), and the remembered normal (wrong where the last foot was refined poorly). Where they
        # disagree, or neither can tell, the UAV stays on the side of that border it was on.
        by_side = 0 if label == 0 or side == 0 else (1 if side == label else -1)
        by_normal = 0
        if prev is not None and math.isfinite(prev.line[2]):
            along = rx * prev.line[2] + ry * prev.line[3]
            if d <= NORMAL_MIN_M:
                by_normal = 1 if along >= 0.0 else -1
            else:
                by_normal = 1 if along >= SIDE_COS * d else -1 if along <= -SIDE_COS * d else 0
        vote = by_side + by_normal
        stays = prev is None or state.crossed is None or prev.line != state.crossed
        inside = vote > 0 if vote != 0 else stays
        if label == 0 and side != 0:
            label = side if inside else -side
        if d > NORMAL_MIN_M:
            nx, ny = (rx / d, ry / d) if inside else (-rx / d, -ry / d)
        elif prev is not None:
            nx, ny = prev.line[2], prev.line[3]
        else:
            nx, ny = math.nan, math.nan
        before = None if prev is None else Seen(prev.line, prev.x_m, prev.y_m, prev.steps_ago, label=prev.label)
        seen = Seen((fx, fy, nx, ny), x_m, y_m, before=before, label=label)
        now.append(seen)
        inside_now.append(inside)
        if k is not None:
            matched.add(k)
        if not inside and crossed is None:
            crossed = seen
    if crossed is None and state.crossed is not None:
        was = next((s for s in remembered if s.line == state.crossed), None)
        if was is not None:
            # Seen from the inside again near where it was crossed: back in. Out of sight: keep flying back
            # along the remembered normal, for as long as flying back across the sensor's range takes.
            moved = math.hypot(x_m - was.x_m, y_m - was.y_m)
            back_in = any(
                ok and math.hypot(s.line[0] - was.line[0], s.line[1] - was.line[1]) <= SAME_BORDER_M + moved
                for s, ok in zip(now, inside_now, strict=True)
            )
            if not back_in and was.steps_ago + 1 < crossed_memory_steps:
                crossed = Seen(was.line, was.x_m, was.y_m, was.steps_ago + 1, label=was.label)
    # A border seen last step but not now (its beams lost while the other border's came) is kept for a few
    # steps, where no foot of this step is near it: seen again, it is told by what was learnt of it, and the
    # filter keeps clear of it meanwhile (traced: the lower border 1.4 m below a UAV missing for three steps
    # while the law drove it there, then, seen from outside, taken for a new border seen from inside).
    older = [
        Seen(s.line, s.x_m, s.y_m, s.steps_ago + 1, label=s.label)
        for k, s in enumerate(remembered)
        if k not in matched
        and s.steps_ago + 1 < FORGET_STEPS
        and (crossed is None or s.line != crossed.line)
        and s.line != state.crossed
        and all(math.hypot(s.line[0] - q.line[0], s.line[1] - q.line[1]) > SAME_BORDER_M for q in now)
    ]
    if crossed is not None and not any(s.line == crossed.line for s in now):
        older.append(crossed)
    return Containment(
        tuple(now) + tuple(older),
        None if crossed is None else crossed.line,
        len(now),
        0 if crossed is None else crossed.label,
    )


def way_back_rad(state: Containment) -> float | None:
    """The heading that leads back in (valley frame), while outside."""
    if state.crossed is None:
        return None
    return math.atan2(state.crossed[3], state.crossed[2])

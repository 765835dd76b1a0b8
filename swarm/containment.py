"""Back into the valley: a UAV that finds itself outside flies straight back in (beyond the paper).

The law assumes every UAV is inside. Once a gust, a late setpoint or a lost link has carried one across a
border, its barrier sensor still sees that border, but from the outside: on the wrong side of its main
heading, so the law takes it for the other border and its collision factor pushes the UAV further out.
It never comes back (measured: wind gusts of 0.1 m/s put UAV 3 of the regular mission 4 m out for the
rest of the flight).

A controller knows no map, only what it senses, so it keeps the tangent line of each border it sensed at
its last step inside (the foot of the normal, and the inward normal: from the border towards the UAV). A
UAV is *outside* when it has crossed one of those lines and the border it sensed near that foot now lies
on the valley's side of it: both, so that a bend of the border alone (the UAV past the tangent line of a
pocket) is not taken for a crossing. While outside it flies along the inward normal of the crossed
border (as turned by the turn limit) until that border is behind it again.

Pure functions, frozen state, valley frame, metres.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

Line = tuple[float, float, float, float]  # foot x, foot y, inward normal x, y (unit)

SAME_BORDER_M = 2.0  # a foot sensed this near the remembered one is the same border's
MIN_DISTANCE_M = 1e-6


@dataclass(frozen=True)
class Containment:
    inside_lines: tuple[Line, ...] = ()  # the borders sensed at the last step inside
    crossed: Line | None = None  # while outside: the border crossed, its foot as last sensed

    @property
    def outside(self) -> bool:
        return self.crossed is not None


def _lines(x_m: float, y_m: float, feet: Sequence[tuple[float, float]]) -> tuple[Line, ...]:
    out = []
    for fx, fy in feet:
        d = math.hypot(x_m - fx, y_m - fy)
        if d > MIN_DISTANCE_M:
            out.append((fx, fy, (x_m - fx) / d, (y_m - fy) / d))
    return tuple(out)


def _near(line: Line, feet: Sequence[tuple[float, float]]) -> tuple[float, float] | None:
    fx, fy = line[0], line[1]
    best = min(feet, key=lambda f: math.hypot(f[0] - fx, f[1] - fy), default=None)
    if best is None or math.hypot(best[0] - fx, best[1] - fy) > SAME_BORDER_M:
        return None
    return best


def update(state: Containment, x_m: float, y_m: float, feet: Sequence[tuple[float, float]]) -> Containment:
    """The state after this step's sensing: ``feet`` are the feet of the normals to the borders sensed
    now (:func:`swarm.sensing.border_points`)."""
    if state.crossed is not None:
        line = state.crossed
        foot = _near(line, feet)
        if foot is None:
            # The crossed border out of sight: keep flying back along the remembered normal.
            return state
        ahead = (foot[0] - x_m) * line[2] + (foot[1] - y_m) * line[3] > 0.0
        if ahead:
            return Containment((), (foot[0], foot[1], line[2], line[3]))
        return Containment(_lines(x_m, y_m, feet), None)  # across it again: inside
    for line in state.inside_lines:
        fx, fy, nx, ny = line
        beyond = (x_m - fx) * nx + (y_m - fy) * ny < 0.0
        if not beyond:
            continue
        foot = _near(line, feet)
        if foot is not None and (foot[0] - x_m) * nx + (foot[1] - y_m) * ny > 0.0:
            return Containment((), (foot[0], foot[1], nx, ny))
    return Containment(_lines(x_m, y_m, feet), None)


def way_back_rad(state: Containment) -> float | None:
    """The heading that leads back in (valley frame), while outside."""
    if state.crossed is None:
        return None
    return math.atan2(state.crossed[3], state.crossed[2])

"""The border guard: obstacle avoidance at corners, the layer the paper leaves to other work.

The collision factor (13) pushes a UAV away from the nearest point of each border with a strength of at
most r_m. Along a smooth border that is enough; round a sharp convex corner it is not always: when the
chain bends round the corner, eq. (15)'s pull towards the neighbours' midpoint points across the corner
and can outweigh the push, and a middle UAV cuts through the hill. The paper handles "corners and traps"
by combining its law with obstacle avoidance from [25, 26] and does not say how; this is ours.

Each period, after the law, the guard checks the command against every border point the UAV senses: the
step it is about to fly must not end within ``clearance_m`` of the border's tangent line at that point (a
half-plane; at a corner the tangent line through the tip, which is conservative). A command that keeps
clear is flown unchanged: the guard is silent wherever the law keeps its distance, which is almost
everywhere. Otherwise the guard flies the nearest heading within the turn limit (and within 90 degrees of
the main heading, as the law) that keeps clear, as fast as it may up to the law's speed; if none does,
the one that keeps the most room at v_min.

Pure and vectorised over UAVs, like the law; border points are given as (owner, x, y) rows.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from swarm.core.geometry import wrap
from swarm.core.law import Command, LawParams

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True)
class GuardParams:
    clearance_m: float  # no step ends closer than this to a sensed border's tangent line
    max_turn_rad: float  # dtheta_max
    speed_min_m_s: float  # v_min
    period_s: float  # T
    candidates: int = 41  # headings tried across [-dtheta_max, dtheta_max]


def guard(
    *,
    x_m: FloatArray,
    y_m: FloatArray,
    heading_rad: FloatArray,
    frame_rad: FloatArray,
    command: Command,
    owner: IntArray,
    border_x_m: FloatArray,
    border_y_m: FloatArray,
    params: GuardParams,
    active: BoolArray | None = None,
) -> tuple[Command, BoolArray]:
    """The command to fly, and which UAVs the guard changed. ``heading_rad`` is each UAV's heading
    before the command (the turn limit counts from it), ``frame_rad`` its main heading; all in the
    valley frame. UAVs not ``active`` (not flying the law yet) are left alone."""
    n = x_m.size
    h_cmd, v_cmd = command.heading_rad, command.speed_m_s
    changed = np.zeros(n, dtype=bool)
    if owner.size == 0:
        return command, changed
    g, T = params.clearance_m, params.period_s
    px, py = x_m[owner], y_m[owner]
    dx, dy = px - border_x_m, py - border_y_m
    d = np.hypot(dx, dy)
    ok = np.isfinite(d) & (d > 0.0)
    if not ok.any():
        return command, changed
    owner, dx, dy, d = owner[ok], dx[ok], dy[ok], d[ok]
    nx, ny = dx / d, dy / d  # from the border towards the UAV
    room = d - g  # how far the UAV may still go towards the border's tangent line

    def bound(heading: FloatArray) -> FloatArray:
        """Per (UAV, candidate): the largest speed that keeps clear of every sensed border point."""
        hk = heading[owner]  # (m, K)
        approach = -(np.cos(hk) * nx[:, None] + np.sin(hk) * ny[:, None])
        with np.errstate(divide="ignore", invalid="ignore"):
            b = np.where(approach > 1e-12, room[:, None] / (T * approach), math.inf)
        out = np.full((n, heading.shape[1]), math.inf)
        np.minimum.at(out, owner, b)
        return out

    first = bound(h_cmd[:, None])[:, 0]
    unsafe = first < v_cmd
    if active is not None:
        unsafe &= active
    if not unsafe.any():
        return command, changed
    # Candidate headings: the law's own first, then a fan within the turn limit and the frame.
    fan = np.linspace(-params.max_turn_rad, params.max_turn_rad, params.candidates)
    cand = np.concatenate([h_cmd[:, None], heading_rad[:, None] + fan[None, :]], axis=1)
    rel = wrap(cand - frame_rad[:, None])
    cand = frame_rad[:, None] + np.clip(rel, -math.pi / 2, math.pi / 2)
    b = bound(cand)
    v_min = params.speed_min_m_s
    feasible = b >= v_min
    dev = np.abs(wrap(cand - h_cmd[:, None]))
    score = np.where(feasible, dev, math.inf)
    best = np.argmin(score, axis=1)
    rows = np.arange(n)
    none = ~feasible.any(axis=1)
    if none.any():
        # Nothing keeps clear at v_min: keep the most room (the least overshoot of the tangent line).
        hk = cand[owner]
        approach = -(np.cos(hk) * nx[:, None] + np.sin(hk) * ny[:, None])
        slack = room[:, None] - v_min * T * np.maximum(approach, 0.0)
        worst = np.full(cand.shape, math.inf)
        np.minimum.at(worst, owner, slack)
        best = np.where(none, np.argmax(worst, axis=1), best)
    h_new = np.where(unsafe, cand[rows, best], h_cmd)
    v_new = np.where(unsafe, np.clip(np.minimum(v_cmd, b[rows, best]), v_min, None), v_cmd)
    changed = unsafe
    return Command(np.where(unsafe, wrap(h_new), h_cmd), v_new), changed


def avoid_stopped(
    *,
    x_m: float,
    y_m: float,
    before: Command,
    command: Command,
    frame_rad: float,
    stopped: Sequence[tuple[float, float]],
    law: LawParams,
    safety_radius_m: float,
    period_s: float,
) -> tuple[Command, bool]:
    """Beyond the paper: one UAV's command kept clear of vehicles that hover (their controller is gone,
    their autopilot's GUIDED timeout has stopped them; the barrier sensor reports them). The law flies
    every UAV at v_min or faster and within 90 degrees of the main heading, so it can only pass such an
    obstacle, not wait; its collision factor (13) alone let a chain neighbour pass within 1.7 m (< 2 R_p).
    The guard above, with each stopped vehicle as a point obstacle and a clearance of 2.5 R_p, keeps every
    step's end outside 2 R_p of it. ``before`` is the UAV's last command (the turn limit counts from it)."""
    if not stopped:
        return command, False
    pts = np.asarray(stopped, dtype=float).reshape(-1, 2)
    out, changed = guard(
        x_m=np.array([x_m]),
        y_m=np.array([y_m]),
        heading_rad=np.asarray(before.heading_rad, dtype=float),
        frame_rad=np.array([frame_rad]),
        command=command,
        owner=np.zeros(pts.shape[0], dtype=np.intp),
        border_x_m=pts[:, 0],
        border_y_m=pts[:, 1],
        params=GuardParams(2.5 * safety_radius_m, law.max_turn_rad, law.speed_min_m_s, period_s),
    )
    return out, bool(changed[0])

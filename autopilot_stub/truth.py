"""Ground truth: every vehicle's state at every step, and every collision, as the world flew them.

Two files, appended and flushed step by step, so a run stopped by a signal or a crash still leaves a
readable record:

- the trajectory CSV, ``step,t,uav,x,y,heading,speed`` (valley frame, metres, radians, m/s; the header
  and number formats of ``swarm.io.results``, so ``swarm.io.results.read_trajectory_csv`` reads it and
  ``swarm.core.metrics`` computes the figures from it). ``speed`` and ``heading`` are those flown during the
  step that ended there (model (3)'s state);
- the events file, one JSON object per line, each with ``event``, ``step`` and ``t_s``: ``start``,
  ``collision`` / ``collision_end`` (see :class:`CollisionTracker`), ``lockstep_timeout``, the vehicles'
  own events (``arm``, ``takeoff``, ``lockstep_join``, ``guid_timeout``, ...; with ``uav``) and a final
  ``end`` with every counter.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

import numpy as np
import numpy.typing as npt

from swarm.core.geometry import Valley, pairs_within
from swarm.io.results import TRAJECTORY_HEADER

FloatArray = npt.NDArray[np.float64]


@dataclass
class _Episode:
    kind: str
    uavs: tuple[int, ...]
    first_step: int
    last_step: int
    worst_m: float


class CollisionTracker:
    """Collision episodes judged step by step on the ground truth, as ``swarm.core.metrics`` judges them: a
    pair closer than 2 R_p, or a vehicle within R_p of a border or outside the valley (kind ``border``,
    ``outside`` true when it began outside). Each maximal run of steps is one episode: a ``collision``
    event when it begins (``uavs`` 1-based, ``x_m`` where, ``distance_m`` the pair distance or the
    border clearance, negative outside) and a ``collision_end`` when it ends (``first_step``,
    ``last_step``, ``worst_m``)."""

    def __init__(self, valley: Valley, safety_radius_m: float) -> None:
        self.valley = valley
        self.r_p = safety_radius_m
        self.active: dict[tuple[str, tuple[int, ...]], _Episode] = {}
        self.episodes = 0

    def update(self, step: int, x_m: FloatArray, y_m: FloatArray) -> list[dict[str, Any]]:
        events: list[dict[str, Any]] = []
        seen: dict[tuple[str, tuple[int, ...]], tuple[float, float, bool]] = {}
        pairs = pairs_within(x_m, y_m, 2.0 * self.r_p)
        for i, j, d in zip(pairs.i.tolist(), pairs.j.tolist(), pairs.distance_m.tolist(), strict=True):
            if i < j and d < 2.0 * self.r_p:
                seen[("pair", (i + 1, j + 1))] = (d, 0.5 * (x_m[i] + x_m[j]), False)
        inside = self.valley.contains(x_m, y_m)
        # Within R_p of a border: a short search for everyone; the full one only for those outside.
        near = np.fmin(
            self.valley.upper.nearest(x_m, y_m, self.r_p).distance_m,
            self.valley.lower.nearest(x_m, y_m, self.r_p).distance_m,
        )
        out = np.flatnonzero(~inside)
        if out.size:
            ox, oy = x_m[out], y_m[out]
            near[out] = np.fmin(
                self.valley.upper.nearest(ox, oy, math.inf).distance_m,
                self.valley.lower.nearest(ox, oy, math.inf).distance_m,
            )
        clearance = np.where(inside, near, -near)
        for i in np.flatnonzero(~inside | (clearance < self.r_p)).tolist():
            c = float(clearance[i])
            seen[("border", (i + 1,))] = (c if math.isfinite(c) else -math.inf, float(x_m[i]), not bool(inside[i]))
        for key, (value, x, outside) in seen.items():
            ep = self.active.get(key)
            if ep is None:
                self.active[key] = _Episode(key[0], key[1], step, step, value)
                self.episodes += 1
                ev: dict[str, Any] = {"event": "collision", "kind": key[0], "uavs": list(key[1]), "x_m": x}
                ev["distance_m" if key[0] == "pair" else "clearance_m"] = value
                if key[0] == "border":
                    ev["outside"] = outside
                events.append(ev)
            else:
                ep.last_step = step
                ep.worst_m = min(ep.worst_m, value)
        for key in [k for k in self.active if k not in seen]:
            events.append(self._end(self.active.pop(key)))
        return events

    def close(self) -> list[dict[str, Any]]:
        out = [self._end(ep) for ep in self.active.values()]
        self.active.clear()
        return out

    @staticmethod
    def _end(ep: _Episode) -> dict[str, Any]:
        return {
            "event": "collision_end",
            "kind": ep.kind,
            "uavs": list(ep.uavs),
            "first_step": ep.first_step,
            "last_step": ep.last_step,
            "worst_m": ep.worst_m,
        }


def _json_default(value: object) -> object:
    if isinstance(value, np.generic):
        return value.item()
    return str(value)


def _plain(value: object) -> object:
    if isinstance(value, float) and not math.isfinite(value):
        return None if math.isnan(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


class TruthLog:
    """The two ground-truth files (either may be None: not written). A write that fails (a full disk)
    stops all writing, keeps what was written and sets :attr:`failed`; the stub then stops."""

    def __init__(self, trajectory: Path | None, events: Path | None) -> None:
        self.trajectory_path = trajectory
        self.events_path = events
        self._csv: TextIO | None = None
        self._events: TextIO | None = None
        self.failed: OSError | None = None
        for path in (trajectory, events):
            if path is not None:
                path.parent.mkdir(parents=True, exist_ok=True)
        if trajectory is not None:
            self._csv = trajectory.open("w", encoding="utf-8")
            self._csv.write(TRAJECTORY_HEADER + "\n")
            self._csv.flush()
        if events is not None:
            self._events = events.open("w", encoding="utf-8")

    def step(self, step: int, t_s: float, x: FloatArray, y: FloatArray, heading: FloatArray, speed: FloatArray) -> None:
        if self._csv is None:
            return
        head = f"{step},{t_s:.3f},"
        rows = zip(x.tolist(), y.tolist(), heading.tolist(), speed.tolist(), strict=True)
        self._write(
            self._csv,
            "".join(f"{head}{u},{a:.6f},{b:.6f},{c:.6f},{d:.6f}\n" for u, (a, b, c, d) in enumerate(rows, 1)),
        )

    def event(self, record: dict[str, Any]) -> None:
        if self._events is None:
            return
        self._write(self._events, json.dumps(_plain(record), default=_json_default, allow_nan=False) + "\n")

    def _write(self, f: TextIO, text: str) -> None:
        try:
            f.write(text)
            f.flush()
        except OSError as exc:
            # Most likely ENOSPC. A reader tolerates the half-written row this may leave at the end.
            self.failed = exc
            self._close(quiet=True)

    def _close(self, quiet: bool) -> None:
        files, self._csv, self._events = (self._csv, self._events), None, None
        for f in files:
            if f is None:
                continue
            try:
                f.close()
            except OSError:
                if not quiet:
                    raise

    def close(self) -> None:
        self._close(quiet=self.failed is not None)

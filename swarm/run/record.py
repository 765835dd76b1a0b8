"""The Rerun recording of a flight (``flight.rrd``), from its ground-truth trajectory.

Entities (valley frame, metres; timelines ``step`` and ``sim_time``):

    valley/upper, valley/lower     the borders (static line strips; dashed borders are virtual)
    uavs                           the UAVs, labelled 1..n
    uavs/coverage                  each UAV's coverage disk (radius R_a)
    uavs/trails                    the last TRAIL_STEPS positions of each UAV
    sensed/borders                 the nearest border points each UAV's barrier sensor sees (within R_s)
    chain                          the chain of neighbours 1-2-...-n
    plan/virtual_borders           missions with virtual borders: those UAV 1 knew at the end (static)
    plan/main_heading              missions whose main heading changes: an arrow from the swarm's centre
                                   along each new main heading, at the step it was agreed
    coverage/area                  the ground covered so far (disks along the flown paths)
    metrics/speed/<i>, metrics/heading/<i>, metrics/separation, metrics/min_pair_half,
    metrics/min_border, metrics/coverage          time series

The recorder can write a file, stream to a viewer (``live=True``), or both. A live run feeds it step by
step (``log_step``) so that it shows the flight as it happens, flushed as it goes, so a run that stops
half-way still leaves a readable file. A whole flight (``record_trajectory``: the in-process engine, a run's
ground truth at its end) goes in columns, one ``send_columns`` call per entity (``log_flight``), with the
same rows as step by step: a ``log`` call costs some 30 us, a value in a column well under one.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pyarrow as pa
import rerun as rr

from swarm.core.geometry import Valley
from swarm.core.metrics import Trajectory, border_clearance, coverage
from swarm.mission.loader import Mission

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
TRAIL_STEPS = 60
COVERAGE_EVERY = 50  # steps between coverage updates (the metric costs a few ms)
APP_ID = "valley-swarm"


def _border_strip(valley: Valley, which: str, x_lo: float, x_hi: float) -> FloatArray | None:
    border = valley.upper if which == "upper" else valley.lower
    xs = np.linspace(x_lo, x_hi, 1500)
    ys = border.y_at(xs)
    if np.all(np.isnan(ys)):
        try:
            pts = valley.outline()
        except ValueError:
            return None
        return pts
    keep = np.isfinite(ys)
    return np.column_stack([xs[keep], ys[keep]])


class Recorder:
    def __init__(
        self,
        mission: Mission,
        path: Path | None,
        *,
        live: bool = False,
        recording_id: str | None = None,
        x_range: tuple[float, float] | None = None,
    ) -> None:
        self.mission = mission
        self.rec = rr.RecordingStream(APP_ID, recording_id=recording_id)
        if live:
            # A viewer of its own, fed while the flight goes on; the file is written all the same. Without a
            # viewer (no display, none installed) the flight goes on with the file alone.
            try:
                self.rec.spawn(connect=False)
            except RuntimeError as exc:
                first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
                print(f"warning: no live Rerun viewer ({first}); writing the recording only", file=sys.stderr)
                live = False
        if live:
            sinks: list[rr.FileSink | rr.GrpcSink] = [rr.GrpcSink()]
            if path is not None:
                sinks.append(rr.FileSink(str(path)))
            self.rec.set_sinks(*sinks)
        elif path is not None:
            self.rec.save(str(path))
        self.n = mission.n
        lo, hi = x_range or mission.x_range_m
        for which in ("upper", "lower"):
            strip = _border_strip(mission.valley, which, lo - 20.0, hi + 20.0)
            if strip is not None:
                self.rec.log(
                    f"valley/{which}", rr.LineStrips2D([strip], colors=[[20, 20, 20]], radii=[0.25]), static=True
                )
        self.history: list[tuple[FloatArray, FloatArray]] = []
        self.t: list[float] = []
        self.colors = _palette(self.n)

    def log_step(
        self, k: int, t_s: float, x_m: FloatArray, y_m: FloatArray, heading_rad: FloatArray, speed_m_s: FloatArray
    ) -> None:
        rec, m = self.rec, self.mission
        rec.set_time("step", sequence=k)
        rec.set_time("sim_time", duration=t_s)
        pos = np.column_stack([x_m, y_m])
        self.history.append((np.array(x_m, dtype=float), np.array(y_m, dtype=float)))
        self.t.append(t_s)
        labels = [str(i + 1) for i in range(self.n)]
        rec.log("uavs", rr.Points2D(pos, radii=[0.6], colors=self.colors, labels=labels))
        rec.log("uavs/coverage", rr.Points2D(pos, radii=[m.coverage_radius_m], colors=[[60, 160, 60, 40]]))
        hx = np.array([h[0] for h in self.history[-TRAIL_STEPS:]])
        hy = np.array([h[1] for h in self.history[-TRAIL_STEPS:]])
        rec.log(
            "uavs/trails",
            rr.LineStrips2D(
                [np.column_stack([hx[:, i], hy[:, i]]) for i in range(self.n)], colors=self.colors, radii=[0.12]
            ),
        )
        rec.log("chain", rr.LineStrips2D([pos], colors=[[40, 90, 200]], radii=[0.08]))
        sensed = []
        for border in (m.valley.upper, m.valley.lower):
            near = border.nearest(np.asarray(x_m, dtype=float), np.asarray(y_m, dtype=float), m.sensing_radius_m)
            ok = np.isfinite(near.distance_m)
            sensed.append(np.column_stack([near.x_m[ok], near.y_m[ok]]))
        rec.log("sensed/borders", rr.Points2D(np.vstack(sensed), radii=[0.35], colors=[[220, 120, 0]]))
        if k % COVERAGE_EVERY == 0 and len(self.history) >= 2:
            self._log_coverage()

    def _log_coverage(self) -> None:
        m, rec = self.mission, self.rec
        xs = np.array([h[0] for h in self.history])
        ys = np.array([h[1] for h in self.history])
        step = max(1, len(self.history) // 400)
        centres = np.column_stack([xs[::step].ravel(), ys[::step].ravel()])
        rec.log("coverage/area", rr.Points2D(centres, radii=[m.coverage_radius_m], colors=[[60, 160, 60, 25]]))
        traj = Trajectory(np.array(self.t), xs, ys, np.zeros_like(xs), np.zeros_like(xs))
        x_to = float(xs[-1].min())
        if x_to > m.coverage_from_x_m and m.valley.is_function_of_x:
            cov = coverage(traj, m.valley, m.coverage_radius_m, m.coverage_from_x_m, x_to, column_m=0.25)
            rec.log("metrics/coverage", rr.Scalars(cov.fraction))

    def log_flight(self, traj: Trajectory, first_step: int = 0) -> None:
        """Every per-step entity of a whole flight, one ``send_columns`` call each: the rows that
        :meth:`log_step` would log at steps ``first_step``.. (without its wall-clock ``log_time``)."""
        rec, m, n, K = self.rec, self.mission, traj.n, traj.steps
        if K == 0:
            return
        steps = np.arange(first_step, first_step + K)
        times = [rr.TimeColumn("step", sequence=steps), rr.TimeColumn("sim_time", duration=traj.t_s)]
        pos = np.stack([traj.x_m, traj.y_m], axis=-1)  # (K, n, 2)
        flat = pos.reshape(-1, 2)
        per_uav = np.full(K, n)
        colors = np.tile(np.asarray(self.colors, dtype=np.uint8).reshape(-1, 3), (K, 1))
        rec.send_columns(
            "uavs",
            indexes=times,
            columns=[
                *rr.Points2D.columns(
                    positions=flat, colors=colors, labels=[str(i + 1) for i in range(n)] * K
                ).partition(per_uav),
                *rr.Points2D.columns(radii=np.full(K, 0.6)),
            ],
        )
        rec.send_columns(
            "uavs/coverage",
            indexes=times,
            columns=[
                *rr.Points2D.columns(positions=flat).partition(per_uav),
                *rr.Points2D.columns(radii=np.full(K, m.coverage_radius_m), colors=np.tile([60, 160, 60, 40], (K, 1))),
            ],
        )
        rec.send_columns(
            "uavs/trails",
            indexes=times,
            columns=[
                *rr.LineStrips2D.columns(strips=_trails(traj), colors=colors).partition(per_uav),
                *rr.LineStrips2D.columns(radii=np.full(K, 0.12)),
            ],
        )
        rec.send_columns(
            "chain",
            indexes=times,
            columns=rr.LineStrips2D.columns(
                strips=_strips(flat, np.arange(0, K * n + 1, n)),
                colors=np.tile([40, 90, 200], (K, 1)),
                radii=np.full(K, 0.08),
            ),
        )
        # The barrier sensors' border points: each step the upper border's found points, then the lower's.
        x, y = traj.x_m.ravel(), traj.y_m.ravel()
        seen = [border.nearest(x, y, m.sensing_radius_m) for border in (m.valley.upper, m.valley.lower)]
        sx = np.hstack([s.x_m.reshape(K, n) for s in seen])
        sy = np.hstack([s.y_m.reshape(K, n) for s in seen])
        ok = np.isfinite(np.hstack([s.distance_m.reshape(K, n) for s in seen]))
        rec.send_columns(
            "sensed/borders",
            indexes=times,
            columns=[
                *rr.Points2D.columns(positions=np.column_stack([sx[ok], sy[ok]])).partition(ok.sum(axis=1)),
                *rr.Points2D.columns(radii=np.full(K, 0.35), colors=np.tile([220, 120, 0], (K, 1))),
            ],
        )
        self._log_coverage_column(traj, first_step)

    def _log_coverage_column(self, traj: Trajectory, first_step: int) -> None:
        """The ground covered and the coverage so far, every COVERAGE_EVERY steps, as :meth:`log_step` logs them."""
        m = self.mission
        at = [k for k in range(1, traj.steps) if (first_step + k) % COVERAGE_EVERY == 0]
        if not at:
            return
        centres, counts, covered, cov_at = [], [], [], []
        for k in at:
            xs, ys = traj.x_m[: k + 1], traj.y_m[: k + 1]
            step = max(1, (k + 1) // 400)
            centres.append(np.column_stack([xs[::step].ravel(), ys[::step].ravel()]))
            counts.append(centres[-1].shape[0])
            x_to = float(xs[-1].min())
            if x_to > m.coverage_from_x_m and m.valley.is_function_of_x:
                part = Trajectory(traj.t_s[: k + 1], xs, ys, np.zeros_like(xs), np.zeros_like(xs))
                cov = coverage(part, m.valley, m.coverage_radius_m, m.coverage_from_x_m, x_to, column_m=0.25)
                covered.append(cov.fraction)
                cov_at.append(k)
        steps = np.asarray(at) + first_step
        self.rec.send_columns(
            "coverage/area",
            indexes=[rr.TimeColumn("step", sequence=steps), rr.TimeColumn("sim_time", duration=traj.t_s[at])],
            columns=[
                *rr.Points2D.columns(positions=np.vstack(centres)).partition(counts),
                *rr.Points2D.columns(
                    radii=np.full(len(at), m.coverage_radius_m), colors=np.tile([60, 160, 60, 25], (len(at), 1))
                ),
            ],
        )
        if cov_at:
            self.rec.send_columns(
                "metrics/coverage",
                indexes=[
                    rr.TimeColumn("step", sequence=np.asarray(cov_at) + first_step),
                    rr.TimeColumn("sim_time", duration=traj.t_s[cov_at]),
                ],
                columns=rr.Scalars.columns(scalars=covered),
            )

    def log_series(self, traj: Trajectory, first_step: int = 0) -> None:
        """Per-step time series of a whole flight, in columns (cheap)."""
        rec, m = self.rec, self.mission
        steps = np.arange(first_step, first_step + traj.steps)
        times = rr.TimeColumn("step", sequence=steps), rr.TimeColumn("sim_time", duration=traj.t_s)
        for i in range(traj.n):
            rec.send_columns(
                f"metrics/speed/{i + 1}", indexes=times, columns=rr.Scalars.columns(scalars=traj.speed_m_s[:, i])
            )
            rec.send_columns(
                f"metrics/heading/{i + 1}", indexes=times, columns=rr.Scalars.columns(scalars=traj.heading_rad[:, i])
            )
        half_pair = np.full(traj.steps, math.nan)
        if 1 < traj.n <= 400:
            # Every pair at every step, in blocks of steps of some 4 million pairs.
            block = max(1, 4_000_000 // (traj.n * traj.n))
            off_diagonal = ~np.eye(traj.n, dtype=bool)
            for a in range(0, traj.steps, block):
                xs, ys = traj.x_m[a : a + block], traj.y_m[a : a + block]
                d = np.hypot(xs[:, :, None] - xs[:, None, :], ys[:, :, None] - ys[:, None, :])
                half_pair[a : a + block] = np.where(off_diagonal, d, np.inf).min(axis=(1, 2)) / 2.0
        du, dl, inside = border_clearance(traj, m.valley)
        border = np.where(inside, np.minimum(du, dl), -np.minimum(du, dl)).min(axis=1)
        rec.send_columns("metrics/min_pair_half", indexes=times, columns=rr.Scalars.columns(scalars=half_pair))
        rec.send_columns("metrics/min_border", indexes=times, columns=rr.Scalars.columns(scalars=border))
        rec.send_columns(
            "metrics/separation", indexes=times, columns=rr.Scalars.columns(scalars=np.fmin(half_pair, border))
        )

    def flush(self) -> None:
        self.rec.flush()

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()


def _strips(points: FloatArray, offsets: IntArray) -> pa.Array:
    """Line strips as one Arrow array: strip j is points[offsets[j]:offsets[j + 1]] (built at once: the
    SDK converts a list of strips one strip at a time)."""
    strip_type = rr.components.LineStrip2DBatch._ARROW_DATATYPE
    coords = pa.array(np.ascontiguousarray(points, dtype=np.float32).ravel())
    return pa.ListArray.from_arrays(
        pa.array(offsets.astype(np.int32)),
        pa.FixedSizeListArray.from_arrays(coords, type=strip_type.value_type),
        type=strip_type,
    )


def _trails(traj: Trajectory) -> pa.Array:
    """Each UAV's last TRAIL_STEPS positions at every step (the trails of :meth:`Recorder.log_step`), as
    strips in step-major, UAV-minor order."""
    K, n = traj.steps, traj.n
    length = np.minimum(np.arange(K) + 1, TRAIL_STEPS)  # per step
    per_strip = np.repeat(length, n)
    offsets = np.concatenate([[0], np.cumsum(per_strip)])
    strip = np.repeat(np.arange(K * n), per_strip)
    row, uav = strip // n, strip % n
    at = row - per_strip[strip] + 1 + (np.arange(offsets[-1]) - offsets[strip])
    return _strips(np.column_stack([traj.x_m[at, uav], traj.y_m[at, uav]]), offsets)


def _palette(n: int) -> list[list[int]]:
    out = []
    for i in range(n):
        h = i / max(n, 1)
        r = int(127 + 127 * math.cos(2 * math.pi * h))
        g = int(127 + 127 * math.cos(2 * math.pi * (h - 1 / 3)))
        b = int(127 + 127 * math.cos(2 * math.pi * (h - 2 / 3)))
        out.append([r, g, b])
    return out


def log_plan(rec: rr.RecordingStream, plan_info: Mapping[str, Any], first_step: int = 0) -> None:
    """What a planned flight did beyond the law (``plan.json``'s keys): its virtual borders and its
    main-heading changes."""
    walls = [np.asarray(w, dtype=float) for w in plan_info.get("virtual_borders") or () if len(w) >= 2]
    if walls:
        rec.log("plan/virtual_borders", rr.LineStrips2D(walls, colors=[[120, 120, 120]], radii=[0.2]), static=True)
    for ch in plan_info.get("main_heading_changes") or ():
        rec.set_time("step", sequence=first_step + int(ch["step"]))
        rec.set_time("sim_time", duration=float(ch["t_s"]))
        psi = math.radians(float(ch["heading_deg"]))
        rec.log(
            "plan/main_heading",
            rr.Arrows2D(
                origins=[[float(ch["x_m"]), float(ch["y_m"])]],
                vectors=[[10.0 * math.cos(psi), 10.0 * math.sin(psi)]],
                labels=[f"{float(ch['heading_deg']):.0f} deg (UAV {ch['proposer_uav']})"],
                colors=[[0, 0, 0]],
            ),
        )


def record_trajectory(
    mission: Mission,
    traj: Trajectory,
    path: Path,
    *,
    live: bool = False,
    first_step: int = 0,
    plan_info: Mapping[str, Any] | None = None,
) -> None:
    """A whole flight at once (the in-process engine, or the ground truth after a run), with what its
    plan did when it had one."""
    lo = float(np.nanmin(traj.x_m)) if traj.steps else mission.x_range_m[0]
    hi = float(np.nanmax(traj.x_m)) if traj.steps else mission.x_range_m[1]
    r = Recorder(mission, path, live=live, x_range=(lo, hi))
    try:
        r.log_flight(traj, first_step)
        r.log_series(traj, first_step)
        if plan_info:
            log_plan(r.rec, plan_info, first_step)
    finally:
        r.close()

"""Fit the stub's copter velocity loop (swarm.core.dynamics.VelocityLoop) to a recorded autopilot response.

    python tools/fit_velocity_loop.py [--csv FILE] [--json OUT]

The recording (default: tests/data/arducopter-4.5.7-sitl-velocity-steps.csv, a copy of ../shared/evidence/'s,
ArduPilot Copter 4.5.7 SITL in GUIDED) has rows ``t_s,kind,vn,ve,yaw_rad,n,e``: ``setpoint`` rows (velocity
setpoints, stamped with the newest telemetry time when sent), ``position`` rows (LOCAL_POSITION_NED at 20 Hz) and
``attitude`` rows. The loop flies the setpoint schedule with :func:`swarm.core.dynamics.fly` (the loop is
isotropic, so north and east serve as its x and y), and Levenberg-Marquardt least squares on the velocity (both
axes, every position row from the first setpoint on) fits accel_max, jerk_max, time_constant and drag, the gains
staying ArduPilot's defaults. It prints the fitted values, the RMS error per axis, the 63 % / 90 % rise times of
model and data for every setpoint change, and the largest yaw rate of the recording (the loop's yaw_rate_max).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from swarm.core import dynamics
from swarm.core.dynamics import ARDUCOPTER, Limits, VelocityLoop

FloatArray = npt.NDArray[np.float64]

ROOT = Path(__file__).resolve().parent.parent
EVIDENCE = ROOT / "tests" / "data" / "arducopter-4.5.7-sitl-velocity-steps.csv"  # a copy of ../shared/evidence/
FITTED = ("accel_max_m_s2", "jerk_max_m_s3", "time_constant_s", "drag_per_s")
# Flown only through the loop: no speed limit of the law's, no turn limit (the loop has none).
_LIMITS = Limits(speed_min_m_s=0.0, speed_max_m_s=math.inf, max_turn_rad=math.pi, period_s=1.0)
_ALT_M = 10.0
_YAW_WINDOW_S = 2.0  # the sustained yaw rate: over this long (a turn starts faster, then slews)


class RecordingError(ValueError):
    """A recording that cannot be fitted."""


@dataclass(frozen=True)
class Recording:
    t_s: FloatArray  # position rows (the samples fitted), from the first setpoint on
    vel_ned_m_s: FloatArray  # (samples, 2): north, east
    setpoint_t_s: FloatArray
    setpoint_ned_m_s: FloatArray  # (setpoints, 2)
    yaw_t_s: FloatArray  # attitude rows
    yaw_rad: FloatArray


def read_recording(path: Path) -> Recording:
    """The rows of a recording; RecordingError naming the line of anything malformed."""
    setpoints: list[tuple[float, float, float]] = []
    samples: list[tuple[float, float, float]] = []
    yaws: list[tuple[float, float]] = []
    try:
        with path.open(newline="", encoding="utf-8") as f:
            rows = csv.DictReader(f)
            missing = {"t_s", "kind", "vn", "ve", "yaw_rad"} - set(rows.fieldnames or ())
            if missing:
                raise RecordingError(f"{path}: no column {', '.join(sorted(missing))}")
            for line, row in enumerate(rows, start=2):
                try:
                    t = float(row["t_s"])
                    if row["kind"] == "setpoint":
                        setpoints.append((t, float(row["vn"]), float(row["ve"])))
                    elif row["kind"] == "position":
                        samples.append((t, float(row["vn"]), float(row["ve"])))
                    elif row["kind"] == "attitude":
                        yaws.append((t, float(row["yaw_rad"])))
                except (TypeError, ValueError):
                    raise RecordingError(f"{path}:{line}: expected numbers in t_s, vn, ve, yaw_rad: {row}") from None
    except OSError as exc:
        raise RecordingError(f"{path}: cannot read: {exc.strerror or exc}") from None
    if not setpoints or len(samples) < 2:
        raise RecordingError(f"{path}: expected setpoint rows and position rows")
    sp = np.array(sorted(setpoints))
    pos = np.array(sorted(samples))
    pos = pos[pos[:, 0] >= sp[0, 0]]
    if not np.all(np.isfinite(sp)) or not np.all(np.isfinite(pos)) or len(pos) < 2 or np.any(np.diff(pos[:, 0]) <= 0):
        raise RecordingError(f"{path}: expected finite values and position rows at increasing times after a setpoint")
    yaw = np.array(sorted(yaws)) if yaws else np.zeros((0, 2))
    return Recording(pos[:, 0], pos[:, 1:], sp[:, 0], sp[:, 1:], yaw[:, 0], yaw[:, 1])


def candidates(loops: list[VelocityLoop]) -> VelocityLoop:
    """Several parameter sets as one loop of per-vehicle values: one simulation flies them all."""

    def each(name: str) -> FloatArray:
        return np.array([float(np.asarray(getattr(lp, name))) for lp in loops])

    return dataclasses.replace(
        loops[0],
        accel_max_m_s2=each("accel_max_m_s2"),
        jerk_max_m_s3=each("jerk_max_m_s3"),
        time_constant_s=each("time_constant_s"),
        drag_per_s=each("drag_per_s"),
    )


def simulate(rec: Recording, loop: VelocityLoop, count: int = 1) -> FloatArray:
    """The velocity (``count`` vehicles, one per parameter set in ``loop``) at every sample: (count, samples, 2).
    Each sample interval is flown with the setpoint in force at its start; the vehicles start as the recording
    does, at its first sample's velocity, steady."""
    v0 = rec.vel_ned_m_s[0]
    state = dynamics.state_of(
        np.zeros(count),
        np.zeros(count),
        np.full(count, math.atan2(v0[1], v0[0])),
        np.full(count, math.hypot(v0[0], v0[1])),
        np.full(count, _ALT_M),
    )
    state = dataclasses.replace(state, copter=dynamics.copter_of(state, loop))
    calm = np.zeros(count)
    out = np.empty((count, rec.t_s.size, 2))
    out[:, 0] = v0
    which = np.searchsorted(rec.setpoint_t_s, rec.t_s, side="right") - 1  # the setpoint in force at each sample
    for k in range(rec.t_s.size - 1):
        cmd = rec.setpoint_ned_m_s[which[k]]
        sp = dynamics.velocity_setpoint(np.full(count, cmd[0]), np.full(count, cmd[1]))
        state = dynamics.fly(state, sp, calm, calm, float(rec.t_s[k + 1] - rec.t_s[k]), _LIMITS, loop)
        assert state.copter is not None
        out[:, k + 1] = state.copter.vel_m_s
    return out


def rms_m_s(rec: Recording, vel: FloatArray) -> float:
    """RMS of the velocity error per axis and sample."""
    return float(np.sqrt(np.mean((vel - rec.vel_ned_m_s) ** 2)))


@dataclass(frozen=True)
class Fit:
    loop: VelocityLoop
    rms_m_s: float
    iterations: int


def fit(rec: Recording, start: VelocityLoop = ARDUCOPTER, iterations: int = 40) -> Fit:
    """Levenberg-Marquardt on the log of the fitted parameters (they stay positive), the Jacobian by forward
    differences; each iteration flies the Jacobian's perturbations, then four damping factors, in one
    simulation each."""
    theta = np.log([float(np.asarray(getattr(start, name))) for name in FITTED])
    damping = 1e-2
    step_log = 1e-3

    def loops_at(points: list[FloatArray]) -> VelocityLoop:
        return candidates(
            [dataclasses.replace(start, **dict(zip(FITTED, np.exp(p).tolist(), strict=True))) for p in points]
        )

    def residuals(vel: FloatArray) -> FloatArray:
        return (vel - rec.vel_ned_m_s).reshape(vel.shape[0], -1)

    points = [theta] + [theta + step_log * np.eye(len(FITTED))[i] for i in range(len(FITTED))]
    r_all = residuals(simulate(rec, loops_at(points), len(points)))
    r, cost = r_all[0], float(r_all[0] @ r_all[0])
    done = 0
    for _ in range(iterations):
        done += 1
        jac = ((r_all[1:] - r) / step_log).T
        normal, grad = jac.T @ jac, jac.T @ r
        factors = damping * np.array([0.1, 1.0, 10.0, 100.0])
        trials = [theta - np.linalg.solve(normal + f * np.diag(np.diag(normal)), grad) for f in factors]
        r_trial = residuals(simulate(rec, loops_at(trials), len(trials)))
        costs = np.einsum("ij,ij->i", r_trial, r_trial)
        best = int(np.argmin(costs))
        if not costs[best] < cost:
            damping *= 1000.0
            if damping > 1e6:
                break
            continue
        moved = float(np.max(np.abs(trials[best] - theta)))
        theta, cost, damping = trials[best], float(costs[best]), float(factors[best])
        if moved < 1e-4:
            break
        points = [theta] + [theta + step_log * np.eye(len(FITTED))[i] for i in range(len(FITTED))]
        r_all = residuals(simulate(rec, loops_at(points), len(points)))
        r = r_all[0]
    loop = dataclasses.replace(start, **dict(zip(FITTED, np.exp(theta).tolist(), strict=True)))
    return Fit(loop, math.sqrt(cost / r.size), done)


@dataclass(frozen=True)
class Rise:
    t_s: float  # the setpoint change
    from_m_s: tuple[float, float]  # north, east
    to_m_s: tuple[float, float]
    rise_63_s: float  # after the change, until 63 % of it is flown (nan: not within the step)
    rise_90_s: float


def rise_times(rec: Recording, vel: FloatArray) -> list[Rise]:
    """For every setpoint change, how long ``vel`` (samples, 2) takes to cover 63 % and 90 % of it, measured
    along the change from the velocity at the change, until the next change."""
    out = []
    # Before the first setpoint the vehicle hovers: that setpoint is a change from a zero velocity.
    commands = np.vstack([np.zeros((1, 2)), rec.setpoint_ned_m_s])
    changes = [k for k in range(1, len(commands)) if np.any(commands[k] != commands[k - 1])]
    ends = [*(rec.setpoint_t_s[k - 1] for k in changes[1:]), math.inf]
    for k, end in zip(changes, ends, strict=True):
        t0 = rec.setpoint_t_s[k - 1]
        before, after = commands[k - 1], commands[k]
        delta = after - before
        i0 = int(np.searchsorted(rec.t_s, t0))
        if i0 >= rec.t_s.size:
            continue
        span = (rec.t_s >= t0) & (rec.t_s < end)
        progress = (vel[span] - vel[i0]) @ delta / float(delta @ delta)
        times = rec.t_s[span] - t0

        def first(level: float, progress: FloatArray = progress, times: FloatArray = times) -> float:
            hit = np.flatnonzero(progress >= level)
            return float(times[hit[0]]) if hit.size else math.nan

        out.append(
            Rise(
                float(t0),
                (float(before[0]), float(before[1])),
                (float(after[0]), float(after[1])),
                first(0.63),
                first(0.9),
            )
        )
    return out


def max_yaw_rate_rad_s(rec: Recording) -> float:
    """The largest yaw rate of the recording, over windows of _YAW_WINDOW_S."""
    if rec.yaw_t_s.size < 2:
        return math.nan
    yaw = np.unwrap(rec.yaw_rad)
    later = np.searchsorted(rec.yaw_t_s, rec.yaw_t_s + _YAW_WINDOW_S)
    ok = later < rec.yaw_t_s.size
    i, j = np.flatnonzero(ok), later[ok]
    if i.size == 0:
        return math.nan
    return float(np.max(np.abs(yaw[j] - yaw[i]) / (rec.yaw_t_s[j] - rec.yaw_t_s[i])))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--csv", type=Path, default=EVIDENCE, help=f"the recording (default {EVIDENCE})")
    ap.add_argument("--json", type=Path, default=None, help="also write the figures here")
    args = ap.parse_args(argv)
    try:
        rec = read_recording(args.csv)
    except RecordingError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    result = fit(rec)
    model = simulate(rec, result.loop)[0]
    preset_rms = rms_m_s(rec, simulate(rec, ARDUCOPTER)[0])
    print(f"{rec.t_s.size} samples, {rec.setpoint_t_s.size} setpoints; {result.iterations} iterations")
    for name in FITTED:
        print(f"  {name} = {float(np.asarray(getattr(result.loop, name))):.4g}")
    print(f"RMS velocity error per axis: {result.rms_m_s:.4f} m/s (the shipped preset: {preset_rms:.4f} m/s)")
    print("setpoint change (north, east m/s)         data 63% 90%    model 63% 90%  (s after the setpoint)")
    rises = list(zip(rise_times(rec, rec.vel_ned_m_s), rise_times(rec, model), strict=True))
    for d, m in rises:
        change = f"({d.from_m_s[0]:5.2f},{d.from_m_s[1]:5.2f}) -> ({d.to_m_s[0]:5.2f},{d.to_m_s[1]:5.2f})"
        times = f"{d.rise_63_s:5.2f} {d.rise_90_s:5.2f}    {m.rise_63_s:5.2f} {m.rise_90_s:5.2f}"
        print(f"  t {d.t_s:7.2f}  {change:28s} {times}")
    yaw_rate = max_yaw_rate_rad_s(rec)
    print(f"largest yaw rate ({_YAW_WINDOW_S:g} s windows): {math.degrees(yaw_rate):.1f} deg/s")
    if args.json is not None:
        figures = {
            "csv": str(args.csv),
            "fitted": {name: float(np.asarray(getattr(result.loop, name))) for name in FITTED},
            "rms_m_s": result.rms_m_s,
            "preset_rms_m_s": preset_rms,
            "rise_times_s": [
                {
                    "t_s": d.t_s,
                    "from": d.from_m_s,
                    "to": d.to_m_s,
                    "data": [d.rise_63_s, d.rise_90_s],
                    "model": [m.rise_63_s, m.rise_90_s],
                }
                for d, m in rises
            ],
            "max_yaw_rate_rad_s": yaw_rate,
        }
        args.json.write_text(json.dumps(figures, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

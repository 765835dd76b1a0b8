"""The fault study of issue 10: missions under a table of faults, end to end (`swarm run`), over seeds.

    python tools/faults.py [--json FILE] [--markdown FILE] [--seeds 1-5] [--mission regular,u_valley]
                           [--only NAME ...] [--keep DIR]

Each run is one `swarm run` (runner.run, in a temporary directory). Lockstep rows run once per seed; wall-clock
rows (any --speedup) three times (the first three seeds); the real-time row (--speedup 1) once per mission.
A fault without a command-line flag goes in as a mission override: the mission's YAML, deep-merged with the
row's override, written to the run's directory and flown from there (the controllers load that file). An
override the mission loader does not accept yet is reported as "not available yet: <the loader's error>".

Targets, every run of every row: the run completed, 0 collisions, min separation >= R_p (law.safety_radius)
and coverage >= 0.99 over [coverage_from_x, the smallest final x of the UAVs still under control] (a killed
controller's UAV is not; the ground it swept before counts). A valley that is not a function of x is measured
on the part of its polygon the swarm passed (result.json's ``coverage_passed``, by progress along the
valley). Prints a table per mission (min / median / max over the runs); --json writes the rows, every run
and the aggregate; --markdown the tables. Exit 0 after a full table (a study, not a test), 2 on bad arguments,
130 when interrupted (the runs so far are still written).
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import math
import re
import shutil
import statistics
import sys
import tempfile
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from swarm import cli  # noqa: E402
from swarm.core import frames, metrics  # noqa: E402
from swarm.io import results  # noqa: E402
from swarm.mission import loader as mission  # noqa: E402
from swarm.net import keys  # noqa: E402
from swarm.run import runner  # noqa: E402
from swarm.study.execute import busy_cores  # noqa: E402

DEFAULT_MISSIONS = ("regular", "u_valley")
MIN_COVERAGE = 0.99  # issue 10's coverage target over the window
WALL_CLOCK_RUNS = 3  # wall-clock rows: the first three seeds (the wall clock is not repeatable; three show its spread)
BUSY_PROCESSES = 2  # the machine's two cores, kept busy by a loaded companion computer's other work


@dataclass(frozen=True)
class Row:
    """One fault condition. ``args``: `swarm run` flags; ``override``: deep-merged into the mission;
    ``wind_across_m_s``: a steady wind toward the valley frame's +y, with ``gust_m_s`` gusts (converted to
    the mission's north/east by its site bearing); ``busy_processes``: CPU hogs for the run's duration."""

    name: str
    args: tuple[str, ...] = ()
    override: Mapping[str, Any] = field(default_factory=dict)
    wind_across_m_s: float | None = None
    gust_m_s: float = 0.0
    busy_processes: int = 0


ARDUCOPTER = {"vehicle": {"velocity_loop": "arducopter"}}
GPS_05 = {"faults": {"gps": {"sigma_m": 0.5}}}
WALL_5X = ("--speedup", "5")

ROWS: tuple[Row, ...] = (
    # Issue 10's rows, in its order.
    Row("none"),
    Row("wall clock 5x", WALL_5X),
    Row("wall clock 1x + MAVLink delay 0.1 s", ("--speedup", "1", "--mavlink-delay", "0.1")),
    Row("MAVLink loss 10 %", ("--mavlink-loss", "0.1")),
    Row("MAVLink loss 30 %", ("--mavlink-loss", "0.3")),
    Row(
        "MAVLink delay 0.25 s + 0.05 s jitter, wall clock 5x",
        ("--mavlink-delay", "0.25", "--mavlink-jitter", "0.05", *WALL_5X),
    ),
    Row("peer delay 1 s + 0.25 s jitter", ("--peer-delay", "1", "--peer-jitter", "0.25")),
    Row("peer loss 30 % in 2 s bursts", ("--peer-loss", "0.3", "--peer-burst", "2")),
    Row("wind gusts 0.1 m/s", ("--wind", "0.1")),
    Row("wind gusts 0.3 m/s", ("--wind", "0.3")),
    Row("steady wind 1 m/s across (+y) + gusts 0.2 m/s", wind_across_m_s=1.0, gust_m_s=0.2),
    Row("GPS noise 0.5 m", override=GPS_05),
    Row("velocity loop fitted to ArduPilot", override=ARDUCOPTER),
    Row(
        "velocity loop fitted to ArduPilot, accel limit 1 m/s^2",
        override={"vehicle": {"velocity_loop": {"preset": "arducopter", "accel_max_m_s2": 1.0}}},
    ),
    Row("wall clock 5x, both cores busy", WALL_5X, busy_processes=BUSY_PROCESSES),
    Row(
        "field day",
        (
            *WALL_5X,
            *("--mavlink-loss", "0.1", "--mavlink-delay", "0.1", "--mavlink-jitter", "0.05"),
            *("--peer-loss", "0.3", "--peer-burst", "2", "--peer-delay", "0.25", "--peer-jitter", "0.1"),
            *("--kill-controller", "3@100"),
        ),
        override={**ARDUCOPTER, **GPS_05},
        wind_across_m_s=1.0,
        gust_m_s=0.2,
    ),
    # Beyond the rows: what flying real ArduPilot Copter SITL at real time asks of the controllers.
    Row("wall clock 1x, velocity loop fitted to ArduPilot", ("--speedup", "1"), override=ARDUCOPTER),
    # The earlier table's rows that still say something.
    Row("controller 3 killed at t = 100 s", ("--kill-controller", "3@100")),
    Row("peer loss 10 %", ("--peer-loss", "0.1")),
    Row("peer loss 30 %", ("--peer-loss", "0.3")),
    Row("peer loss 50 %", ("--peer-loss", "0.5")),
    Row("peer duplication 20 % + reordering 20 %", ("--peer-duplicate", "0.2", "--peer-reorder", "0.2")),
    Row("autopilot link of UAV 3 cut for 5 s at t = 100 s", ("--cut-link", "3@100+5")),
)


# -- pure: arguments, rows, overrides ------------------------------------------------------------------------


def parse_seeds(text: str) -> list[int]:
    """ "1-5" or "1,3,7" (or both: "1-3,7") as a list of distinct seeds >= 0, in the order given."""
    seeds: list[int] = []
    for part in (p.strip() for p in text.split(",")):
        m = re.fullmatch(r"(\d+)(?:\s*-\s*(\d+))?", part)
        if m is None:
            raise ValueError(f"expected seeds as 1-5 or 1,3,7, got {text!r}")
        lo, hi = int(m.group(1)), int(m.group(2) if m.group(2) is not None else m.group(1))
        if hi < lo:
            raise ValueError(f"seed range {part!r} runs backwards")
        seeds += [s for s in range(lo, hi + 1) if s not in seeds]
    return seeds


def mission_paths(text: str, missions_dir: Path) -> list[Path]:
    """Comma-separated mission names (missions/NAME.yaml) or paths."""
    out: list[Path] = []
    for part in (p.strip() for p in text.split(",")):
        if not part:
            raise ValueError(f"expected mission names or paths, got {text!r}")
        named = missions_dir / f"{part}.yaml"
        path = named if named.is_file() else Path(part)
        if not path.is_file():
            raise ValueError(f"{part}: neither a mission name in {missions_dir} nor a file")
        out.append(path)
    return out


def select_rows(rows: Sequence[Row], patterns: Sequence[str] | None) -> list[Row]:
    """The rows --only asks for: a pattern equal to a row's name (case-insensitive) selects that row alone
    ("none" is not also "none, ..."); any other pattern selects every row whose name contains it.
    ValueError for a pattern that selects nothing."""
    if not patterns:
        return list(rows)
    names = {r.name.lower() for r in rows}
    chosen: set[str] = set()
    for pattern in patterns:
        p = pattern.lower()
        hits = {p} if p in names else {r.name.lower() for r in rows if p in r.name.lower()}
        if not hits:
            raise ValueError(f"--only {pattern!r}: no such row (rows: {'; '.join(r.name for r in rows)})")
        chosen |= hits
    return [r for r in rows if r.name.lower() in chosen]


def flag_value(args: Sequence[str], flag: str) -> str | None:
    """The value after ``flag`` in a `swarm run` argument list (the last one given), or None."""
    value = None
    for k, a in enumerate(args[:-1]):
        if a == flag:
            value = args[k + 1]
    return value


def repeats(args: Sequence[str]) -> str:
    """How often a row flies: "every seed" in lockstep (repeatable), "three" on the wall clock, "once" at
    real time (1x: a flight takes as long as the mission)."""
    speedup = flag_value(args, "--speedup")
    if speedup is None:
        return "every seed"
    return "once" if float(speedup) == 1.0 else "three"


def seeds_for(args: Sequence[str], seeds: Sequence[int]) -> list[int]:
    kind = repeats(args)
    if kind == "every seed":
        return list(seeds)
    return list(seeds[:WALL_CLOCK_RUNS]) if kind == "three" else list(seeds[:1])


def killed_uavs(args: Sequence[str]) -> tuple[int, ...]:
    """The UAVs whose controller the row kills (no longer under control)."""
    kill = flag_value(args, "--kill-controller")
    parsed = cli._kill(kill)
    return () if parsed is None else (parsed[0],)


def deep_merge(base: Mapping[str, Any], override: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` with ``override`` merged in: mappings merge key by key, at any depth; anything else in the
    override (a value, a list, a mapping over a non-mapping) replaces what was there. Neither input changes."""
    out: dict[str, Any] = copy.deepcopy(dict(base))
    for key, value in override.items():
        old = out.get(key)
        if isinstance(value, Mapping) and isinstance(old, Mapping):
            out[key] = deep_merge(old, value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def wind_across_ned(site: frames.Site, speed_m_s: float) -> tuple[float, float]:
    """(north, east) components, m/s, of a wind of ``speed_m_s`` toward the valley frame's +y (across the
    valley, toward the upper border) at this site: faults.wind takes north/east."""
    north, east = frames.valley_to_ned(site, 0.0, speed_m_s)  # linear in (x, y): a vector maps as a point
    return float(north), float(east)


def row_override(row: Row, site: frames.Site, seed: int) -> dict[str, Any]:
    """What the row merges into the mission ({} when nothing: the mission file is flown as it is). The
    seed goes into faults.seed too, so that whatever the mission seeds (GPS noise) follows the run's seed."""
    if not row.override and row.wind_across_m_s is None:
        return {}
    extra: dict[str, Any] = {"faults": {"seed": seed}}
    if row.wind_across_m_s is not None:
        north, east = wind_across_ned(site, row.wind_across_m_s)
        extra["faults"]["wind"] = {"sigma_m_s": row.gust_m_s, "mean_north_m_s": north, "mean_east_m_s": east}
    return deep_merge(row.override, extra)


def absolute_secrets(data: dict[str, Any], mission_file: Path) -> dict[str, Any]:
    """A copy whose ``secrets:`` path (relative to the mission file) still points at the same file when the
    mission is written elsewhere."""
    if isinstance(data.get("secrets"), str):
        return {**data, "secrets": str((mission_file.parent / data["secrets"]).resolve())}
    return data


# -- pure: figures of a run, targets, aggregation, tables ----------------------------------------------------


def _total(value: object) -> float | None:
    """A per-UAV figure summed (a number, a list or a {uav: number} mapping), None if absent."""
    if isinstance(value, bool) or value is None:
        return None
    if isinstance(value, int | float):
        return float(value)
    items = value.values() if isinstance(value, Mapping) else value if isinstance(value, list) else []
    nums = [float(v) for v in items if isinstance(v, int | float) and not isinstance(v, bool)]
    return sum(nums) if nums else None


def _largest(value: object) -> float | None:
    if isinstance(value, bool) or value is None:
        return None
    if isinstance(value, int | float):
        return float(value)
    items = value.values() if isinstance(value, Mapping) else value if isinstance(value, list) else []
    nums = [float(v) for v in items if isinstance(v, int | float) and not isinstance(v, bool)]
    return max(nums) if nums else None


def safety_figures(res: Mapping[str, Any]) -> dict[str, float | None]:
    """The safety filter's figures in a result.json, as ``safety: {interventions, max_correction_m_s, ...}`` or
    dotted top-level keys, per UAV or in total; None while the filter does not report them."""
    nested = res.get("safety")
    sec: Mapping[str, Any] = nested if isinstance(nested, Mapping) else {}
    interventions = sec.get("interventions", res.get("safety.interventions"))
    correction = sec.get("max_correction_m_s", res.get("safety.max_correction_m_s"))
    return {
        "safety_interventions": _total(interventions),
        "safety_max_correction_m_s": _largest(correction),
        # the filter found no command within the limits, or slowed a UAV below v_min (issue 10: reported)
        "safety_infeasible": _total(sec.get("infeasible", res.get("safety.infeasible"))),
        "safety_below_min_speed": _total(sec.get("below_min_speed", res.get("safety.below_min_speed"))),
    }


def shortfalls(run: Mapping[str, Any], safety_radius_m: float, min_coverage: float = MIN_COVERAGE) -> list[str]:
    """Why a run misses issue 10's targets ([] when it meets them all)."""
    if run.get("status", "ran") != "ran":
        return [str(run["status"])]
    out: list[str] = []
    if run.get("ended") != "completed":
        out.append(f"ended {run.get('ended')}")
    collisions = run.get("collisions")
    if collisions is None or collisions > 0:
        out.append(f"{collisions} collisions")
    sep = run.get("min_separation")
    if sep is None or not sep >= safety_radius_m:
        out.append("no min separation" if sep is None else f"min separation {sep:.3f} < {safety_radius_m:g}")
    cov = run.get("window_coverage")
    if cov is None or not cov >= min_coverage:
        out.append("no coverage" if cov is None else f"coverage {100 * cov:.2f} %")
    return out


def spread(values: Iterable[float | None]) -> tuple[float, float, float] | None:
    """(min, median, max) of the known values, None if there are none."""
    known = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    if not known:
        return None
    return min(known), float(statistics.median(known)), max(known)


def aggregate(runs: Sequence[Mapping[str, Any]], row: str, mission_name: str, safety_radius_m: float) -> dict[str, Any]:
    """One row of one mission over its runs: min/median/max of the figures and whether every run met the
    targets (and which did not, why)."""
    mine = [r for r in runs if r["row"] == row and r["mission"] == mission_name]
    unavailable = [r["status"] for r in mine if str(r.get("status", "")).startswith("not available yet")]
    failed = [(r["seed"], shortfalls(r, safety_radius_m)) for r in mine]
    failed = [(seed, why) for seed, why in failed if why]
    if not mine:
        target = "not run"
    elif unavailable:
        target = str(unavailable[0])
    elif failed:
        target = "no (" + "; ".join(f"seed {seed}: {', '.join(why)}" for seed, why in failed) + ")"
    else:
        target = "yes"
    flown = [r for r in mine if r.get("status", "ran") == "ran"]
    return {
        "mission": mission_name,
        "row": row,
        "runs": len(flown),
        "seeds": [r["seed"] for r in mine],
        "collisions": spread(r.get("collisions") for r in flown),
        "min_separation": spread(r.get("min_separation") for r in flown),
        "coverage": spread(r.get("window_coverage") for r in flown),
        "wall_time_s": spread(r.get("wall_time_s") for r in flown),
        "safety_interventions": spread(r.get("safety_interventions") for r in flown),
        "safety_max_correction_m_s": spread(r.get("safety_max_correction_m_s") for r in flown),
        "safety_infeasible": spread(r.get("safety_infeasible") for r in flown),
        "safety_below_min_speed": spread(r.get("safety_below_min_speed") for r in flown),
        "target_met": bool(mine) and not unavailable and not failed,
        "target": target,
        "failed_seeds": [seed for seed, _ in failed],
    }


def _fmt(s: Sequence[float] | None, digits: int, scale: float = 1.0) -> str:
    if s is None:
        return "-"
    return " / ".join(f"{scale * v:.{digits}f}" for v in s)


TABLE_HEAD = ("row", "runs", "collisions min/med/max", "min separation min/med/max (m)", "coverage min/med/max (%)")


def table_cells(agg: Mapping[str, Any]) -> list[str]:
    return [
        str(agg["row"]),
        str(agg["runs"]),
        _fmt(agg["collisions"], 0),
        _fmt(agg["min_separation"], 3),
        _fmt(agg["coverage"], 2, 100.0),
        str(agg["target"]),
    ]


def text_table(mission_name: str, safety_radius_m: float, aggs: Sequence[Mapping[str, Any]]) -> str:
    head = [*TABLE_HEAD, "target met"]
    rows = [head] + [table_cells(a) for a in aggs]
    widths = [max(len(r[c]) for r in rows) for c in range(len(head) - 1)]
    title = (
        f"{mission_name}: targets every run: completed, 0 collisions, min separation >= R_p = {safety_radius_m:g} m,"
    )
    title += f" coverage >= {100 * MIN_COVERAGE:g} %"
    lines = [title]
    for r in rows:
        cells = [c.ljust(w) if k == 0 else c.rjust(w) for k, (c, w) in enumerate(zip(r, widths, strict=False))]
        lines.append("  ".join([*cells, r[-1]]))
    return "\n".join(lines)


def markdown_table(mission_name: str, safety_radius_m: float, aggs: Sequence[Mapping[str, Any]]) -> str:
    def esc(text: str) -> str:
        return text.replace("|", "\\|")

    lines = [
        f"### {mission_name}",
        "",
        f"Targets, every run: completed, 0 collisions, min separation >= R_p = {safety_radius_m:g} m, coverage >="
        f" {100 * MIN_COVERAGE:g} % over [coverage_from_x, the smallest final x of the UAVs still under control].",
        "",
        "| " + " | ".join([*TABLE_HEAD, "target met"]) + " |",
        "|---|" + "---:|" * (len(TABLE_HEAD) - 1) + "---|",
    ]
    lines += ["| " + " | ".join(esc(c) for c in table_cells(a)) + " |" for a in aggs]
    return "\n".join(lines) + "\n"


def run_line(run: Mapping[str, Any], safety_radius_m: float) -> str:
    """One progress line per run."""
    head = f"{run['mission']:10} {run['row'][:52]:52} seed {run['seed']:<3}"
    if run.get("status", "ran") != "ran":
        return f"{head} {run['status']}"
    sep = run.get("min_separation")
    cov = run.get("window_coverage")
    why = shortfalls(run, safety_radius_m)
    whole = run.get("coverage")
    # A polygon valley's window is what the swarm passed: the whole polygon's figure beside it when they differ.
    aside = f" (whole {100 * whole:.2f} %)" if isinstance(whole, float) and cov is not None and whole != cov else ""
    return (
        f"{head} collisions {run.get('collisions')!s:>3}  min sep {'-' if sep is None else f'{sep:.3f}':>6}"
        f"  coverage {'-' if cov is None else f'{100 * cov:.2f}':>6} %{aside}"
        f"  wall {run.get('wall_time_s', 0.0):6.1f} s"
        f"  {'ok' if not why else 'MISSED: ' + ', '.join(why)}"
    )


def slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")


# -- I/O: one run -----------------------------------------------------------------------------------------------


def timeout_s(m: mission.Mission, args: Sequence[str]) -> float:
    """A bound on one run's wall time: the flight at its speed-up, twice over, plus the bring-up."""
    speedup = flag_value(args, "--speedup")
    if speedup is None:  # lockstep runs as fast as the machine; a loaded one is several times slower
        return 600.0 + 2.0 * m.duration_s
    return 180.0 + 2.0 * m.duration_s / float(speedup)


def prepare(row: Row, base_path: Path, seed: int, run_dir: Path) -> tuple[mission.Mission, Path]:
    """The mission this run flies and its file (the row's override merged and written to the run's
    directory). MissionError when the loader refuses the merged mission."""
    base = mission.load(base_path)
    override = row_override(row, base.site, seed)
    if not override:
        return base, base_path
    raw = yaml.safe_load(base_path.read_text(encoding="utf-8"))
    text = yaml.safe_dump(absolute_secrets(deep_merge(raw, override), base_path), sort_keys=False)
    mission.loads(text, f"{base_path.name} + the row's override")  # its error names the mission, not a temp file
    path = run_dir / "mission.yaml"
    path.write_text(text, encoding="utf-8")
    return mission.load(path), path


def window_coverage(m: mission.Mission, run_out: Path, res: Mapping[str, Any], dead: Sequence[int]) -> tuple[Any, Any]:
    """Coverage over [coverage_from_x, the smallest final x of the UAVs still under control] (a polygon valley:
    over what the swarm passed, up to the progress of the UAV under control that got least far), from the
    run's trajectory when a UAV is out of control (else result.json's, which is that window)."""
    polygon = res.get("coverage_of") == metrics.CoverageKind.POLYGON.value
    if polygon and "coverage_passed" in res:
        cov, window = res.get("coverage_passed"), res.get("coverage_progress_m")
    else:
        cov, window = res.get("coverage"), res.get("coverage_x")
    traj_file = run_out / "trajectory.csv"
    if not dead or m.coverage_to_x_m is not None or not traj_file.is_file():
        return cov, window
    traj = results.read_trajectory_csv(traj_file)
    alive = [i for i in range(traj.n) if i + 1 not in dead]
    if not alive:
        return cov, window
    if polygon:
        passed = metrics.mission_coverage(traj, m.task, window_uavs=alive).window
        return (cov, window) if passed is None else (passed.fraction, [passed.limit_m, passed.full_m])
    hi = float(min(traj.x_m[-1, i] for i in alive))
    # The mission's own coverage function, with the window's end fixed (all UAVs' swept ground counts).
    got = metrics.mission_coverage(traj, dataclasses.replace(m.task, coverage_to_x_m=hi))
    return got.fraction, [got.x_from_m, got.x_to_m]


def fly(row: Row, base_path: Path, seed: int, work: Path, keep: Path | None, trace: bool = False) -> dict[str, Any]:
    """One `swarm run` of a row at a seed; its record."""
    base_name = mission.load(base_path).name
    record: dict[str, Any] = {"mission": base_name, "row": row.name, "seed": seed, "status": "ran"}
    run_dir = work / f"{slug(base_name)}-{slug(row.name)}-seed{seed}"
    run_dir.mkdir(parents=True)
    try:
        try:
            m, path = prepare(row, base_path, seed, run_dir)
        except mission.MissionError as exc:
            record["status"] = f"not available yet: {exc}"
            return record
        out = run_dir / "out"
        argv = ["run", str(path), "--out", str(out), "--no-figure", "--no-recording", "--fault-seed", str(seed)]
        args = cli.build_parser().parse_args([*argv, *row.args])
        try:
            mav_faults, mav_uavs = cli.mavlink_faults(args, m)
            options = runner.RunOptions(
                lockstep=args.speedup is None,
                speedup=args.speedup or 1.0,
                min_coverage=0.0,
                figure=False,
                recording=False,
                timeout_s=timeout_s(m, row.args),
                controller_args=(*cli._fault_argv(args), *cli._key_argv(args, m)),
                stub_args=tuple(cli._stub_argv(args)),
                kill=cli._kill(args.kill_controller),
                link_cut=cli._cut(args.cut_link),
                mavlink_faults=mav_faults,
                mavlink_fault_uavs=mav_uavs,
                fault_seed=seed,
                signing_key=keys.resolve(args.signing_key_file, args.peer_key_file, m.secrets_file).signing_key,
                trace=trace,
            )
        except (ValueError, keys.KeyFileError) as exc:  # MissionError is a ValueError
            record["status"] = f"error: {exc}"
            return record
        with busy_cores(row.busy_processes, options.timeout_s or 600.0), open("/dev/null", "w") as quiet:
            res, _ = runner.run(m, path, out, options, progress_out=quiet)
        dead = killed_uavs(row.args)
        cov, window = window_coverage(m, out, res, dead)
        record.update(
            {
                "ended": res.get("ended"),
                "collisions": res.get("collisions"),
                "min_separation": res.get("min_separation"),
                "coverage": res.get("coverage"),
                "coverage_x": res.get("coverage_x"),
                "window_coverage": cov,
                "window_x": window,
                "final_x": res.get("final_x"),
                "wall_time_s": res.get("wall_time_s"),
                **safety_figures(res),
            }
        )
        if row.busy_processes:
            record["busy_processes"] = row.busy_processes
        relays = [e["counts"] for e in res.get("injected", []) if e.get("event") == "relay"]
        if relays and mav_faults is not None:  # what the MAVLink relays did, summed over the UAVs
            keys_ = ("dropped_down", "dropped_up", "answered_last")
            record["relays"] = {k: sum(c.get(k, 0) for c in relays) for k in keys_}
        if dead:
            episodes = res.get("collision_episodes", [])
            record["collisions_with_stopped"] = sum(
                1 for e in episodes if e["kind"] == "pair" and any(u in e["uavs"] for u in dead)
            )
        return record
    finally:
        if keep is not None and record["status"] == "ran" and shortfalls(record, _safety_radius(base_path)):
            dest = keep / run_dir.name
            shutil.rmtree(dest, ignore_errors=True)
            shutil.copytree(run_dir, dest)
            record["kept"] = str(dest)
        shutil.rmtree(run_dir, ignore_errors=True)


def _safety_radius(path: Path) -> float:
    return mission.load(path).safety_radius_m


# -- main -----------------------------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", type=Path, help="write the rows, every run and the aggregate here")
    ap.add_argument("--markdown", type=Path, help="write the tables here, as markdown (for the docs)")
    ap.add_argument("--seeds", default="1", help="fault seeds: 1-5 or 1,3,7 (default 1)")
    ap.add_argument("--seed", type=int, help=argparse.SUPPRESS)  # the earlier tool's flag: one seed
    ap.add_argument(
        "--mission",
        default=",".join(DEFAULT_MISSIONS),
        help=f"missions, names in missions/ or paths, comma-separated (default {','.join(DEFAULT_MISSIONS)})",
    )
    ap.add_argument("--only", nargs="*", help="only these rows (a row's exact name, or part of names)")
    ap.add_argument("--keep", type=Path, help="keep the run directories of runs that miss a target here")
    ap.add_argument("--trace", action="store_true", help="controllers trace every step (swarm run --trace), for --keep")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    try:
        seeds = [args.seed] if args.seed is not None else parse_seeds(args.seeds)
        paths = mission_paths(args.mission, ROOT / "missions")
        rows = select_rows(ROWS, args.only)
        missions = [mission.load(p) for p in paths]
        for r in rows:  # a row whose flags `swarm run` refuses is a bug here: say so before hours of flying
            cli.build_parser().parse_args(["run", "x.yaml", *r.args])
            killed_uavs(r.args)
    except (ValueError, SystemExit) as exc:  # MissionError is a ValueError; argparse exits
        print(f"error: {exc}", file=sys.stderr)
        return cli.EXIT_BAD_INPUT
    if args.keep is not None:
        args.keep.mkdir(parents=True, exist_ok=True)
    runs: list[dict[str, Any]] = []
    interrupted = False
    with tempfile.TemporaryDirectory(prefix="faults-") as tmp:
        try:
            for path, m in zip(paths, missions, strict=True):
                for r in rows:
                    for seed in seeds_for(r.args, seeds):
                        run = fly(r, path, seed, Path(tmp), args.keep, args.trace)
                        runs.append(run)
                        print(run_line(run, m.safety_radius_m), flush=True)
                        if run.get("ended") == "interrupted":
                            raise KeyboardInterrupt
        except KeyboardInterrupt:
            interrupted = True
    aggs = [aggregate(runs, r.name, m.name, m.safety_radius_m) for m in missions for r in rows]
    print()
    for m in missions:
        print(text_table(m.name, m.safety_radius_m, [a for a in aggs if a["mission"] == m.name]))
        print()
    if args.json:
        study = {
            "missions": [str(p) for p in paths],
            "seeds": seeds,
            "targets": {"collisions": 0, "min_separation": "R_p", "coverage": MIN_COVERAGE},
            "complete": not interrupted,
        }
        rows_out = [
            {
                "name": r.name,
                "args": list(r.args),
                "override": dict(r.override),
                "wind_across_m_s": r.wind_across_m_s,
                "gust_m_s": r.gust_m_s if r.wind_across_m_s is not None else None,
                "busy_processes": r.busy_processes,
                "repeats": repeats(r.args),
            }
            for r in rows
        ]
        doc = {"study": study, "rows": rows_out, "runs": runs, "aggregate": aggs}
        args.json.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    if args.markdown:
        text = "\n".join(
            markdown_table(m.name, m.safety_radius_m, [a for a in aggs if a["mission"] == m.name]) for m in missions
        )
        args.markdown.write_text(text, encoding="utf-8")
    return 130 if interrupted else cli.EXIT_OK


if __name__ == "__main__":
    sys.exit(main())

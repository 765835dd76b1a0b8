"""Study files: versioned YAML -> a validated, frozen :class:`Study`.

A study file is read as a mission file is (swarm.mission.loader's reader: every error a one-line
:class:`StudyError` naming the file and the key; unknown keys refused). Every cell's mission is checked by the
mission loader before anything flies, so that a bad override stops the study at once, named by the study's key.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import Any

from swarm.io import readfile
from swarm.mission import loader as mission
from swarm.study import expand
from swarm.study.expand import Case, Design, Distribution, Overrides

STUDY_TYPE = "valley-sweep-study"
SUPPORTED_VERSIONS = (1,)
MAX_FILE_BYTES = 8 * 1024 * 1024
MAX_RUNS = 1_000_000  # a study that asks for more is a typo (a count of 1e9)
MAX_BUSY_CORES = 256
DISTRIBUTIONS = ("uniform", "log_uniform", "normal", "integers", "choice")
# The scalar figures of result.json a study may summarise and plot (README's result.json table).
FIGURES = (
    "min_separation",
    "min_pair_distance",
    "min_border_distance",
    "collisions",
    "coverage",
    "uncovered_area_m2",
    "coverage_of_polygon",
    "overlap_ratio",
    "lemma5_fraction",
    "deployment_x",
    "deployment_step",
    "law_start_step",
    "collisions_after_law_start",
    "coverage_after_deployment",
    "overlap_after_deployment",
    "main_heading_changes",
    "guard_corrections",
    "steps",
    "duration_s",
    "wall_time_s",
)
DEFAULT_FIGURES = ("min_separation", "collisions", "coverage", "overlap_ratio")


class StudyError(mission.MissionError):
    """A study file that cannot be run as written (a MissionError: the command line reports both alike)."""


class Engine(StrEnum):
    """``sim``: the in-process engine (swarm sim); ``run``: each run a `swarm run` flight over MAVLink."""

    SIM = "sim"
    RUN = "run"


@dataclass(frozen=True)
class RunOptions:
    """The ``run.*`` keys of a study: what `swarm run` takes as command-line flags (``engine: run`` only).
    ``speedup`` None flies in lockstep; a number flies on the wall clock, so such runs fly one at a time."""

    speedup: float | None = None
    kill_controller: tuple[int, float] | None = None  # (UAV, law time s): its controller SIGKILLed
    cut_link: tuple[int, float, float] | None = None  # (UAV, law time s, length s): its MAVLink link cut
    busy_cores: int = 0  # processes spinning a core each while the run flies
    timeout_s: float | None = None  # give up on a run after this long on the wall clock

    @property
    def wall_clock(self) -> bool:
        return self.speedup is not None


RUN_KEYS = ("speedup", "kill_controller", "cut_link", "busy_cores", "timeout_s")


@dataclass(frozen=True)
class Study:
    path: str
    name: str
    description: str
    mission_path: Path
    mission_text: str  # the base mission as read: the study's fingerprint includes it
    base: Mapping[str, Any]  # its YAML tree
    engine: Engine
    seeds: tuple[int, ...]
    seed: int  # the study's own seed: its random samples are drawn from it
    jitter_m: float
    jitter_rad: float
    design: Design
    figures: tuple[str, ...]
    cells: tuple[expand.Cell, ...] = field(default=())

    @property
    def runs(self) -> list[expand.RunSpec]:
        return expand.runs(self.cells, self.seeds)


def run_options(study_file: str, where: str, values: Mapping[str, Any]) -> RunOptions:
    """The run options of a cell (its ``run.*`` overrides); StudyError naming ``where`` for a bad one."""
    opts: dict[str, Any] = {}
    for key, value in values.items():
        if key not in RUN_KEYS:
            known = ", ".join(f"run.{k}" for k in RUN_KEYS)
            raise StudyError(f"{study_file}: {where}: run.{key}: unknown run option (known: {known})")
        opts[key] = _run_option(study_file, f"{where}: run.{key}", key, value)
    return RunOptions(**opts)


def _run_option(file: str, where: str, key: str, value: object) -> Any:
    def bad(expected: str) -> StudyError:
        return StudyError(f"{file}: {where}: expected {expected}, got {mission.kind_of(value)}")

    if key == "speedup":
        if value is None or value == "lockstep":
            return None
        if not mission.finite_number(value) or value <= 0:
            raise bad("a speed-up > 0 (times real time) or lockstep")
        return float(value)
    if key == "busy_cores":
        if not mission.finite_number(value) or value != int(value) or not 0 <= value <= MAX_BUSY_CORES:
            raise bad(f"a whole number of processes from 0 to {MAX_BUSY_CORES}")
        return int(value)
    if key == "timeout_s":
        if value is None:
            return None
        if not mission.finite_number(value) or value <= 0:
            raise bad("seconds > 0")
        return float(value)
    if value is None:
        return None
    text = str(value) if isinstance(value, str) else ""
    if key == "kill_controller":
        m = re.fullmatch(r"\s*(\d+)\s*@\s*([0-9.eE+-]+)\s*", text)
        if m is None or int(m[1]) < 1 or not _float_ok(m[2], lambda t: t >= 0):
            raise bad("I@T (UAV number @ seconds into the law)")
        return int(m[1]), float(m[2])
    m = re.fullmatch(r"\s*(\d+)\s*@\s*([0-9.eE]+)\s*\+\s*([0-9.eE]+)\s*", text)
    if m is None or int(m[1]) < 1 or not _float_ok(m[2], lambda t: t >= 0) or not _float_ok(m[3], lambda d: d > 0):
        raise bad("I@T+D (UAV @ seconds into the law + seconds cut)")
    return int(m[1]), float(m[2]), float(m[3])


def _float_ok(text: str, ok: Any) -> bool:
    try:
        value = float(text)
    except ValueError:
        return False
    return math.isfinite(value) and bool(ok(value))


def _seeds(top: mission.Reader) -> tuple[int, ...]:
    value = top.raw("seeds", [0])
    expected = "a list of distinct whole numbers >= 0, or {from: S, count: N}"
    if isinstance(value, dict):
        s = top.section("seeds")
        first = s.number("from", check=lambda v: v == int(v) and v >= 0, expected="a whole number >= 0")
        count = s.number(
            "count", check=lambda v: v == int(v) and 1 <= v <= MAX_RUNS, expected=f"a whole number from 1 to {MAX_RUNS}"
        )
        s.done()
        return tuple(range(int(first), int(first) + int(count)))
    ok = (
        isinstance(value, list)
        and bool(value)
        and all(mission.finite_number(v) and v == int(v) and v >= 0 for v in value)
        and len({int(v) for v in value}) == len(value)
    )
    if not ok or not isinstance(value, list) or len(value) > MAX_RUNS:
        raise top.error("seeds", expected, value)
    return tuple(int(v) for v in value)


def _dotted(reader: mission.Reader, key: str) -> None:
    if not isinstance(key, str) or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z0-9_]+)*", key):
        raise reader.error(reader.sub(str(key)), "a dotted path of mission keys (law.repulsion_radius) or run.OPTION")
    if key == expand.SEED_PATH:
        raise reader.error(reader.sub(key), "no faults.seed: each run's seed is set by the study's seeds:")


def _overrides(reader: mission.Reader) -> Overrides:
    """A mapping of dotted paths to values (``set:``, a case's ``set:``)."""
    out = []
    for key, value in reader.data.items():
        _dotted(reader, str(key))
        reader.raw(str(key))
        out.append((str(key), value))
    reader.done()
    return tuple(out)


def _grid(top: mission.Reader) -> tuple[tuple[str, tuple[Any, ...]], ...]:
    g = top.section("grid")
    out = []
    for key in list(g.data):
        _dotted(g, str(key))
        raw = g.raw(str(key))
        if not isinstance(raw, list) or not raw:
            raise g.error(g.sub(str(key)), "a list of the values to fly", raw)
        out.append((str(key), tuple(raw)))
    g.done()
    if not out:
        raise top.error("grid", "at least one dotted path with its values")
    return tuple(out)


def _distribution(r: mission.Reader, key: str) -> Distribution:
    d = r.section(key)
    path = r.sub(key)
    if len(d.data) != 1:
        raise r.error(path, "one distribution: " + ", ".join(f"{{{k}: ...}}" for k in DISTRIBUTIONS), d.data)
    kind = str(next(iter(d.data)))
    if kind not in DISTRIBUTIONS:
        raise d.error(d.sub(kind), "one of " + ", ".join(DISTRIBUTIONS))
    args = d.raw(kind)
    where = d.sub(kind)
    if kind == "choice":
        if not isinstance(args, list) or not args:
            raise d.error(where, "a list of the values to choose from", args)
        return Distribution(kind, tuple(args))
    numbers = args if isinstance(args, list) and len(args) == 2 and all(map(mission.finite_number, args)) else None
    if numbers is None:
        raise d.error(where, "[a, b], two numbers", args)
    a, b = (float(v) for v in numbers)
    if kind in ("uniform", "integers") and not a <= b:
        raise d.error(where, "[lo, hi] with lo <= hi", args)
    if kind == "integers" and (a != int(a) or b != int(b)):
        raise d.error(where, "[lo, hi], whole numbers", args)
    if kind == "log_uniform" and not 0 < a <= b:
        raise d.error(where, "[lo, hi] with 0 < lo <= hi", args)
    if kind == "normal" and not b >= 0:
        raise d.error(where, "[mean, sd] with sd >= 0", args)
    return Distribution(kind, (int(a), int(b)) if kind == "integers" else (a, b))


def _random(top: mission.Reader) -> tuple[int, tuple[tuple[str, Distribution], ...]]:
    r = top.section("random")
    samples = r.number(
        "samples", check=lambda v: v == int(v) and 1 <= v <= MAX_RUNS, expected=f"a whole number from 1 to {MAX_RUNS}"
    )
    keys = []
    for key in list(r.data):
        if key == "samples":
            continue
        _dotted(r, str(key))
        keys.append((str(key), _distribution(r, str(key))))
    r.done()
    if not keys:
        raise top.error("random", "samples and at least one dotted path with its distribution")
    return int(samples), tuple(keys)


def _cases(top: mission.Reader) -> tuple[Case, ...]:
    value = top.raw("cases")
    if not isinstance(value, list) or not value:
        raise top.error("cases", "a list of {name: ..., set: {dotted.path: value, ...}}", value)
    out: list[Case] = []
    for k, item in enumerate(value):
        c = mission.Reader(top.file, f"cases[{k}]", item)
        name = c.string("name")
        if not name.strip() or name in {o.name for o in out}:
            raise c.error(c.sub("name"), "a name of its own (not empty, not another case's)", name)
        overrides = _overrides(c.section("set", {}))
        c.done()
        out.append(Case(name, overrides))
    return tuple(out)


def _figures(top: mission.Reader) -> tuple[str, ...]:
    value = top.raw("figures", list(DEFAULT_FIGURES))
    if not isinstance(value, list) or not value:
        raise top.error("figures", "a list of result.json figures (" + ", ".join(FIGURES) + ")", value)
    for k, f in enumerate(value):
        if f not in FIGURES:
            raise top.error(f"figures[{k}]", "one of " + ", ".join(FIGURES), f)
    return tuple(dict.fromkeys(str(f) for f in value))


def read(path: str | Path) -> str:
    try:
        return readfile.read_text(path, MAX_FILE_BYTES)
    except readfile.ReadError as exc:
        raise StudyError(str(exc)) from None


def load(path: str | Path) -> Study:
    """Read and validate a study file and the mission it names (relative to the study file)."""
    return loads(read(path), str(path))


def loads(text: str, file: str = "<study>") -> Study:
    """Validate a study given as YAML text; ``file`` names it in errors and places its mission."""
    try:
        data = mission.parse_yaml(text, file)
    except mission.MissionError as exc:
        raise StudyError(str(exc)) from None
    top = mission.Reader(file, "", data)
    try:
        return _study(top, file)
    except StudyError:
        raise
    except mission.MissionError as exc:  # the shared reader's
        raise StudyError(str(exc)) from None


def _study(top: mission.Reader, file: str) -> Study:
    kind = top.raw("type")
    if kind != STUDY_TYPE:
        raise top.error("type", repr(STUDY_TYPE), kind)
    version = top.raw("version")
    if isinstance(version, bool) or version not in SUPPORTED_VERSIONS:
        raise top.error("version", " or ".join(str(v) for v in SUPPORTED_VERSIONS), version)
    name = top.string("name")
    description = top.string("description", "")
    rel = top.string("mission")
    mission_path = Path(file).parent / rel
    try:
        mission_text = mission.read(mission_path)
        base = mission.parse_yaml(mission_text, str(mission_path))
        mission.from_dict(base, str(mission_path))
    except mission.MissionError as exc:
        raise StudyError(f"{file}: mission: {exc}") from None
    assert isinstance(base, dict)
    engine = top.choice("engine", Engine, Engine.SIM)
    seeds = _seeds(top)
    seed = top.number("seed", 0, check=lambda v: v == int(v) and v >= 0, expected="a whole number >= 0")
    jitter_m = top.number("jitter_m", 0.0, check=lambda v: v >= 0, expected="metres >= 0")
    jitter_rad = top.number("jitter_rad", 0.0, check=lambda v: 0 <= v <= math.pi, expected="an angle in [0, pi]")
    fixed = _overrides(top.section("set")) if top.raw("set", None) is not None else ()
    grid = _grid(top) if top.raw("grid", None) is not None else ()
    samples, rand = _random(top) if top.raw("random", None) is not None else (0, ())
    if grid and rand:
        raise top.error("random", "a grid or random samples, not both (cases combine with either)")
    cases = _cases(top) if top.raw("cases", None) is not None else ()
    figures = _figures(top)
    top.done()
    design = Design(fixed=fixed, cases=cases, grid=grid, random=rand, samples=samples)
    all_cells = tuple(expand.cells(design, int(seed)))
    if len(all_cells) * len(seeds) > MAX_RUNS:
        raise StudyError(f"{file}: seeds: {len(all_cells)} cells x {len(seeds)} seeds is over {MAX_RUNS:,} runs")
    study = Study(
        path=file,
        name=name,
        description=description,
        mission_path=mission_path,
        mission_text=mission_text,
        base=base,
        engine=engine,
        seeds=seeds,
        seed=int(seed),
        jitter_m=jitter_m,
        jitter_rad=jitter_rad,
        design=design,
        figures=figures,
        cells=all_cells,
    )
    _check(study)
    return study


def _check(study: Study) -> None:
    """Every value alone first, so that an error names the study key that set it; then every cell whole (values
    that are fine alone may not be together: r_m below R_s)."""
    file, d = study.path, study.design
    for k, (path, _) in enumerate(d.fixed):  # in the order written: a border may use a parameter set before it
        _try(study, f"set.{path}", d.fixed[: k + 1])
    for path, values in d.grid:
        for k, value in enumerate(values):
            _try(study, f"grid.{path}[{k}]", (*d.fixed, (path, value)))
    for k, case in enumerate(d.cases):
        _try(study, f"cases[{k}] ({case.name})", (*d.fixed, *case.overrides))
    for cell in study.cells:
        shown = ", ".join(f"{k}={v!r}" for k, v in cell.values) or "no varied values"
        _try(study, f"{cell.id} ({shown})", cell.overrides, whole=True)
    if study.engine is Engine.SIM:
        for cell in study.cells:
            if cell.run_overrides:
                key = next(iter(cell.run_overrides))
                raise StudyError(f"{file}: run.{key}: run options need engine: run (the in-process engine has none)")


def _try(study: Study, where: str, overrides: Overrides, whole: bool = False) -> None:
    """The mission with these overrides must load; a whole cell must also be one its engine can fly."""
    mission_over = tuple((k, v) for k, v in overrides if not k.startswith(expand.RUN_PREFIX))
    run_over = {k[len(expand.RUN_PREFIX) :]: v for k, v in overrides if k.startswith(expand.RUN_PREFIX)}
    opts = run_options(study.path, where, run_over)
    try:
        data = expand.with_overrides(study.base, mission_over)
        data = expand.set_path(data, expand.SEED_PATH, study.seeds[0])
        m = mission.from_dict(data, str(study.mission_path))
    except expand.OverrideError as exc:
        raise StudyError(f"{study.path}: {where}: {exc}") from None
    except mission.MissionError as exc:
        raise StudyError(f"{study.path}: {where}: the mission refuses it: {exc}") from None
    if not whole or study.engine is not Engine.RUN:
        return
    if m.vehicles:
        raise StudyError(f"{study.path}: {where}: a study flies the stub, not the vehicles: of its mission")
    if m.mavlink_faults is not None and m.mavlink_faults.delays and not opts.wall_clock:
        raise StudyError(
            f"{study.path}: {where}: MAVLink delay, jitter and reordering need the wall clock (run.speedup):"
            " in lockstep the autopilot's clock waits at every step for the step's answer"
        )


def notes(study: Study) -> list[str]:
    """What a user should know before the study flies: keys the engine does not model (the in-process engine
    flies no link faults yet: such cells fly alike in it)."""
    if study.engine is not Engine.SIM:
        return []
    link = sorted(
        {k for c in study.cells for k, _ in c.mission_overrides if k.startswith(("faults.peer", "faults.mavlink"))}
    )
    if not link:
        return []
    return [
        f"{study.path}: {', '.join(link)}: the in-process engine (engine: sim) does not model link faults yet;"
        " engine: run flies them"
    ]


def listed_uavs(mission_file: str) -> Callable[[Mapping[str, Any]], list[dict[str, Any]]]:
    """The UAVs of a mission tree as a list of starts (a generated ``uavs: {count: N}`` placed by the mission
    loader), so that a study can jitter them."""

    def listed(data: Mapping[str, Any]) -> list[dict[str, Any]]:
        m = mission.from_dict(dict(data), mission_file)
        return [{"x": u.x_m, "y": u.y_m, "heading_rad": u.heading_rad, "speed": u.speed_m_s} for u in m.uavs]

    return listed

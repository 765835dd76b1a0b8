"""Mission files: versioned YAML -> validated, frozen dataclasses; the paper's assumption checks.

One loader for everyone (the CLI, the engines, the tests). Every error is a :class:`MissionError`
whose message names the file, the key path and what was expected; unknown keys are rejected so a
typo never silently falls back to a default.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import Any, Literal, TypeGuard

import numpy as np
import yaml

from swarm.core import expr, sampling
from swarm.core.dynamics import LOOP_KEYS, PRESETS, VelocityLoop
from swarm.core.frames import Site
from swarm.core.geometry import (
    Border,
    FunctionBorder,
    OffsetBorder,
    PolylineBorder,
    Valley,
    cross_sections,
    polyline_from,
)
from swarm.core.gps import GpsNoise
from swarm.core.heading import HeadingMode, HeadingPlan, ScheduledHeading
from swarm.core.law import CruiseDirection, LawParams, OwnBorderTerm, Role, Timing, roles
from swarm.core.metrics import CoverageOf, Task
from swarm.core.plan import LawStart, Plan
from swarm.core.safety import SafetyConfig
from swarm.core.virtual import VirtualPlan
from swarm.core.wind import Wind
from swarm.io import readfile
from swarm.net.faults import LinkFaults

MISSION_TYPE = "valley-sweep-mission"
SUPPORTED_VERSIONS = (1,)
MAX_FILE_BYTES = 8 * 1024 * 1024
MAX_UAVS = 5000
WIDTH_STEP_M = 0.01  # `swarm check` samples the valley's width this finely
# Every load looks for the x where an expression border is not finite: every 0.5 m, at most 20,000 samples
# (coarser on flights beyond 10 km), so that a load costs well under a millisecond more.
FINITE_STEP_M = 0.5
FINITE_MAX_SAMPLES = 20_000


class MissionError(ValueError):
    """A mission file that cannot be flown as written."""


class BorderSource(StrEnum):
    """Where a controller's barrier-sensor readings of the borders come from: ``distance_sensor``
    (the autopilot's DISTANCE_SENSOR beams) or ``map`` (synthesised within R_s from the borders the
    mission gives as a known operating area, for autopilots without a valley-facing rangefinder)."""

    DISTANCE_SENSOR = "distance_sensor"
    MAP = "map"


class BorderRange(StrEnum):
    """How far an extreme UAV senses its own border: ``sensing`` (R_s, as the paper's sensor) or
    ``unlimited`` (the paper's extreme simulation needs it, or UAV 1 never finds its border)."""

    SENSING = "sensing"
    UNLIMITED = "unlimited"


class Formation(StrEnum):
    PARALLEL_LINES = "parallel_lines"


@dataclass(frozen=True)
class VehicleModel:
    """``vehicle:``, what the stub (and the engine) fly instead of model (3): a copter's velocity loop
    (swarm.core.dynamics.fly)."""

    velocity_loop: VelocityLoop


@dataclass(frozen=True)
class Baseline:
    """The fixed-formation sweep of the straight-corridor methods the paper cites ([20, 36, 37]): every
    UAV holds its lane (its start offset across the main heading) and flies straight on at a constant
    speed; it senses nothing and avoids nothing."""

    formation: Formation
    speed_m_s: float


@dataclass(frozen=True)
class UavStart:
    x_m: float
    y_m: float
    heading_rad: float
    speed_m_s: float


@dataclass(frozen=True)
class Mission:
    path: str
    name: str
    description: str
    valley: Valley
    law: LawParams
    coverage_radius_m: float  # R_a
    sensing_radius_m: float  # R_s
    safety_radius_m: float  # R_p
    period_s: float  # T
    sync_range_m: float  # extreme UAVs are linked (l > 0) while this close; inf = always
    extreme_border_range: BorderRange
    border_source: BorderSource
    beams: int  # DISTANCE_SENSOR beams in the ring around each vehicle
    site: Site
    vehicles: tuple[str, ...]  # MAVLink URLs of real vehicles, UAV 1 first; empty: fly the stub
    peers: tuple[str, ...]  # HOST:PORT of each UAV's peer socket, UAV 1 first; empty: the runner assigns
    uavs: tuple[UavStart, ...]
    duration_s: float
    coverage_from_x_m: float
    x_range_m: tuple[float, float]  # where the valley is examined by `swarm check`
    plan: Plan = field(default_factory=Plan)  # main headings, virtual borders, law start, border guard
    baseline: Baseline | None = None  # fly this formation instead of the law (a comparison)
    coverage_to_x_m: float | None = None  # None: the smallest final x (a valley that is a function of x)
    coverage_of: CoverageOf = CoverageOf.VALLEY
    mavlink_faults: LinkFaults | None = None  # fault injection on the MAVLink links (`faults.mavlink`)
    mavlink_fault_uavs: tuple[int, ...] = ()  # the UAVs whose MAVLink link is faulted; empty: all
    peer_faults: LinkFaults | None = None  # fault injection on the peer links (`faults.peer`)
    fault_seed: int = 0
    wind: Wind | None = None  # the stub's wind (`faults.wind`), seeded with fault_seed
    secrets_file: Path | None = None  # `secrets:`, the run's keys (swarm.net.keys), relative to the mission file
    safety: SafetyConfig = field(default_factory=SafetyConfig)  # `safety:`, the safety filter (swarm.core.safety)
    vehicle: VehicleModel | None = None  # `vehicle:`; None: model (3)
    gps: GpsNoise | None = None  # the stub's position noise (`faults.gps`), seeded with fault_seed

    @property
    def n(self) -> int:
        return len(self.uavs)

    @property
    def steps(self) -> int:
        return round(self.duration_s / self.period_s)

    @property
    def barrier_ranges_m(self) -> tuple[float, ...]:
        """How far each UAV's barrier sensor sees, UAV 1 first: R_s, or without limit (inf) for the two UAVs
        that follow a border (1 and n) with ``sensing.extreme_border_range: unlimited``."""
        unlimited = self.extreme_border_range is BorderRange.UNLIMITED
        return tuple(
            math.inf if unlimited and role != Role.MIDDLE else self.sensing_radius_m for role in roles(self.n).tolist()
        )

    @property
    def task(self) -> Task:
        """What the flight is judged against (swarm.core.metrics takes this, not the mission)."""
        return Task(
            name=self.name,
            valley=self.valley,
            coverage_radius_m=self.coverage_radius_m,
            safety_radius_m=self.safety_radius_m,
            sensing_radius_m=self.sensing_radius_m,
            coverage_from_x_m=self.coverage_from_x_m,
            coverage_to_x_m=self.coverage_to_x_m,
            coverage_of=self.coverage_of,
            sweep_offset_m=None if self.plan.virtual is None else self.plan.virtual.offset_m,
            initial_heading_rad=self.plan.heading.initial_rad,
        )


_MISSING = object()


def finite_number(value: object) -> TypeGuard[int | float]:
    """A YAML number that is a finite float (an integer of 400 digits is not: float() overflows)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:
        return False


def kind_of(value: object) -> str:
    """A value as an error message names it: "the number 3", "a list of 2 items", "nothing (null)"."""
    return _kind(value)


def _kind(value: object) -> str:
    if value is None:
        return "nothing (null)"
    if isinstance(value, bool):
        return f"a boolean ({value})"
    if isinstance(value, int) and value.bit_length() > 100:  # str() of a huge int is slow, then refused
        return f"an integer of about {int(value.bit_length() * math.log10(2)) + 1} digits"
    if isinstance(value, int | float):
        return f"the number {value}"
    if isinstance(value, str):
        text = value if len(value) <= 40 else value[:37] + "..."
        return f"the string {text!r}"
    if isinstance(value, list):
        return f"a list of {len(value)} items"
    if isinstance(value, dict):
        return "a mapping"
    return type(value).__name__


class Reader:
    """Walks one mapping of the YAML tree, remembering which keys were read (mission and study files alike:
    every error a :class:`MissionError` naming the file and the key path)."""

    def __init__(self, file: str, path: str, data: object) -> None:
        self.file = file
        self.path = path
        if not isinstance(data, dict):
            raise self.error(path, "a mapping of keys", data)
        self.data: dict[object, object] = data
        self.used: set[object] = set()

    def error(self, key_path: str, expected: str, got: object = _MISSING) -> MissionError:
        where = key_path or "(top level)"
        tail = "" if got is _MISSING else f", got {_kind(got)}"
        return MissionError(f"{self.file}: {where}: expected {expected}{tail}")

    def sub(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def raw(self, key: str, default: object = _MISSING) -> object:
        self.used.add(key)
        if key not in self.data:
            if default is _MISSING:
                raise MissionError(f"{self.file}: {self.sub(key)}: missing (required)")
            return default
        return self.data[key]

    def number(
        self,
        key: str,
        default: object = _MISSING,
        *,
        check: Callable[[float], bool] | None = None,
        expected: str = "a number",
    ) -> float:
        value = self.raw(key, default)
        if not finite_number(value):
            raise self.error(self.sub(key), f"{expected}", value)
        if check is not None and not check(float(value)):
            raise self.error(self.sub(key), expected, value)
        return float(value)

    def positive(self, key: str, default: object = _MISSING) -> float:
        return self.number(key, default, check=lambda v: v > 0, expected="a positive number")

    def string(self, key: str, default: object = _MISSING) -> str:
        value = self.raw(key, default)
        if not isinstance(value, str):
            raise self.error(self.sub(key), "a string", value)
        return value

    def choice(self, key: str, enum: type[StrEnum], default: StrEnum) -> Any:
        value = self.raw(key, default.value)
        names = [e.value for e in enum]
        if not isinstance(value, str) or value not in names:
            raise self.error(self.sub(key), "one of " + ", ".join(repr(v) for v in names), value)
        return enum(value)

    def section(self, key: str, default: object = _MISSING) -> Reader:
        value = self.raw(key, default)
        return Reader(self.file, self.sub(key), value)

    def done(self) -> None:
        unknown = [k for k in self.data if k not in self.used]
        if unknown:
            raise MissionError(
                f"{self.file}: {self.sub(str(unknown[0]))}: unknown key "
                f"(known here: {', '.join(sorted(str(k) for k in self.used))})"
            )


_MAX_COORD_M = 1e6  # a valley of a thousand kilometres; beyond, segment lengths squared overflow


def _point(reader: Reader, path: str, p: object) -> tuple[float, float]:
    ok = (
        isinstance(p, list)
        and len(p) == 2
        and all(isinstance(c, int | float) and not isinstance(c, bool) and abs(c) <= _MAX_COORD_M for c in p)
    )
    if not ok:
        raise reader.error(path, "a point [x, y] of two numbers within 1e6 m of the origin", p)
    assert isinstance(p, list)
    return float(p[0]), float(p[1])


def _polyline(reader: Reader, path: str, value: list[object]) -> PolylineBorder:
    """Sampled points [[x, y], ...]: at least two, no point repeating the one before it."""
    if len(value) < 2:
        raise reader.error(path, "at least 2 [x, y] points", value)
    points = [_point(reader, f"{path}[{k}]", p) for k, p in enumerate(value)]
    for k in range(1, len(points)):
        if points[k] == points[k - 1]:
            raise reader.error(f"{path}[{k}]", "a point different from the one before it", value[k])
    return polyline_from(points)


@dataclass(frozen=True)
class _OffsetSpec:
    other: str
    offset_m: float


def _border(reader: Reader, key: str, params: dict[str, float]) -> Border | _OffsetSpec:
    """A border spec: an expression string (in x and ``valley.params``), a list of [x, y] points, or
    {offset_from, offset_m}."""
    value = reader.raw(key)
    path = reader.sub(key)
    if isinstance(value, str):
        try:
            return FunctionBorder(expr.parse(value, params))
        except expr.ExpressionError as exc:
            raise reader.error(path, f"an expression in x ({exc})", value) from None
    if isinstance(value, list):
        return _polyline(reader, path, value)
    if isinstance(value, dict):
        sub = Reader(reader.file, path, value)
        other = sub.string("offset_from")
        if other not in ("upper", "lower") or other == key:
            raise sub.error(
                sub.sub("offset_from"),
                f"the other border ({'lower' if key == 'upper' else 'upper'!r})",
                other,
            )
        offset = sub.number("offset_m")
        sub.done()
        return _OffsetSpec(other, offset)
    raise reader.error(path, "an expression string, a list of [x, y] points or {offset_from, offset_m}", value)


def _valley(reader: Reader) -> tuple[Valley, tuple[float, float] | None]:
    v = reader.section("valley")
    params: dict[str, float] = {}
    if v.raw("params", None) is not None:
        # Named parameters of the border expressions (a*cos(k*x)): a study varies valley.params.a, not the text.
        pr = v.section("params")
        for name in list(pr.data):
            value = pr.raw(str(name))
            problem = expr.parameter_problem(str(name), value)
            if problem is not None or not finite_number(value):
                raise pr.error(pr.sub(str(name)), problem or "a finite number", value)
            params[str(name)] = float(value)
        pr.done()
    specs = {key: _border(v, key, params) for key in ("upper", "lower")}
    x_range: tuple[float, float] | None = None
    raw_range = v.raw("x_range", None)
    if raw_range is not None:
        numbers = [float(c) for c in raw_range if finite_number(c)] if isinstance(raw_range, list) else []
        ok = isinstance(raw_range, list) and len(raw_range) == 2 and len(numbers) == 2 and numbers[0] < numbers[1]
        if not ok or not math.isfinite(numbers[1] - numbers[0]):
            raise v.error(v.sub("x_range"), "[x_from, x_to] with x_from < x_to, finite numbers", raw_range)
        x_range = (numbers[0], numbers[1])
    v.done()
    if all(isinstance(s, _OffsetSpec) for s in specs.values()):
        raise v.error(v.sub("upper"), "at most one border given as an offset of the other")
    borders: dict[str, Border] = {k: s for k, s in specs.items() if not isinstance(s, _OffsetSpec)}
    for key, spec in specs.items():
        if isinstance(spec, _OffsetSpec):
            borders[key] = OffsetBorder(borders[spec.other], spec.offset_m)
    return Valley(upper=borders["upper"], lower=borders["lower"]), x_range


def _whole(reader: Reader, key: str, default: int, lo: int, hi: int) -> int:
    value = reader.number(
        key, default, check=lambda v: v == int(v) and lo <= v <= hi, expected=f"a whole number from {lo} to {hi}"
    )
    return int(value)


def _main_heading(reader: Reader, law: LawParams) -> HeadingPlan:
    mh = reader.section("main_heading")
    default = HeadingPlan()
    mode = mh.choice("mode", HeadingMode, HeadingMode.FIXED)
    initial = math.radians(mh.number("initial_deg", 0.0))
    slew_deg = mh.number(
        "slew_deg",
        math.degrees(default.slew_rad),
        check=lambda v: 0 < v <= math.degrees(law.max_turn_rad) + 1e-9,
        expected=f"a turn per period in (0, max_turn_rad] = (0, {math.degrees(law.max_turn_rad):.4g}] degrees",
    )
    schedule: tuple[ScheduledHeading, ...] = ()
    raw_schedule = mh.raw("schedule", None)
    if mode is HeadingMode.SCHEDULE:
        path = mh.sub("schedule")
        if not isinstance(raw_schedule, list) or not raw_schedule:
            raise mh.error(path, "a list of {at: [x, y], heading_deg: ...} (mode: schedule)", raw_schedule)
        marks = []
        for k, item in enumerate(raw_schedule):
            e = Reader(reader.file, f"{path}[{k}]", item)
            at = _point(e, e.sub("at"), e.raw("at"))
            marks.append(ScheduledHeading(at[0], at[1], math.radians(e.number("heading_deg"))))
            e.done()
        schedule = tuple(marks)
    elif raw_schedule is not None:
        raise mh.error(mh.sub("schedule"), "no schedule unless mode is 'schedule'", raw_schedule)
    auto = mh.section("auto", {})
    if mode is not HeadingMode.AUTO and auto.data:
        raise mh.error(mh.sub("auto"), "no auto settings unless mode is 'auto'", auto.data)
    plan = HeadingPlan(
        mode=mode,
        initial_rad=initial,
        schedule=schedule,
        slew_rad=math.radians(slew_deg),
        turn_threshold_rad=math.radians(
            auto.number(
                "turn_threshold_deg",
                math.degrees(default.turn_threshold_rad),
                check=lambda v: 0 < v < 180,
                expected="an angle in (0, 180) degrees",
            )
        ),
        confirm_steps=_whole(auto, "confirm_steps", default.confirm_steps, 1, 10_000),
        cooldown_steps=_whole(auto, "cooldown_steps", default.cooldown_steps, 0, 1_000_000),
        max_change_rad=math.radians(
            auto.number(
                "max_change_deg",
                math.degrees(default.max_change_rad),
                check=lambda v: 0 < v <= 90,
                expected="an angle in (0, 90] degrees (the law keeps headings within 90 degrees of the main one)",
            )
        ),
        reverse_after_steps=_whole(auto, "reverse_after_steps", default.reverse_after_steps, 0, 1_000_000),
    )
    auto.done()
    mh.done()
    return plan


def _virtual_borders(reader: Reader) -> VirtualPlan:
    vb = reader.section("virtual_borders")
    raw_designed = vb.raw("designed", None)
    if raw_designed is not None:
        path = vb.sub("designed")
        if not isinstance(raw_designed, list) or not raw_designed:
            raise vb.error(path, "a list of virtual borders, each a list of [x, y] points", raw_designed)
        designed = []
        for k, item in enumerate(raw_designed):
            if not isinstance(item, list):
                raise vb.error(f"{path}[{k}]", "a list of [x, y] points", item)
            designed.append(_polyline(vb, f"{path}[{k}]", item))
        for key in ("offset_m", "count", "tip_setback_m"):
            if vb.raw(key, None) is not None:
                raise vb.error(vb.sub(key), "nothing beside 'designed' (designed borders are not built)", vb.data[key])
        lag = vb.number("lag_m", 0.0, check=lambda v: v >= 0, expected="a distance >= 0")
        vb.done()
        return VirtualPlan(offset_m=0.0, count=len(designed), lag_m=lag, designed=tuple(designed))
    q = vb.positive("offset_m")
    plan = VirtualPlan(
        offset_m=q,
        count=_whole(vb, "count", 1, 1, 100),
        setback_m=vb.number("tip_setback_m", 0.5 * q, check=lambda v: v >= 0, expected="a distance >= 0"),
        lag_m=vb.number("lag_m", 0.0, check=lambda v: v >= 0, expected="a distance >= 0"),
    )
    vb.done()
    return plan


def _plan(top: Reader, law: LawParams, period_s: float) -> Plan:
    pl = top.section("plan")
    heading = _main_heading(pl, law) if pl.raw("main_heading", None) is not None else HeadingPlan()
    virtual = _virtual_borders(pl) if pl.raw("virtual_borders", None) is not None else None
    start = pl.choice("law_start", LawStart, LawStart.AT_ONCE)
    guard_raw = pl.raw("border_guard_m", None)
    guard = None if guard_raw is None else pl.positive("border_guard_m")
    pl.done()
    return Plan(heading=heading, virtual=virtual, law_start=start, border_guard_m=guard)


class Layout(StrEnum):
    """A generated start (``uavs: {count: N, layout: ...}``): ``zigzag``, every second UAV ``stagger_m`` behind (the
    paper's start, which Assumption 8 forces), or ``line``, all abreast."""

    ZIGZAG = "zigzag"
    LINE = "line"


def layout(
    count: int, kind: Layout, x_m: float, upper_y_m: float, lower_y_m: float, margin_m: float, stagger_m: float
) -> list[tuple[float, float]]:
    """(x, y) of each UAV across the valley's entrance at ``x_m``, UAV 1 nearest the upper border: evenly spread
    between the borders less ``margin_m`` on each side; in a zigzag UAVs 2, 4, ... ``stagger_m`` behind."""
    top, bottom = upper_y_m - margin_m, lower_y_m + margin_m
    step = (top - bottom) / (count - 1)
    behind = stagger_m if kind is Layout.ZIGZAG else 0.0
    return [(x_m - (behind if i % 2 else 0.0), top - i * step) for i in range(count)]


def _generated_uavs(reader: Reader, valley: Valley, law: LawParams) -> tuple[UavStart, ...]:
    """``uavs: {count, layout, x, margin_m, stagger_m, heading_rad, speed}``: a start across the entrance, margins
    and stagger defaulting to r_m and R_m (the regular mission's start, within millimetres), at v_min."""
    g = reader.section("uavs")
    count = _whole(g, "count", 2, 2, MAX_UAVS)
    kind = g.choice("layout", Layout, Layout.ZIGZAG)
    x = g.number("x", 0.0)
    margin = g.number("margin_m", law.repulsion_radius_m, check=lambda v: v >= 0, expected="metres >= 0")
    stagger = g.number("stagger_m", law.spacing_m, check=lambda v: v >= 0, expected="metres >= 0")
    heading = g.number("heading_rad", 0.0)
    speed = g.number("speed", law.speed_min_m_s, check=lambda v: v >= 0, expected="a speed >= 0")
    g.done()
    up = float(valley.upper.y_at(np.array([x]))[0])
    lo = float(valley.lower.y_at(np.array([x]))[0])
    if not (math.isfinite(up) and math.isfinite(lo)):
        raise g.error(g.sub("x"), "an x where both borders have a single y (else list the UAVs)", x)
    if not up - lo > 2 * margin:
        raise g.error(
            g.sub("margin_m"), f"margins that leave room across the entrance (width {up - lo:g} m at x = {x:g})", margin
        )
    return tuple(UavStart(px, py, heading, speed) for px, py in layout(count, kind, x, up, lo, margin, stagger))


def _uavs(reader: Reader, valley: Valley, law: LawParams) -> tuple[UavStart, ...]:
    value = reader.raw("uavs")
    path = reader.sub("uavs")
    if isinstance(value, dict):
        return _generated_uavs(reader, valley, law)
    if not isinstance(value, list) or not 2 <= len(value) <= MAX_UAVS:
        raise reader.error(
            path, f"a list of 2 to {MAX_UAVS} UAVs (UAV 1, on the upper border, first) or {{count: N, ...}}", value
        )
    out = []
    for k, item in enumerate(value):
        u = Reader(reader.file, f"{path}[{k}]", item)
        out.append(
            UavStart(
                x_m=u.number("x"),
                y_m=u.number("y"),
                heading_rad=u.number("heading_rad", 0.0),
                speed_m_s=u.number("speed", check=lambda s: s >= 0, expected="a speed >= 0"),
            )
        )
        u.done()
    return tuple(out)


def _wind(f: Reader) -> Wind | None:
    """``faults.wind``: the stub's wind (swarm.core.wind)."""
    if f.raw("wind", None) is None:
        return None
    w = f.section("wind")
    wind = Wind(
        sigma_m_s=w.number("sigma_m_s", 0.0, check=lambda v: v >= 0, expected="a speed >= 0 (m/s)"),
        mean_north_m_s=w.number("mean_north_m_s", 0.0, expected="a speed (m/s, towards north)"),
        mean_east_m_s=w.number("mean_east_m_s", 0.0, expected="a speed (m/s, towards east)"),
    )
    w.done()
    return wind if wind.active else None


def _switch(reader: Reader, key: str, default: bool) -> bool:
    """on/off (YAML 1.1 reads both as booleans), true/false."""
    value = reader.raw(key, default)
    if isinstance(value, str) and value.lower() in ("on", "off"):
        return value.lower() == "on"
    if not isinstance(value, bool):
        raise reader.error(reader.sub(key), "on or off", value)
    return value


def _safety(top: Reader, period_s: float) -> SafetyConfig:
    """The optional ``safety:`` section (swarm.core.safety); every value has a default derived from the mission."""
    if top.raw("safety", None) is None:
        return SafetyConfig()
    s = top.section("safety")

    def optional(key: str, check: Callable[[float], bool], expected: str) -> float | None:
        if s.raw(key, None) is None:
            return None
        return s.number(key, check=check, expected=expected)

    config = SafetyConfig(
        filter=_switch(s, "filter", True),
        prediction=_switch(s, "prediction", True),
        gain_per_s=optional(
            "gain_per_s", lambda g: 0 < g * period_s <= 1, f"a gain in (0, 1/T] = (0, {1 / period_s:g}] per second"
        ),
        position_uncertainty_m=optional("position_uncertainty_m", lambda v: v >= 0, "metres >= 0"),
        disturbance_m_s=optional("disturbance_m_s", lambda v: v >= 0, "a speed >= 0 (m/s)"),
        margin_m=s.number("margin_m", 0.0, check=lambda v: v >= 0, expected="metres >= 0"),
        response_time_s=optional("response_time_s", lambda v: v >= 0, "seconds >= 0"),
        setpoint_timeout=_setpoint_timeout(s),
    )
    s.done()
    return config


def _setpoint_timeout(s: Reader) -> float | Literal["auto", "keep"]:
    """``safety.setpoint_timeout_s``: ``keep`` (the default), ``auto`` or seconds (swarm.core.safety)."""
    value = s.raw("setpoint_timeout_s", "keep")
    if value in ("auto", "keep"):
        return "auto" if value == "auto" else "keep"
    return s.number(
        "setpoint_timeout_s",
        check=lambda v: 0.1 <= v <= 60.0,
        expected="keep, auto, or seconds in [0.1, 60] (ArduPilot's GUID_TIMEOUT takes up to 5)",
    )


def _gps(f: Reader) -> GpsNoise | None:
    """``faults.gps``: the stub's position noise (swarm.core.gps); None when it has none."""
    if f.raw("gps", None) is None:
        return None
    g = f.section("gps")
    d = GpsNoise()
    noise = GpsNoise(
        sigma_m=g.number("sigma_m", d.sigma_m, check=lambda v: v >= 0, expected="metres >= 0"),
        bias_sigma_m=g.number("bias_sigma_m", d.bias_sigma_m, check=lambda v: v >= 0, expected="metres >= 0"),
        bias_time_constant_s=g.number(
            "bias_time_constant_s", d.bias_time_constant_s, check=lambda v: v > 0, expected="seconds > 0"
        ),
    )
    g.done()
    return noise if noise.active else None


def _vehicle(top: Reader) -> VehicleModel | None:
    """``vehicle:``: ``velocity_loop`` is ``none`` (model (3)), a preset's name, or a mapping of the loop's
    parameters, each defaulting to those of its ``preset`` (default ``arducopter``)."""
    if top.raw("vehicle", None) is None:
        return None
    v = top.section("vehicle")
    raw = v.raw("velocity_loop", "none")
    path = v.sub("velocity_loop")
    names = ", ".join(repr(k) for k in PRESETS)
    loop: VelocityLoop | None
    if raw == "none":
        loop = None
    elif isinstance(raw, str) and raw in PRESETS:
        loop = PRESETS[raw]
    elif isinstance(raw, dict):
        lp = v.section("velocity_loop")
        preset = lp.string("preset", "arducopter")
        if preset not in PRESETS:
            raise lp.error(lp.sub("preset"), f"one of {names}", preset)
        base = PRESETS[preset]
        values = {k: lp.number(k, float(np.asarray(getattr(base, k)))) for k in LOOP_KEYS}
        lp.done()
        loop = VelocityLoop(**values)
        if (problem := loop.problem()) is not None:
            raise MissionError(f"{top.file}: {path}.{problem}")
    else:
        raise v.error(path, f"'none', one of {names}, or a mapping of the loop's parameters", raw)
    v.done()
    return None if loop is None else VehicleModel(loop)


@dataclass(frozen=True)
class _Faults:
    """What the ``faults:`` section holds, typed (nothing: no faults, seed 0)."""

    peer: LinkFaults | None = None
    seed: int = 0
    wind: Wind | None = None
    gps: GpsNoise | None = None
    mavlink: LinkFaults | None = None
    mavlink_uavs: tuple[int, ...] = ()


def _faults(top: Reader, period_s: float, n: int) -> _Faults:
    """The optional ``faults:`` section: seeded fault injection on the peer and MAVLink links, wind and GPS
    noise."""
    if top.raw("faults", None) is None:
        return _Faults()
    f = top.section("faults")
    seed = f.number("seed", 0, check=lambda s: s == int(s) and s >= 0, expected="a whole number >= 0")
    faults = None
    if f.raw("peer", None) is not None:
        p = f.section("peer")
        faults = _link_faults(p, period_s)
        p.done()
    mavlink, mavlink_uavs = (
        _mavlink_faults(f.section("mavlink"), period_s, n) if f.raw("mavlink", None) is not None else (None, ())
    )
    wind = _wind(f)
    gps = _gps(f)
    f.done()
    return _Faults(
        faults if faults is not None and faults.active else None, int(seed), wind, gps, mavlink, mavlink_uavs
    )


def _link_faults(p: Reader, period_s: float) -> LinkFaults:
    """The keys of ``faults.peer`` and ``faults.mavlink``."""

    def prob(key: str) -> float:
        return p.number(key, 0.0, check=lambda v: 0 <= v <= 1, expected="a probability in [0, 1]")

    def secs(key: str) -> float:
        return p.number(key, 0.0, check=lambda v: v >= 0, expected="seconds >= 0")

    return LinkFaults(
        loss=prob("loss"),
        burst_s=secs("burst_s"),
        delay_s=secs("delay_s"),
        jitter_s=secs("jitter_s"),
        duplicate=prob("duplicate"),
        reorder=prob("reorder"),
        period_s=period_s,
    )


def _mavlink_faults(r: Reader, period_s: float, n: int) -> tuple[LinkFaults | None, tuple[int, ...]]:
    """``faults.mavlink``: the keys of ``faults.peer`` and ``uavs``, the UAVs whose link is faulted (all)."""
    faults = _link_faults(r, period_s)
    uavs = r.raw("uavs", [])
    expected = f"a list of UAV numbers from 1 to {n}"
    if not isinstance(uavs, list) or not all(isinstance(u, int) and not isinstance(u, bool) for u in uavs):
        raise r.error(r.sub("uavs"), expected, uavs)
    if not all(1 <= u <= n for u in uavs):
        raise r.error(r.sub("uavs"), expected, uavs)
    r.done()
    return (faults if faults.active else None), tuple(sorted(set(uavs)))


def _strings(reader: Reader, key: str, n: int, what: str) -> tuple[str, ...]:
    """An optional list of exactly ``n`` non-empty strings, one per UAV."""
    value = reader.raw(key, None)
    if value is None:
        return ()
    if not isinstance(value, list) or len(value) != n:
        raise reader.error(reader.sub(key), f"a list of {n} entries (one per UAV, UAV 1 first)", value)
    for k, item in enumerate(value):
        if not isinstance(item, str) or not item.strip():
            raise reader.error(f"{reader.sub(key)}[{k}]", what, item)
    return tuple(value)


def _host_port(text: str) -> tuple[str, int] | None:
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        return None
    return host.strip("[]"), int(port)


def host_port(text: str) -> tuple[str, int]:
    """``HOST:PORT`` as a socket address; ValueError if it is not one."""
    addr = _host_port(text)
    if addr is None:
        raise ValueError(f"{text!r} is not HOST:PORT")
    return addr


def read(path: str | Path) -> str:
    """A mission file's text, read with a byte and a time limit (swarm.io.readfile: a device or a FIFO that
    never ends is refused, not read into memory)."""
    try:
        return readfile.read_text(path, MAX_FILE_BYTES)
    except readfile.ReadError as exc:
        raise MissionError(str(exc)) from None


def load(path: str | Path) -> Mission:
    """Read and validate a mission file."""
    return loads(read(path), str(path))


def loads(text: str, file: str = "<mission>") -> Mission:
    """Validate a mission given as YAML text; ``file`` names it in errors."""
    return from_dict(parse_yaml(text, file), file)


def parse_yaml(text: str, file: str) -> object:
    """YAML text as a tree of plain values, every failure a one-line :class:`MissionError` naming ``file`` and
    where (a study file is read by the same rules, swarm.study.loader)."""
    try:
        data = yaml.safe_load(text)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        raise MissionError(f"{file}: not valid YAML{where}: {exc.problem}") from None
    except (yaml.YAMLError, RecursionError) as exc:
        raise MissionError(f"{file}: not valid YAML: {exc}") from None
    except ValueError as exc:  # a constructor's: an integer of over 4300 digits, a date like 2026-13-45
        raise MissionError(f"{file}: not valid YAML: {str(exc).split(';')[0]}") from None
    return data


_KEY_MATERIAL = "key material does not belong in a mission (missions are shared, copied and logged): put it in a "
_KEY_MATERIAL += "secrets file and name that file with `secrets: FILE` (see swarm/net/keys.py)"
_HEX = frozenset("0123456789abcdefABCDEF")


def _refuse_key_material(file: str, data: object) -> None:
    """No key in a mission: no key named like one, anywhere, and no value that looks like a MAVLink key.
    (A walk with a stack of its own: a deeply nested file must not exhaust Python's.)"""
    todo: list[tuple[str, object]] = [("", data)]
    # YAML aliases share one object between many places: each container is walked once, or a small file of
    # nested aliases (a "billion laughs") takes exponential time.
    walked: set[int] = set()
    while todo:
        path, value = todo.pop()
        if isinstance(value, dict | list):
            if id(value) in walked:
                continue
            walked.add(id(value))
        if isinstance(value, dict):
            for k, v in value.items():
                sub = f"{path}.{k}" if path else str(k)
                if "key" in str(k).lower():
                    raise MissionError(f"{file}: {sub}: {_KEY_MATERIAL}")
                todo.append((sub, v))
        elif isinstance(value, list):
            todo.extend((f"{path}[{k}]", v) for k, v in enumerate(value))
        elif isinstance(value, str) and len(text := value.strip()) == 64 and all(c in _HEX for c in text):
            raise MissionError(f"{file}: {path}: this looks like a 32-byte key in hex; {_KEY_MATERIAL}")


def _secrets(top: Reader) -> Path | None:
    """``secrets: FILE``: where the run's keys are (never the keys themselves)."""
    value = top.raw("secrets", None)
    if value is None:
        return None
    if not isinstance(value, str) or not value.strip():
        expected = "the path of a secrets file, relative to the mission file (the keys themselves never in the mission)"
        raise top.error("secrets", expected, value)
    return Path(top.file).parent / value


def from_dict(data: object, file: str = "<mission>") -> Mission:
    top = Reader(file, "", data)
    _refuse_key_material(file, data)
    kind = top.raw("type")
    if kind != MISSION_TYPE:
        raise top.error("type", repr(MISSION_TYPE), kind)
    version = top.raw("version")
    if isinstance(version, bool) or version not in SUPPORTED_VERSIONS:
        raise top.error("version", " or ".join(str(v) for v in SUPPORTED_VERSIONS), version)
    name = top.string("name")
    description = top.string("description", "")
    valley, x_range = _valley(top)

    lw = top.section("law")
    coverage = lw.positive("coverage_radius")
    sensing = lw.positive("sensing_radius")
    safety = lw.positive("safety_radius")
    spacing = lw.positive("spacing")
    repulsion = lw.positive("repulsion_radius")
    period = lw.positive("period_s")
    v_min = lw.number("speed_min", check=lambda v: v >= 0, expected="a speed >= 0")
    v_max = lw.number("speed_max", check=lambda v: v > v_min, expected=f"a speed > speed_min ({v_min})")
    v0x = lw.positive("cruise_speed_x")
    turn = lw.number("max_turn_rad", check=lambda a: 0 < a < math.pi / 2, expected="an angle in (0, pi/2) radians")
    sync = lw.number("sync_gain", check=lambda g: g >= 0, expected="a gain >= 0")
    sync_range_raw = lw.raw("sync_range", None)
    sync_range = math.inf if sync_range_raw is None else lw.positive("sync_range")
    factor = lw.positive("spacing_factor", 1.0 / math.sqrt(2.0))
    params = LawParams(
        spacing_m=spacing,
        repulsion_radius_m=repulsion,
        speed_min_m_s=v_min,
        speed_max_m_s=v_max,
        cruise_speed_x_m_s=v0x,
        max_turn_rad=turn,
        sync_gain_per_s=sync,
        spacing_factor=factor,
        own_border_term=lw.choice("own_border_term", OwnBorderTerm, OwnBorderTerm.SPRING),
        cruise_direction=lw.choice("cruise_direction", CruiseDirection, CruiseDirection.HEADING),
        timing=lw.choice("timing", Timing, Timing.IMMEDIATE),
        reverse_deadband_rad=lw.number(
            "reverse_deadband_rad", 0.05, check=lambda a: 0 <= a < math.pi / 2, expected="an angle in [0, pi/2)"
        ),
    )
    if repulsion >= sensing:
        raise lw.error(lw.sub("repulsion_radius"), f"r_m below sensing_radius ({sensing})", repulsion)
    lw.done()

    sens = top.section("sensing", {})
    border_range = sens.choice("extreme_border_range", BorderRange, BorderRange.SENSING)
    border_source = sens.choice("borders", BorderSource, BorderSource.DISTANCE_SENSOR)
    beams = sens.number(
        "beams", 36, check=lambda b: b == int(b) and 4 <= b <= 360, expected="a whole number of beams from 4 to 360"
    )
    sens.done()

    site = Site()
    if top.raw("site", None) is not None:
        st = top.section("site")
        site = Site(
            origin_lat_deg=st.number(
                "origin_lat_deg",
                site.origin_lat_deg,
                check=lambda v: -90 < v < 90,
                expected="a latitude in (-90, 90) degrees",
            ),
            origin_lon_deg=st.number(
                "origin_lon_deg",
                site.origin_lon_deg,
                check=lambda v: -180 <= v <= 180,
                expected="a longitude in [-180, 180] degrees",
            ),
            bearing_deg=st.number("bearing_deg", site.bearing_deg),
            altitude_m=st.positive("altitude_m", site.altitude_m),
        )
        st.done()

    uavs = _uavs(top, valley, params)
    vehicles = _strings(top, "vehicles", len(uavs), "a MAVLink URL (udpin:, udpout:, tcp:, or a serial device)")
    net = top.section("network", {})
    peers = _strings(net, "peers", len(uavs), "a peer address HOST:PORT")
    for k, addr in enumerate(peers):
        if _host_port(addr) is None:
            raise net.error(f"{net.sub('peers')}[{k}]", "a peer address HOST:PORT", addr)
    net.done()
    faults = _faults(top, period, len(uavs))
    duration = top.positive("duration_s")
    if duration / period > 10_000_000:
        raise top.error("duration_s", "at most 10,000,000 control periods", duration)
    start_x = max(u.x_m for u in uavs)
    cov_from = top.number("coverage_from_x", start_x)
    cov_to_raw = top.raw("coverage_to_x", None)
    cov_to = None
    if cov_to_raw is not None:
        cov_to = top.number(
            "coverage_to_x", check=lambda v: v > cov_from, expected=f"an x > coverage_from_x ({cov_from})"
        )
    coverage_of = top.choice("coverage_of", CoverageOf, CoverageOf.VALLEY)
    the_plan = _plan(top, params, period) if top.raw("plan", None) is not None else Plan()
    if coverage_of is CoverageOf.SWEEP_RANGE and (the_plan.virtual is None or not the_plan.virtual.built):
        raise top.error(
            "coverage_of", "'valley' (a sweep range needs plan.virtual_borders.offset_m)", coverage_of.value
        )
    baseline = None
    if top.raw("baseline", None) is not None:
        bl = top.section("baseline")
        baseline = Baseline(
            formation=bl.choice("formation", Formation, Formation.PARALLEL_LINES),
            speed_m_s=bl.number(
                "speed",
                v0x,
                check=lambda v: params.speed_min_m_s <= v <= params.speed_max_m_s,
                expected=f"a speed in [speed_min, speed_max] = [{params.speed_min_m_s}, {params.speed_max_m_s}]",
            ),
        )
        bl.done()
        if not the_plan.plain:
            raise top.error("baseline", "no plan beside it (the baseline flies no law)", "a plan too")
    secrets_file = _secrets(top)
    vehicle = _vehicle(top)
    safety_config = _safety(top, period)
    top.done()
    flown = (min(cov_from, min(u.x_m for u in uavs)), start_x + v0x * duration)
    if not math.isfinite(flown[1]):
        raise top.error("duration_s", "a flight whose x range (x + cruise_speed_x * duration_s) is finite", duration)
    if x_range is None:
        x_range = flown
    x_lo_m, x_hi_m = min(flown[0], x_range[0]), max(flown[1], x_range[1])
    lo_m, hi_m = x_lo_m - sensing, x_hi_m + sensing
    if not math.isfinite(hi_m - lo_m):
        raise MissionError(
            f"{file}: law.sensing_radius: expected a radius that leaves the x range the swarm flies and senses"
            f" finite (x in [{x_lo_m:g}, {x_hi_m:g}] widened by it), got {sensing:g}"
        )
    _check_finite(file, valley, lo_m, hi_m)
    return Mission(
        path=file,
        name=name,
        description=description,
        valley=valley,
        law=params,
        coverage_radius_m=coverage,
        sensing_radius_m=sensing,
        safety_radius_m=safety,
        period_s=period,
        sync_range_m=sync_range,
        extreme_border_range=border_range,
        border_source=border_source,
        vehicles=vehicles,
        peers=peers,
        mavlink_faults=faults.mavlink,
        mavlink_fault_uavs=faults.mavlink_uavs,
        peer_faults=faults.peer,
        fault_seed=faults.seed,
        wind=faults.wind,
        gps=faults.gps,
        vehicle=vehicle,
        beams=int(beams),
        site=site,
        uavs=uavs,
        duration_s=duration,
        coverage_from_x_m=cov_from,
        x_range_m=x_range,
        plan=the_plan,
        baseline=baseline,
        coverage_to_x_m=cov_to,
        coverage_of=coverage_of,
        secrets_file=secrets_file,
        safety=safety_config,
    )


def _check_finite(file: str, valley: Valley, lo_m: float, hi_m: float) -> None:
    """Borders given as expressions must be finite wherever the swarm flies or senses them: the x range of
    the flight widened by R_s. (A border that is inf or NaN there flies into a "coverage nan %".)"""
    for key, border in (("upper", valley.upper), ("lower", valley.lower)):
        root: Border = border
        while isinstance(root, OffsetBorder):
            root = root.base
        if not isinstance(root, FunctionBorder):
            continue
        found = sampling.extremes(sampling.of(border.y_at), lo_m, hi_m, FINITE_STEP_M, FINITE_MAX_SAMPLES)
        bad = None if found is None else found.bad_x_m
        if found is None or bad is not None:
            at = lo_m if bad is None else bad
            value = float(border.y_at(np.array([at]))[0])
            raise MissionError(
                f"{file}: valley.{key}: expected a border finite where the swarm flies (x in [{lo_m:g}, {hi_m:g}],"
                f" R_s included), got y = {value:g} at x = {at:g}"
            )


@dataclass(frozen=True)
class AssumptionCheck:
    name: str
    holds: bool | None  # None: cannot be checked for this mission
    detail: str


def valley_widths(mission: Mission) -> tuple[float, float, float, float] | None:
    """(W_1, x of W_1, W_n, x of W_n) over the mission's x range, or None if the valley is not a
    function of x there. Sampled every 1 cm in bounded memory and time (swarm.core.sampling)."""
    lo, hi = mission.x_range_m
    valley = mission.valley
    if valley.is_function_of_x:
        found = sampling.extremes(sampling.of(valley.width_at), lo, hi, WIDTH_STEP_M)
    else:
        # Sampled borders that close the valley (an end wall): the width of the one cross-section at
        # each x, if there is exactly one everywhere in the range (not so where a valley turns back).
        outline = valley.outline()
        lo, hi = max(lo, float(outline[:, 0].min())), min(hi, float(outline[:, 0].max()))
        if not lo < hi:
            return None

        def single(xs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            col, a, b = cross_sections(outline, xs)
            per = np.bincount(col, minlength=xs.size)
            if per.max(initial=0) > 1:
                raise _NoSingleSectionError
            w = np.full(xs.size, np.nan)
            w[col] = b - a
            keep = per == 1  # where there is valley at all (not beyond its end walls)
            return xs[keep], w[keep]

        try:
            found = sampling.extremes(single, lo, hi, WIDTH_STEP_M)
        except (_NoSingleSectionError, ValueError):
            return None
    if found is None or found.bad_x_m is not None:
        return None
    return found.max_value, found.x_of_max_m, found.min_value, found.x_of_min_m


class _NoSingleSectionError(Exception):
    """Some x of the range cuts the valley more than once."""


def check_assumptions(mission: Mission) -> list[AssumptionCheck]:
    """Assumptions 2, 6, 9 and 10 of the paper, with the numbers behind each verdict."""
    m = mission
    p = m.law
    lo, hi = m.x_range_m
    out: list[AssumptionCheck] = []
    slope = max(m.valley.upper.slope_bound(lo, hi), m.valley.lower.slope_bound(lo, hi))
    widths = valley_widths(m)
    span = f"over x in [{lo:g}, {hi:g}]"

    rm_ok = 2 * m.safety_radius_m < p.spacing_m < 2 * m.coverage_radius_m
    if widths is None:
        out.append(
            AssumptionCheck("2", None, f"the valley has no single cross-section at every x {span}; widths not checked")
        )
    else:
        w1, x1, wn, xn = widths
        need = (w1 - m.sensing_radius_m) / p.spacing_m + 1
        holds = rm_ok and m.n > need and wn > 2 * m.safety_radius_m
        out.append(
            AssumptionCheck(
                "2",
                holds,
                f"R_m = {p.spacing_m:g} {'in' if rm_ok else 'NOT in'} (2R_p, 2R_a) = "
                f"({2 * m.safety_radius_m:g}, {2 * m.coverage_radius_m:g}); widest W_1 = {w1:.2f} at x = {x1:.1f} "
                f"needs n > {need:.2f}, n = {m.n}; narrowest W_n = {wn:.2f} at x = {xn:.1f} "
                f"{'>' if wn > 2 * m.safety_radius_m else '<='} 2R_p = {2 * m.safety_radius_m:g} ({span})",
            )
        )
    root = math.sqrt(1 + slope * slope)
    bound = p.speed_max_m_s / root
    out.append(
        AssumptionCheck(
            "6",
            p.speed_min_m_s <= p.cruise_speed_x_m_s <= bound,
            f"v_min = {p.speed_min_m_s:g} <= v0x = {p.cruise_speed_x_m_s:g} <= v_max / sqrt(1 + M^2) = {bound:.3f} "
            f"with M = {slope:.3f} (largest border slope {span})",
        )
    )
    a9 = 3 * math.sqrt(2) * m.safety_radius_m
    out.append(
        AssumptionCheck(
            "9",
            math.isclose(m.coverage_radius_m, m.sensing_radius_m) and m.coverage_radius_m > a9,
            f"R_a = {m.coverage_radius_m:g}, R_s = {m.sensing_radius_m:g}, 3 sqrt(2) R_p = {a9:.3f}: "
            "needs R_a = R_s > 3 sqrt(2) R_p",
        )
    )
    a10 = p.spacing_m - (slope + 1) * p.speed_max_m_s * m.period_s / root
    out.append(
        AssumptionCheck(
            "10",
            a10 >= 2 * m.safety_radius_m,
            f"R_m - (M + 1) v_max T / sqrt(1 + M^2) = {a10:.3f} {'>=' if a10 >= 2 * m.safety_radius_m else '<'} "
            f"2R_p = {2 * m.safety_radius_m:g}",
        )
    )
    return out

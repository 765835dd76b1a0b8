"""A study's runs, from its file's values alone (pure: no files, no clock; random draws from the seed passed in).

A cell is one combination of the varied values (a case, a grid point or a random sample); a run is a cell flown
with one seed. The mission a run flies is the base mission's YAML tree with the cell's overrides set at their
dotted paths, ``faults.seed`` set to the run's seed and each UAV's start jittered from that seed; the mission
loader then checks it as it checks any mission file.
"""

from __future__ import annotations

import copy
import itertools
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

RUN_PREFIX = "run."  # the run options (the command-line flags of `swarm run`), not mission keys
SEED_PATH = "faults.seed"  # where a run's seed goes: every fault generator of the run is seeded from it
_JITTER_STREAM = 0x5EED  # the jitter's own stream of a seed, apart from the fault generators' streams

Overrides = tuple[tuple[str, Any], ...]


class OverrideError(ValueError):
    """A dotted path that does not lead to a mission key; the message names the path."""


@dataclass(frozen=True)
class Distribution:
    """A random key's distribution: ``uniform`` / ``log_uniform`` [lo, hi], ``normal`` [mean, sd], ``integers``
    [lo, hi] (both included) or ``choice`` [values...]."""

    kind: str
    args: tuple[Any, ...]

    def draw(self, rng: np.random.Generator) -> Any:
        if self.kind == "uniform":
            return float(rng.uniform(self.args[0], self.args[1]))
        if self.kind == "log_uniform":
            return float(math.exp(rng.uniform(math.log(self.args[0]), math.log(self.args[1]))))
        if self.kind == "normal":
            return float(rng.normal(self.args[0], self.args[1]))
        if self.kind == "integers":
            return int(rng.integers(self.args[0], self.args[1], endpoint=True))
        if self.kind == "choice":
            return copy.deepcopy(self.args[int(rng.integers(len(self.args)))])
        raise ValueError(f"unknown distribution {self.kind!r}")


@dataclass(frozen=True)
class Case:
    """A named set of overrides (``cases:``)."""

    name: str
    overrides: Overrides


@dataclass(frozen=True)
class Design:
    """What varies, as the study file says it: fixed overrides (``set:``), cases, a grid or random samples."""

    fixed: Overrides = ()
    cases: tuple[Case, ...] = ()
    grid: tuple[tuple[str, tuple[Any, ...]], ...] = ()
    random: tuple[tuple[str, Distribution], ...] = ()
    samples: int = 0

    @property
    def varied(self) -> tuple[str, ...]:
        """The table's columns of varied values, in order: ``case`` and the keys the cases set, then the grid's
        or the random keys."""
        case_keys: list[str] = []
        for c in self.cases:
            case_keys += [k for k, _ in c.overrides if k not in case_keys]
        head = ("case", *case_keys) if self.cases else ()
        return (*head, *(k for k, _ in self.grid), *(k for k, _ in self.random))


@dataclass(frozen=True)
class Cell:
    """One combination of the varied values. ``values``: the table's varied columns (None where a case does not
    set a key); ``overrides``: every override the cell's runs fly, ``set:``'s first, in the order applied."""

    index: int
    values: tuple[tuple[str, Any], ...]
    overrides: Overrides

    @property
    def id(self) -> str:
        return f"cell-{self.index:04d}"

    @property
    def mission_overrides(self) -> Overrides:
        return tuple((k, v) for k, v in self.overrides if not k.startswith(RUN_PREFIX))

    @property
    def run_overrides(self) -> dict[str, Any]:
        """The run options (``run.speedup``, ...), by their name without the prefix."""
        return {k[len(RUN_PREFIX) :]: v for k, v in self.overrides if k.startswith(RUN_PREFIX)}


@dataclass(frozen=True)
class RunSpec:
    cell: Cell
    seed: int

    @property
    def id(self) -> str:
        """Its directory under the study's ``runs/``."""
        return f"{self.cell.id}/seed-{self.seed}"


def cells(design: Design, seed: int) -> list[Cell]:
    """Every cell: each case (or one without a name) times each grid point or random sample. Random values are
    drawn from ``seed`` alone, sample by sample and key by key in the file's order, so the same study gives the
    same cells."""
    points: list[tuple[tuple[str, Any], ...]]
    if design.grid:
        keys = [k for k, _ in design.grid]
        points = [tuple(zip(keys, combo, strict=True)) for combo in itertools.product(*(v for _, v in design.grid))]
    elif design.random:
        rng = np.random.default_rng(seed)
        points = [tuple((k, d.draw(rng)) for k, d in design.random) for _ in range(design.samples)]
    else:
        points = [()]
    varied = design.varied
    out: list[Cell] = []
    for case in design.cases or (None,):
        for point in points:
            set_by_case = dict(case.overrides) if case is not None else {}
            values = dict(point)
            if case is not None:
                values["case"] = case.name
                values |= {k: set_by_case.get(k) for k in varied if k != "case" and k not in dict(point)}
            overrides = (*design.fixed, *(case.overrides if case is not None else ()), *point)
            out.append(Cell(len(out), tuple((k, values.get(k)) for k in varied), overrides))
    return out


def runs(all_cells: Sequence[Cell], seeds: Sequence[int]) -> list[RunSpec]:
    """Every run, cell by cell, seed by seed within a cell."""
    return [RunSpec(c, s) for c in all_cells for s in seeds]


def set_path(data: Mapping[str, Any], path: str, value: Any) -> dict[str, Any]:
    """A copy of ``data`` with ``value`` at the dotted ``path``: mappings missing on the way are made (an optional
    section the base mission leaves out), a whole number indexes a list (``uavs.0.x``). Whether the key is one
    the mission knows is the mission loader's to say; a path through a value that is not a mapping or a list is
    an :class:`OverrideError` here."""
    parts = path.split(".")
    if not path or any(not p for p in parts):
        raise OverrideError(f"{path!r} is not a dotted path of mission keys")
    out: dict[str, Any] = copy.deepcopy(dict(data))
    node: Any = out
    for k, part in enumerate(parts):
        last = k == len(parts) - 1
        where = ".".join(parts[:k]) or "(top level)"
        if isinstance(node, dict):
            if last:
                node[part] = copy.deepcopy(value)
            else:
                if node.get(part) is None:
                    node[part] = {}
                node = node[part]
        elif isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                raise OverrideError(f"{path}: {where} is a list of {len(node)} items; {part!r} is not an index of it")
            if last:
                node[int(part)] = copy.deepcopy(value)
            else:
                node = node[int(part)]
        else:
            raise OverrideError(f"{path}: {where} is a single value, not a section with keys")
    return out


def with_overrides(data: Mapping[str, Any], overrides: Overrides) -> dict[str, Any]:
    out = dict(data)
    for path, value in overrides:
        out = set_path(out, path, value)
    return out


def jittered(data: Mapping[str, Any], seed: int, jitter_m: float, jitter_rad: float) -> dict[str, Any]:
    """Each UAV's start moved by up to ``jitter_m`` in x and in y and turned by up to ``jitter_rad`` (uniform,
    drawn from the seed alone: the same seed moves the UAVs alike in every cell, so cells differ by what they
    vary). No jitter leaves the tree as it is, to the bit."""
    uavs = data.get("uavs")
    if (jitter_m == 0 and jitter_rad == 0) or not isinstance(uavs, list):
        return dict(data)
    rng = np.random.default_rng([seed, _JITTER_STREAM])
    moved = []
    for u in uavs:
        dx, dy, dh = rng.uniform(-1.0, 1.0, 3)
        if not isinstance(u, dict):
            moved.append(u)
            continue
        v = dict(u)
        if jitter_m and isinstance(v.get("x"), int | float) and isinstance(v.get("y"), int | float):
            v["x"] = float(v["x"]) + jitter_m * float(dx)
            v["y"] = float(v["y"]) + jitter_m * float(dy)
        if jitter_rad:
            v["heading_rad"] = float(v.get("heading_rad", 0.0)) + jitter_rad * float(dh)
        moved.append(v)
    return {**data, "uavs": moved}


def mission_data(
    base: Mapping[str, Any],
    run: RunSpec,
    jitter_m: float,
    jitter_rad: float,
    listed: Callable[[Mapping[str, Any]], list[dict[str, Any]]] | None = None,
) -> dict[str, Any]:
    """The mission tree a run flies: the cell's overrides, the run's seed as ``faults.seed``, the jitter. A start
    the mission generates (``uavs: {count: N}``) is jittered as the list ``listed`` makes of it (the mission
    loader's: only it knows the borders the UAVs are placed between), and the run's mission lists it."""
    data = with_overrides(base, run.cell.mission_overrides)
    data = set_path(data, SEED_PATH, run.seed)
    if (jitter_m or jitter_rad) and isinstance(data.get("uavs"), dict) and listed is not None:
        data["uavs"] = listed(data)
    return jittered(data, run.seed, jitter_m, jitter_rad)

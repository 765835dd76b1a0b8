"""The events a controller reports on its stdout, one JSON object a line, as typed values.

A controller writes every event as ``{"event": KIND, "uav": N, ...}``; `swarm run`'s runner keeps them all
in the run's ``controller-N.jsonl`` and acts on the kinds below, each a dataclass with the JSON form it is read
from (:func:`parse`) and written as (:meth:`Event.as_json`). A line that is not an object, an unknown kind, or
a known kind whose fields are missing or of the wrong type is no event (None): a controller's report never
crashes the runner. The other kinds (``connected``, ``outside``, ``relinked``, ``setpoint_timeout``, ...) are
for the log and for people reading it.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from typing import Any, ClassVar

# The reasons a vehicle is taken from its controller (swarm.mavlink.takeover), as the controllers report them.
LOST_KINDS = ("pilot_takeover", "disarmed")
# What a lost vehicle's report carries into result.json's lost_vehicles.
LOST_FIELDS = ("mode", "armed", "step", "time_s", "x", "y", "north", "east", "alt_m", "text")


@dataclass(frozen=True)
class Event:
    kind: ClassVar[str]
    uav: int

    def as_json(self) -> str:
        return json.dumps({"event": self.kind, **asdict(self)})


@dataclass(frozen=True)
class PhaseChanged(Event):
    kind: ClassVar[str] = "phase"
    phase: str


@dataclass(frozen=True)
class LawStarted(Event):
    kind: ClassVar[str] = "law_start"
    step: int
    time_ms: int = 0  # the autopilot's time of the law's first step
    wall_time: float = math.nan


@dataclass(frozen=True)
class Progress(Event):
    kind: ClassVar[str] = "progress"
    flown: int = 0
    x: float = math.nan


@dataclass(frozen=True)
class Done(Event):
    kind: ClassVar[str] = "done"
    flown: int = 0
    counts: dict[str, int] = field(default_factory=dict)
    timing: dict[str, Any] | None = None
    safety: dict[str, Any] | None = None
    rejected: dict[str, dict[str, int]] | None = None
    virtual_borders: list[Any] | None = None


@dataclass(frozen=True)
class VehicleLost(Event):
    kind: ClassVar[str] = "vehicle_lost"  # written as its reason (one of LOST_KINDS)
    reason: str
    details: dict[str, Any] = field(default_factory=dict)

    def as_json(self) -> str:
        return json.dumps({"event": self.reason, "uav": self.uav, **self.details})


@dataclass(frozen=True)
class MainHeading(Event):
    kind: ClassVar[str] = "main_heading"
    epoch: int
    step: int
    heading_rad: float
    proposer: int = 0


@dataclass(frozen=True)
class PlanLawOn(Event):
    kind: ClassVar[str] = "plan_law_on"
    step: int


@dataclass(frozen=True)
class Failed(Event):
    kind: ClassVar[str] = "error"
    reason: str


def _int(ev: Mapping[str, Any], key: str, default: int | None = None) -> int:
    value = ev.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError(key)
    return int(value)


def _float(ev: Mapping[str, Any], key: str, default: float | None = None) -> float:
    value = ev.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(key)
    return float(value)


def _dict(value: object) -> dict[str, Any] | None:
    return value if isinstance(value, dict) else None


def _counts(value: object) -> dict[str, int]:
    if not isinstance(value, dict):
        return {}
    return {str(k): int(n) for k, n in value.items() if isinstance(n, int) and not isinstance(n, bool)}


def _from(ev: Mapping[str, Any]) -> Event | None:
    kind, uav = ev.get("event"), _int(ev, "uav", 0)
    if kind == PhaseChanged.kind:
        return PhaseChanged(uav, str(ev.get("phase")))
    if kind == LawStarted.kind:
        return LawStarted(uav, _int(ev, "step"), _int(ev, "time_ms", 0), _float(ev, "wall_time", math.nan))
    if kind == Progress.kind:
        return Progress(uav, _int(ev, "flown", 0), _float(ev, "x", math.nan))
    if kind == Done.kind:
        rejected = ev.get("rejected")
        walls = ev.get("virtual_borders")
        refused = (
            {str(k): _counts(v) for k, v in rejected.items() if isinstance(v, dict)}
            if isinstance(rejected, dict)
            else {}
        )
        return Done(
            uav,
            _int(ev, "flown", 0),
            _counts(ev.get("counts")),
            _dict(ev.get("timing")),
            _dict(ev.get("safety")),
            refused,
            walls if isinstance(walls, list) else None,
        )
    if kind in LOST_KINDS:
        return VehicleLost(uav, str(kind), {k: ev[k] for k in LOST_FIELDS if k in ev})
    if kind == MainHeading.kind:
        return MainHeading(uav, _int(ev, "epoch"), _int(ev, "step"), _float(ev, "heading_rad"), _int(ev, "proposer", 0))
    if kind == PlanLawOn.kind:
        return PlanLawOn(uav, _int(ev, "step"))
    if kind == Failed.kind:
        return Failed(uav, str(ev.get("reason")))
    return None


def parse(line: str) -> Event | None:
    """The event of one line of a controller's stdout, or None (not JSON, not an object, a kind the runner does
    not act on, or fields missing or of the wrong type)."""
    try:
        ev = json.loads(line)
    except (json.JSONDecodeError, RecursionError):
        return None
    if not isinstance(ev, dict):
        return None
    try:
        return _from(ev)
    except (ValueError, TypeError, OverflowError):
        return None

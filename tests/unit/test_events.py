"""The controllers' events as typed values (swarm/node/events.py)."""

from __future__ import annotations

import json
import math

import pytest

from swarm.node import events


def test_each_kind_the_runner_acts_on_is_typed() -> None:
    assert events.parse('{"event": "phase", "uav": 3, "phase": "hover"}') == events.PhaseChanged(3, "hover")
    got = events.parse('{"event": "law_start", "uav": 2, "step": 41, "time_ms": 20500, "wall_time": 1.5}')
    assert got == events.LawStarted(2, 41, 20500, 1.5)
    prog = events.parse('{"event": "progress", "uav": 1, "flown": 20, "x": 12.5}')
    assert prog == events.Progress(1, 20, 12.5)
    done = events.parse(
        json.dumps(
            {
                "event": "done",
                "uav": 4,
                "flown": 500,
                "counts": {"guarded": 3, "bad": "x"},
                "timing": {"clock": "lockstep"},
                "rejected": {"peer": {"stale": 2}},
            }
        )
    )
    assert isinstance(done, events.Done)
    assert done.counts == {"guarded": 3} and done.rejected == {"peer": {"stale": 2}} and done.safety is None
    lost = events.parse('{"event": "pilot_takeover", "uav": 5, "mode": "LOITER", "x": 3.0, "noise": 1}')
    assert lost == events.VehicleLost(5, "pilot_takeover", {"mode": "LOITER", "x": 3.0})
    head = events.parse('{"event": "main_heading", "uav": 1, "epoch": 2, "step": 90, "heading_rad": 0.7}')
    assert head == events.MainHeading(1, 2, 90, 0.7, 0)
    assert events.parse('{"event": "plan_law_on", "uav": 6, "step": 12}') == events.PlanLawOn(6, 12)
    assert events.parse('{"event": "error", "uav": 2, "reason": "no heartbeat"}') == events.Failed(2, "no heartbeat")


@pytest.mark.parametrize(
    "line",
    [
        "",
        "not json",
        "[1, 2]",
        '{"event": "connected", "uav": 1}',  # logged only
        '{"event": "law_start", "uav": 1}',  # no step
        '{"event": "law_start", "uav": 1, "step": "soon"}',
        '{"event": "main_heading", "uav": 1, "epoch": 2, "step": 3, "heading_rad": null}',
        '{"event": "phase", "uav": "two", "phase": "hover"}',
        '{"event": "progress", "uav": 1, "flown": true}',
        "[" * 100000,
    ],
)
def test_what_is_no_event_is_none(line: str) -> None:
    assert events.parse(line) is None


def test_the_json_form_reads_back() -> None:
    for ev in (
        events.PhaseChanged(1, "flying"),
        events.LawStarted(2, 10, 5000, 3.25),
        events.Progress(3, 7, -1.5),
        events.Done(4, 500, {"guarded": 1}, {"clock": "wall"}, None, {"mavlink": {}}, []),
        events.VehicleLost(5, "disarmed", {"armed": False}),
        events.MainHeading(6, 1, 40, -0.5, 2),
        events.PlanLawOn(1, 3),
        events.Failed(2, "x"),
    ):
        assert events.parse(ev.as_json()) == ev
    nan = events.parse(events.Progress(1, 0).as_json())
    assert isinstance(nan, events.Progress) and math.isnan(nan.x)

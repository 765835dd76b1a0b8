"""Mission keys of issue 5: plan (main headings, virtual borders, law start, guard), baseline, coverage."""

from __future__ import annotations

import math
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm.core.heading import HeadingMode
from swarm.core.metrics import CoverageOf
from swarm.core.plan import LawStart
from swarm.mission import loader as mission
from swarm.mission.loader import Formation
from tests.unit.test_mission import error_of, variant

SCHEDULE = {
    "mode": "schedule",
    "schedule": [{"at": [110, 0], "heading_deg": 90}, {"at": [0, 38], "heading_deg": 180}],
    "slew_deg": 5,
}


def test_a_schedule_of_main_headings() -> None:
    m = mission.from_dict(variant({"plan": {"main_heading": SCHEDULE, "border_guard_m": 1.5}}))
    h = m.plan.heading
    assert h.mode is HeadingMode.SCHEDULE and len(h.schedule) == 2
    assert (h.schedule[1].at_x_m, h.schedule[1].at_y_m) == (0.0, 38.0)
    assert h.schedule[1].heading_rad == pytest.approx(math.pi)
    assert h.slew_rad == pytest.approx(math.radians(5))
    assert m.plan.border_guard_m == 1.5 and not m.plan.plain


def test_automatic_main_headings_with_their_settings() -> None:
    auto = {"mode": "auto", "auto": {"turn_threshold_deg": 30, "confirm_steps": 3, "reverse_after_steps": 99}}
    h = mission.from_dict(variant({"plan": {"main_heading": auto}})).plan.heading
    assert h.mode is HeadingMode.AUTO and h.confirm_steps == 3 and h.reverse_after_steps == 99
    assert h.turn_threshold_rad == pytest.approx(math.radians(30))


def test_virtual_borders_built_or_designed() -> None:
    built = {"offset_m": 15, "count": 2, "lag_m": 12}
    m = mission.from_dict(variant({"plan": {"virtual_borders": built, "law_start": "lower_senses_border"}}))
    v = m.plan.virtual
    assert v is not None and v.built and v.offset_m == 15 and v.count == 2 and v.lag_m == 12
    assert v.setback_m == 7.5  # the default: half a lane
    assert m.plan.law_start is LawStart.LOWER_SENSES_BORDER
    folded = [[[0, 0], [100, 0], [101, 1], [0, 2]], [[0, 20], [50, 20]]]
    d = mission.from_dict(variant({"plan": {"virtual_borders": {"designed": folded}}})).plan
    assert d.virtual is not None and not d.virtual.built and d.virtual_count == 2
    assert d.virtual.designed[0].points[2] == (101.0, 1.0)


def test_baseline_and_coverage_keys() -> None:
    m = mission.from_dict(variant({"baseline": {"formation": "parallel_lines"}, "coverage_to_x": 250}))
    assert m.baseline is not None and m.baseline.formation is Formation.PARALLEL_LINES
    assert m.baseline.speed_m_s == m.law.cruise_speed_x_m_s
    assert m.coverage_to_x_m == 250 and m.coverage_of is CoverageOf.VALLEY


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        ({"plan": {"main_heading": {"mode": "sideways"}}}, "plan.main_heading.mode: expected one of 'fixed'"),
        ({"plan": {"main_heading": {"mode": "schedule"}}}, "plan.main_heading.schedule: expected a list"),
        (
            {"plan": {"main_heading": {"mode": "schedule", "schedule": [{"at": [1], "heading_deg": 9}]}}},
            "plan.main_heading.schedule[0].at: expected a point [x, y]",
        ),
        (
            {"plan": {"main_heading": {"mode": "schedule", "schedule": [{"at": [1, 2], "heading": 9}]}}},
            "plan.main_heading.schedule[0].heading_deg: missing",
        ),
        ({"plan": {"main_heading": {"mode": "auto", "slew_deg": 60}}}, "plan.main_heading.slew_deg: expected a turn"),
        ({"plan": {"main_heading": {"mode": "fixed", "auto": {"confirm_steps": 2}}}}, "plan.main_heading.auto:"),
        (
            {"plan": {"main_heading": {"mode": "auto", "auto": {"confirm_steps": 1.5}}}},
            "plan.main_heading.auto.confirm_steps: expected a whole number",
        ),
        ({"plan": {"virtual_borders": {"count": 2}}}, "plan.virtual_borders.offset_m: missing"),
        ({"plan": {"virtual_borders": {"offset_m": 15, "count": 0}}}, "plan.virtual_borders.count: expected a whole"),
        (
            {"plan": {"virtual_borders": {"designed": [[[0, 0], [1, 1]]], "offset_m": 3}}},
            "plan.virtual_borders.offset_m: expected nothing beside 'designed'",
        ),
        ({"plan": {"virtual_borders": {"designed": [[[0, 0]]]}}}, "plan.virtual_borders.designed[0]: expected at"),
        ({"plan": {"law_start": "later"}}, "plan.law_start: expected one of"),
        ({"plan": {"border_guard_m": -1}}, "plan.border_guard_m: expected a positive"),
        ({"plan": {"colour": "blue"}}, "plan.colour: unknown key"),
        ({"baseline": {"formation": "wedge"}}, "baseline.formation: expected one of 'parallel_lines'"),
        ({"baseline": {"speed": 9}}, "baseline.speed: expected a speed in [speed_min, speed_max]"),
        (
            {"baseline": {"formation": "parallel_lines"}, "plan": {"border_guard_m": 1}},
            "baseline: expected no plan beside it",
        ),
        ({"coverage_of": "sweep_range"}, "coverage_of: expected 'valley' (a sweep range needs"),
        ({"coverage_to_x": -3}, "coverage_to_x: expected an x > coverage_from_x"),
    ],
)
def test_bad_plan_keys_name_the_key_path_and_what_was_expected(edit: dict[str, object], message: str) -> None:
    assert error_of(variant(edit)).startswith(f"m.yaml: {message}")


@settings(max_examples=200, deadline=None)
@given(
    st.sampled_from(["plan", "plan.main_heading", "plan.virtual_borders", "baseline", "plan.main_heading.schedule"]),
    st.recursive(
        st.one_of(st.none(), st.booleans(), st.integers(-3, 200), st.floats(allow_nan=True), st.text(max_size=8)),
        lambda c: (
            st.lists(c, max_size=3) | st.dictionaries(st.sampled_from(["mode", "at", "offset_m", "x"]), c, max_size=3)
        ),
        max_leaves=6,
    ),
)
def test_mutated_plans_fail_cleanly(key: str, value: object) -> None:
    base = variant({"plan": {"main_heading": dict(SCHEDULE), "virtual_borders": {"offset_m": 15}}})
    *parents, last = key.split(".")
    node: Any = base
    for p in parents:
        node = node[p]
    node[last] = value
    try:
        mission.from_dict(base, "mut.yaml")
    except mission.MissionError as exc:
        assert str(exc).startswith("mut.yaml: ")

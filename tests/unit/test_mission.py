from __future__ import annotations

import copy
import math
from pathlib import Path

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm.core.geometry import FunctionBorder, OffsetBorder, PolylineBorder
from swarm.core.law import CruiseDirection, OwnBorderTerm, Timing
from swarm.mission import loader as mission
from tests.conftest import MISSIONS

BASE = yaml.safe_load((MISSIONS / "regular.yaml").read_text())


def variant(edit: dict[str, object] | None = None, drop: str | None = None) -> dict[str, object]:
    """A copy of the regular mission with dotted keys set (or one dropped)."""
    d = copy.deepcopy(BASE)
    for dotted, value in (edit or {}).items():
        *parents, last = dotted.split(".")
        node = d
        for p in parents:
            node = node[int(p)] if isinstance(node, list) else node[p]
        if isinstance(node, list):
            node[int(last)] = value
        else:
            node[last] = value
    if drop:
        *parents, last = drop.split(".")
        node = d
        for p in parents:
            node = node[p]
        del node[last]
    return d


def error_of(data: object) -> str:
    with pytest.raises(mission.MissionError) as info:
        mission.from_dict(data, "m.yaml")
    return str(info.value)


@pytest.mark.parametrize("path", sorted(MISSIONS.glob("*.yaml")), ids=lambda p: p.name)
def test_every_shipped_mission_loads_and_is_documented(path: Path) -> None:
    m = mission.load(path)
    assert m.n >= 2 and m.steps > 0
    assert path.read_text().startswith("#"), "each mission is documented at its top"


def test_regular_mission_has_the_papers_numbers(regular: mission.Mission) -> None:
    assert regular.n == 6
    assert (regular.coverage_radius_m, regular.sensing_radius_m, regular.safety_radius_m) == (7, 7, 1)
    assert regular.law.spacing_m == 5 and regular.period_s == 0.5 and regular.steps == 500
    assert isinstance(regular.valley.upper, FunctionBorder)
    assert regular.law.timing is Timing.IMMEDIATE
    assert regular.law.own_border_term is OwnBorderTerm.SPRING
    assert regular.law.cruise_direction is CruiseDirection.HEADING
    assert regular.law.spacing_factor == pytest.approx(1 / math.sqrt(2))
    assert math.isinf(regular.sync_range_m)


@pytest.mark.parametrize(
    ("data", "expected"),
    [
        (variant({"law.spacing_m": 5}), "m.yaml: law.spacing_m: unknown key"),
        (variant(drop="law.period_s"), "m.yaml: law.period_s: missing"),
        (
            variant({"law.speed_max": "fast"}),
            "m.yaml: law.speed_max: expected a speed > speed_min (0.5), got the string 'fast'",
        ),
        (variant({"law.speed_max": 0.2}), "law.speed_max: expected a speed > speed_min"),
        (
            variant({"law.sensing_radius": -1}),
            "law.sensing_radius: expected a positive number, got the number -1",
        ),
        (variant({"law.max_turn_rad": 2}), "law.max_turn_rad: expected an angle in (0, pi/2)"),
        (variant({"law.timing": "late"}), "law.timing: expected one of 'immediate', 'delayed'"),
        (variant({"law.repulsion_radius": 8}), "law.repulsion_radius: expected r_m below sensing_radius"),
        (variant({"valley.upper": "__import__('os')"}), "valley.upper: expected an expression in x"),
        (variant({"valley.upper": "15*cos(0.04*y)"}), "unknown name 'y'"),
        (variant({"valley.lower": [[0, 1]]}), "valley.lower: expected at least 2 [x, y] points"),
        (
            variant({"valley.lower": [[0, 1], [1, "a"]]}),
            "valley.lower[1]: expected a point [x, y] of two numbers",
        ),
        (
            variant({"valley.lower": {"offset_from": "lower", "offset_m": 3}}),
            "valley.lower.offset_from: expected the other border",
        ),
        (
            variant({"valley.lower": 7}),
            "valley.lower: expected an expression string, a list of [x, y] points",
        ),
        (variant({"uavs": []}), "uavs: expected a list of 2 to"),
        (variant({"uavs.0.speed": None}), "uavs[0].speed: expected a speed >= 0, got nothing (null)"),
        (variant({"uavs.2.z": 1}), "uavs[2].z: unknown key"),
        (variant({"type": "other"}), "type: expected 'valley-sweep-mission', got the string 'other'"),
        (variant({"version": 2}), "version: expected 1, got the number 2"),
        (variant({"version": True}), "version: expected 1, got a boolean"),
        (variant({"duration_s": float("nan")}), "duration_s: expected a positive number"),
        (variant({"colour": "red"}), "m.yaml: colour: unknown key"),
        (
            variant({"safety": {"setpoint_timeout_s": "soon"}}),
            "m.yaml: safety.setpoint_timeout_s: expected keep, auto, or seconds in [0.1, 60]",
        ),
        (variant({"safety": {"setpoint_timeout_s": 0.0}}), "safety.setpoint_timeout_s: expected keep, auto, or"),
        ([1, 2], "m.yaml: (top level): expected a mapping of keys, got a list"),
        (variant({"law": 3}), "m.yaml: law: expected a mapping of keys, got the number 3"),
    ],
)
def test_errors_name_the_file_the_key_and_what_was_expected(data: object, expected: str) -> None:
    assert expected in error_of(data)


def test_broken_yaml_says_where(tmp_path: Path) -> None:
    bad = tmp_path / "broken.yaml"
    bad.write_text("type: valley-sweep-mission\nversion: 1\nname: [unclosed\n")
    with pytest.raises(mission.MissionError, match=r"broken.yaml: not valid YAML at line \d+, column \d+"):
        mission.load(bad)


def test_missing_and_binary_files(tmp_path: Path) -> None:
    with pytest.raises(mission.MissionError, match=r"nope\.yaml: cannot read"):
        mission.load(tmp_path / "nope.yaml")
    blob = tmp_path / "blob.yaml"
    blob.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(mission.MissionError, match=r"blob\.yaml: not UTF-8"):
        mission.load(blob)


def test_sampled_and_offset_borders_and_options() -> None:
    m = mission.from_dict(
        variant(
            {
                "valley.upper": {"offset_from": "lower", "offset_m": 14},
                "valley.lower": [[-10, -8], [400, -8]],
                "law.timing": "delayed",
                "law.own_border_term": "literal",
                "law.cruise_direction": "valley_x",
                "law.spacing_factor": 1.0,
                "law.sync_range": 20,
            }
        )
    )
    assert isinstance(m.valley.lower, PolylineBorder)
    assert isinstance(m.valley.upper, OffsetBorder) and m.valley.upper.offset_m == 14
    assert m.law.timing is Timing.DELAYED and m.law.own_border_term is OwnBorderTerm.LITERAL
    assert m.law.cruise_direction is CruiseDirection.VALLEY_X and m.law.spacing_factor == 1.0
    assert m.sync_range_m == 20


def test_coverage_from_x_defaults_to_the_largest_initial_x() -> None:
    m = mission.from_dict(variant(drop="coverage_from_x"))
    assert m.coverage_from_x_m == 0.0


def test_assumptions_of_the_regular_mission(regular: mission.Mission) -> None:
    checks = {c.name: c for c in mission.check_assumptions(regular)}
    assert checks["2"].holds is False  # the paper's own valley is too wide for 6 UAVs
    assert "n = 6" in checks["2"].detail
    assert checks["6"].holds and "M = 0.600" in checks["6"].detail
    assert checks["9"].holds and checks["10"].holds
    # (16): 5 - 1.6 * 2.5 * 0.5 / sqrt(1.36) = 3.285
    assert "= 3.285" in checks["10"].detail


def test_assumption_2_holds_for_enough_uavs() -> None:
    uavs = [{"x": 0, "y": 23.5 - 2.2 * i, "heading_rad": 0, "speed": 0.5} for i in range(12)]
    m = mission.from_dict(variant({"uavs": uavs}))
    assert {c.name: c.holds for c in mission.check_assumptions(m)}["2"] is True


@settings(max_examples=300, deadline=None)
@given(st.text(max_size=300))
def test_any_text_is_a_mission_or_a_mission_error(text: str) -> None:
    try:
        mission.loads(text, "fuzz.yaml")
    except mission.MissionError as exc:
        assert str(exc).startswith("fuzz.yaml: ")


leaf = st.one_of(st.none(), st.booleans(), st.integers(-10, 10), st.floats(allow_nan=True), st.text(max_size=8))


@settings(max_examples=300, deadline=None)
@given(
    st.sampled_from(["law", "valley", "uavs", "sensing", "duration_s", "name", "valley.upper", "uavs.0"]),
    st.recursive(
        leaf,
        lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=5), c, max_size=3),
        max_leaves=6,
    ),
)
def test_mutated_missions_fail_cleanly(key: str, value: object) -> None:
    try:
        mission.from_dict(variant({key: value}), "mut.yaml")
    except mission.MissionError as exc:
        assert str(exc).startswith("mut.yaml: ")


def test_faults_section() -> None:
    m = mission.from_dict(variant({"faults": {"seed": 4, "peer": {"loss": 0.3, "delay_s": 0.25, "jitter_s": 0.1}}}))
    assert m.fault_seed == 4 and m.peer_faults is not None
    assert (m.peer_faults.loss, m.peer_faults.delay_s, m.peer_faults.period_s) == (0.3, 0.25, 0.5)
    assert mission.from_dict(variant({"faults": {"peer": {}}})).peer_faults is None
    assert "faults.peer.loss: expected a probability in [0, 1]" in error_of(variant({"faults": {"peer": {"loss": 2}}}))
    assert "faults.peer.lag: unknown key" in error_of(variant({"faults": {"peer": {"lag": 2}}}))


def test_faults_mavlink_section() -> None:
    m = mission.from_dict(variant({"faults": {"mavlink": {"loss": 0.1, "burst_s": 1, "uavs": [3, 1]}}}))
    assert m.mavlink_faults is not None and (m.mavlink_faults.loss, m.mavlink_faults.burst_s) == (0.1, 1.0)
    assert m.mavlink_fault_uavs == (1, 3) and m.peer_faults is None
    assert mission.from_dict(variant({"faults": {"mavlink": {"delay_s": 0.25}}})).mavlink_fault_uavs == ()
    assert mission.from_dict(variant({"faults": {"mavlink": {}}})).mavlink_faults is None
    assert "faults.mavlink.uavs: expected a list of UAV numbers from 1 to 6" in error_of(
        variant({"faults": {"mavlink": {"loss": 0.1, "uavs": [7]}}})
    )
    assert "faults.mavlink.loss: expected a probability" in error_of(variant({"faults": {"mavlink": {"loss": -1}}}))
    assert "faults.mavlink.lag: unknown key" in error_of(variant({"faults": {"mavlink": {"lag": 2}}}))


def test_reverse_deadband_is_a_law_option() -> None:
    assert mission.from_dict(variant({"law.reverse_deadband_rad": 0.0})).law.reverse_deadband_rad == 0.0
    assert "law.reverse_deadband_rad: expected an angle" in error_of(variant({"law.reverse_deadband_rad": 2}))


def test_the_setpoint_timeout_is_kept_unless_set() -> None:
    assert mission.from_dict(variant(), "m.yaml").safety.setpoint_timeout == "keep"
    for value in ("keep", "auto", 1.0, 5):
        assert (
            mission.from_dict(variant({"safety": {"setpoint_timeout_s": value}}), "m.yaml").safety.setpoint_timeout
            == value
        )

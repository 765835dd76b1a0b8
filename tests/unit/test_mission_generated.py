"""What missions can say for studies: a generated start (``uavs: {count, layout}``) and named parameters in the
border expressions (``valley.params``)."""

from __future__ import annotations

import numpy as np
import pytest

from swarm.core import expr
from swarm.mission import loader as mission
from swarm.run import sim
from tests.conftest import MISSIONS

REGULAR = (MISSIONS / "regular.yaml").read_text()
UAV_LINES = "".join(line + "\n" for line in REGULAR.splitlines() if line.startswith("  - {x:"))


def short(text: str) -> str:
    return text.replace("duration_s: 250", "duration_s: 30")


def test_named_parameters_fly_as_the_numbers_written_in_their_place() -> None:
    named = REGULAR.replace(
        'upper: "15*cos(0.04*x) + 12"', 'params: {a: 15, k: 0.04, c: 12}\n  upper: "a*cos(k*x) + c"'
    )
    assert named != REGULAR
    a = sim.run(mission.loads(short(REGULAR), "regular.yaml")).trajectory
    b = sim.run(mission.loads(short(named), "named.yaml")).trajectory
    assert np.array_equal(a.x_m, b.x_m) and np.array_equal(a.y_m, b.y_m)


@pytest.mark.parametrize(
    ("params", "says"),
    [
        ("{x: 1}", "valley.params.x: expected a name other than"),
        ("{cos: 1}", "valley.params.cos: expected a name other than"),
        ("{a: fast}", "valley.params.a: expected a finite number"),
        ("{a: .inf}", "valley.params.a: expected a finite number"),
        ("[1]", "valley.params: expected a mapping"),
    ],
)
def test_bad_parameters_are_refused(params: str, says: str) -> None:
    text = REGULAR.replace('upper: "15*cos', f'params: {params}\n  upper: "15*cos')
    with pytest.raises(mission.MissionError, match=r"^p\.yaml: ") as exc:
        mission.loads(text, "p.yaml")
    assert says in str(exc.value)


def test_an_unknown_name_names_the_parameters() -> None:
    text = REGULAR.replace('upper: "15*cos(0.04*x) + 12"', 'params: {a: 15}\n  upper: "a*cos(k*x) + 12"')
    with pytest.raises(mission.MissionError, match=r"unknown name 'k' \(only x, pi, e, a\)"):
        mission.loads(text, "p.yaml")
    assert expr.parameter_problem("w", 3) is None and expr.parameter_problem("_w", 3) is not None


def test_a_generated_zigzag_is_the_regular_missions_start_within_millimetres() -> None:
    given = mission.loads(REGULAR, "regular.yaml")
    made = mission.loads(REGULAR.replace(UAV_LINES, "").replace("uavs:", "uavs: {count: 6}"), "made.yaml")
    assert made.n == 6
    for g, m in zip(given.uavs, made.uavs, strict=True):
        assert (m.x_m, m.heading_rad, m.speed_m_s) == (g.x_m, g.heading_rad, g.speed_m_s)
        assert abs(m.y_m - g.y_m) < 0.04


def test_layouts() -> None:
    assert mission.layout(3, mission.Layout.LINE, 2.0, 10.0, -10.0, 1.0, 5.0) == [(2.0, 9.0), (2.0, 0.0), (2.0, -9.0)]
    zig = mission.layout(4, mission.Layout.ZIGZAG, 0.0, 10.0, -5.0, 2.0, 3.0)
    assert [p[0] for p in zig] == [0.0, -3.0, 0.0, -3.0]
    assert zig[0][1] == 8.0 and zig[-1][1] == -3.0


@pytest.mark.parametrize(
    ("spec", "says"),
    [
        ("{count: 1}", "uavs.count: expected a whole number from 2"),
        ("{count: 6, layout: ring}", "uavs.layout: expected one of 'zigzag', 'line'"),
        ("{count: 6, margin_m: 17}", "uavs.margin_m: expected margins that leave room across the entrance"),
        ("{count: 6, spacing: 3}", "uavs.spacing: unknown key"),
    ],
)
def test_bad_generated_starts_are_refused(spec: str, says: str) -> None:
    with pytest.raises(mission.MissionError) as exc:
        mission.loads(REGULAR.replace(UAV_LINES, "").replace("uavs:", f"uavs: {spec}"), "g.yaml")
    assert says in str(exc.value)

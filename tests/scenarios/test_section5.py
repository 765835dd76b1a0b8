"""The other simulations of the paper's section 5 (issue 5), on the in-process engine: the U-shaped
valley (both heading modes), too few UAVs (one and several virtual borders), the line-sweep comparison
and the fixed-formation baseline. The thresholds are the issue's."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from swarm.core import metrics
from swarm.core.geometry import wrap
from swarm.core.heading import HeadingMode
from swarm.core.plan import LawStart
from swarm.mission import loader as mission
from swarm.run import sim
from tests.conftest import MISSIONS

# One worker for the module: flown() keeps each mission's flight for the tests after it.
pytestmark = [pytest.mark.scenario, pytest.mark.xdist_group(__name__)]


@dataclass(frozen=True)
class Flown:
    mission: mission.Mission
    run: sim.SimRun
    result: dict[str, object]


_CACHE: dict[str, Flown] = {}


def flown(name: str) -> Flown:
    """Each mission flown once per test session."""
    if name not in _CACHE:
        m = mission.load(MISSIONS / f"{name}.yaml")
        run = sim.run(m)
        start = None
        if run.plan_log is not None and m.plan.law_start is not LawStart.AT_ONCE:
            start = run.plan_log.law_start_step
        _CACHE[name] = Flown(m, run, metrics.evaluate(run.trajectory, m.task, law_start_step=start))
    return _CACHE[name]


def turns_within_the_limit(f: Flown) -> None:
    """Model (3)'s turn limit (4) holds at every step the law flew, main-heading changes included."""
    traj = f.run.trajectory
    turn = np.abs(wrap(np.diff(traj.heading_rad, axis=0)))
    assert turn.max() <= f.mission.law.max_turn_rad + 1e-9


# -- U-shaped valley (special case 1) ----------------------------------------------------------------


@pytest.mark.parametrize("name", ["u_valley", "u_valley_auto"])
def test_u_valley_is_covered_without_a_collision(name: str) -> None:
    f = flown(name)
    res = f.result
    assert f.run.ended == "completed"
    assert res["collisions"] == 0 and float(str(res["min_border_distance"])) > f.mission.safety_radius_m
    assert float(str(res["coverage"])) >= 0.95  # the paper leaves corner tips and the widest end
    turns_within_the_limit(f)


@pytest.mark.parametrize("name", ["u_valley", "u_valley_auto"])
def test_u_valley_the_swarm_turns_round_and_reaches_the_end(name: str) -> None:
    f = flown(name)
    traj, log = f.run.trajectory, f.run.plan_log
    assert log is not None
    changes = sim.heading_changes(f.run)
    assert len(changes) >= 2
    # The way out runs east, the way back west: the main heading turned by 180 degrees.
    assert abs(wrap(np.array(log.agreed_rad[-1] - f.mission.plan.heading.initial_rad))).min() == pytest.approx(
        math.pi, abs=math.radians(10)
    )
    # Every UAV ends on the way back, past the stretch where coverage is measured, inside the valley.
    hill_top = max(p[1] for p in f.mission.valley.upper.points)
    assert np.all(traj.x_m[-1] < f.mission.coverage_from_x_m)
    assert np.all(traj.y_m[-1] > hill_top - 2 * f.mission.sensing_radius_m)
    assert np.all(f.mission.valley.contains(traj.x_m[-1], traj.y_m[-1]))


def test_u_valley_auto_needs_no_schedule() -> None:
    f = flown("u_valley_auto")
    assert f.mission.plan.heading.mode is HeadingMode.AUTO and f.mission.plan.heading.schedule == ()
    # The proposals came from the UAVs that follow the borders.
    assert {c.proposer_uav for c in sim.heading_changes(f.run)} <= {1, f.mission.n}


# -- Too few UAVs (special case 2) -------------------------------------------------------------------


def test_too_few_uavs_cover_the_whole_valley_with_one_virtual_border() -> None:
    f = flown("too_few")
    res = f.result
    checks = {c.name: c for c in mission.check_assumptions(f.mission)}
    assert checks["2"].holds is False  # `swarm check` says so
    widths = mission.valley_widths(f.mission)
    assert widths is not None
    # Assumption 2: n > (W_1 - R_s) / R_m + 1; the valley needs 6 UAVs and has 4.
    needed = math.floor((widths[0] - f.mission.sensing_radius_m) / f.mission.law.spacing_m + 1) + 1
    assert (needed, f.mission.n) == (6, 4)
    assert f.run.plan_log is not None and len(f.run.plan_log.virtual_borders) == 1
    assert res["collisions"] == 0
    assert float(str(res["coverage"])) >= 0.98
    # The whole valley: from coverage_from_x to its end wall.
    end_wall = max(p[0] for p in f.mission.valley.lower.points)
    assert res["coverage_x"] == [f.mission.coverage_from_x_m, pytest.approx(end_wall)]
    turns_within_the_limit(f)


def test_too_few_uavs_in_a_very_wide_valley_build_several_virtual_borders() -> None:
    f = flown("too_few_wide")
    res = f.result
    assert f.run.plan_log is not None and len(f.run.plan_log.virtual_borders) == 2
    assert float(str(res["coverage"])) >= 0.95
    # Two U-turns: out, back and out again (and, once it is out again at the far end, maybe the start of a third).
    changes = sim.heading_changes(f.run)
    assert len(changes) >= 4

    def off_rad(c: sim.HeadingChange, rad: float) -> float:
        return abs(float(wrap(np.array(c.heading_rad - f.mission.plan.heading.initial_rad - rad))))

    back = next(k for k, c in enumerate(changes) if off_rad(c, math.pi) < math.radians(40))
    assert any(off_rad(c, 0.0) < math.radians(30) for c in changes[back + 1 :])


# -- Line sweep (section 5.3) -------------------------------------------------------------------------


@pytest.mark.parametrize("q", [14, 20])
def test_line_sweep_no_collision_after_the_law_starts_and_a_deployment(q: int) -> None:
    f = flown(f"linesweep_q{q}")
    res = f.result
    assert res["collisions_after_law_start"] == 0
    assert res["deployment_x"] is not None
    # The law started when UAV n first sensed the line: within R_s of it then, and not before.
    traj = f.run.trajectory
    start = int(str(res["law_start_step"]))
    line_y = float(f.mission.valley.lower.y_at(np.array([0.0]))[0])
    d = traj.y_m[:, -1] - line_y
    assert d[start - 1] > f.mission.sensing_radius_m >= d[start]


def test_line_sweep_q14_covers_the_sweep_range_after_deployment() -> None:
    res = flown("linesweep_q14").result
    assert float(str(res["coverage_after_deployment"])) >= 0.99


def test_line_sweep_a_wider_range_overlaps_less() -> None:
    """The paper's claim for q = 20: "the coverage overlaps are significantly reduced"."""
    o14 = float(str(flown("linesweep_q14").result["overlap_after_deployment"]))
    o20 = float(str(flown("linesweep_q20").result["overlap_after_deployment"]))
    assert o20 < o14


# -- The fixed-formation baseline -------------------------------------------------------------------


def test_the_fixed_formation_collides_and_leaves_gaps_where_the_law_does_not() -> None:
    ours, base = flown("regular").result, flown("baseline_regular").result
    assert ours["collisions"] == 0 and int(str(base["collisions"])) > 0
    assert float(str(base["coverage"])) < float(str(ours["coverage"]))
    assert base["uncovered_x"] and not ours["uncovered_x"]


# -- End to end: the command line and the figure ------------------------------------------------------


def test_swarm_sim_and_swarm_plot_of_the_u_valley(tmp_path: Path) -> None:
    out = tmp_path / "u"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "swarm.cli",
            "sim",
            str(MISSIONS / "u_valley.yaml"),
            "--out",
            str(out),
            "--no-recording",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert "of the valley polygon" in proc.stdout and "main heading    4 changes" in proc.stdout
    res = json.loads((out / "result.json").read_text())
    plan = json.loads((out / "plan.json").read_text())
    assert res["collisions"] == 0 and len(plan["main_heading_changes"]) == res["main_heading_changes"] == 4
    assert (out / "mission.yaml").read_text() == (MISSIONS / "u_valley.yaml").read_text()
    first = (out / "figure.png").read_bytes()
    (out / "figure.png").unlink()
    proc = subprocess.run(
        [sys.executable, "-m", "swarm.cli", "plot", str(out)], capture_output=True, text=True, timeout=300, check=False
    )
    assert proc.returncode == 0, proc.stderr
    again = (out / "figure.png").read_bytes()
    assert again[:8] == b"\x89PNG\r\n\x1a\n" and abs(len(again) - len(first)) < 0.02 * len(first)

"""Section 5 end to end (issue 5): `swarm run` of the U-shaped valley in both heading modes, too few UAVs
and the line sweep, over the autopilot stub, MAVLink and the peer network. The controllers agree on main
headings and build virtual borders from what their peers send (the STATE_PLAN messages); the flight is
judged on the stub's ground truth with the thresholds of the issue, and against the in-process engine."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from swarm.core import metrics
from swarm.core.plan import LawStart
from swarm.mission import loader as mission
from swarm.run import sim
from tests.conftest import MISSIONS

pytestmark = pytest.mark.scenario

SWARM = str(Path(sys.executable).with_name("swarm"))


def fly(name: str, out: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    proc = subprocess.run(
        [SWARM, "run", str(MISSIONS / f"{name}.yaml"), "--out", str(out), "--timeout", "240", "--no-recording"],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    res = json.loads((out / "result.json").read_text())
    assert res["ended"] == "completed", proc.stdout[-2000:] + proc.stderr[-2000:]
    return res, json.loads((out / "plan.json").read_text())


def engine(name: str) -> dict[str, Any]:
    m = mission.load(MISSIONS / f"{name}.yaml")
    run = sim.run(m)
    start = run.plan_log.law_start_step if run.plan_log and m.plan.law_start is not LawStart.AT_ONCE else None
    return {**metrics.evaluate(run.trajectory, m.task, law_start_step=start), **sim.plan_summary(run)}


@pytest.mark.parametrize("name", ["u_valley", "u_valley_auto"])
def test_u_valley_end_to_end(name: str, tmp_path: Path) -> None:
    res, plan_info = fly(name, tmp_path)
    assert res["engine"] == "mavlink" and res["collisions"] == 0
    assert float(res["coverage"]) >= 0.95
    # Round the hill and back west of the entrance: the main heading turned by 180 degrees on the way.
    assert res["final_x"][1] < 0.0
    changes = plan_info["main_heading_changes"]
    assert len(changes) >= 2 and abs(abs(changes[-1]["heading_deg"]) - 180.0) < 30.0
    ref = engine(name)
    assert abs(float(res["coverage"]) - ref["coverage"]) < 0.01
    assert (tmp_path / "figure.png").stat().st_size > 10_000


def test_too_few_uavs_end_to_end(tmp_path: Path) -> None:
    res, plan_info = fly("too_few", tmp_path)
    assert res["collisions"] == 0 and float(res["coverage"]) >= 0.98
    # UAV 1 followed a virtual border that the controllers built from what UAV 4 sensed and sent.
    (wall,) = plan_info["virtual_borders"]
    assert len(wall) > 100
    assert len(plan_info["main_heading_changes"]) >= 2 and res["final_x"][1] < 0.0


def test_line_sweep_end_to_end(tmp_path: Path) -> None:
    res, plan_info = fly("linesweep_q14", tmp_path)
    ref = engine("linesweep_q14")
    # The law switched on when UAV 6 sensed the line, within a step of the engine's start.
    assert plan_info["law_start_step"] is not None and abs(plan_info["law_start_step"] - ref["law_start_step"]) <= 2
    assert res["collisions_after_law_start"] == 0
    assert float(res["coverage_after_deployment"]) >= 0.99
    assert abs(float(res["deployment_x"]) - ref["deployment_x"]) < 5.0

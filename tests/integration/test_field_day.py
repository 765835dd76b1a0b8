"""Issue 10's "field day", end to end: the regular mission flown by `swarm run` on the wall clock at 5x with every
fault at once (MAVLink loss, delay and jitter; peer loss in bursts, delay and jitter; a steady wind across the
valley with gusts; GPS noise; the velocity loop fitted to ArduPilot; one controller killed at t = 100 s), through
the fault study's own row (tools/faults.py), so that the test and the study fly the same thing."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tools"))

import faults  # noqa: E402

from swarm.mission import loader as mission  # noqa: E402

REGULAR = ROOT / "missions" / "regular.yaml"


@pytest.mark.wall_clock
def test_the_field_day_flies_the_regular_mission_without_a_collision(tmp_path: Path) -> None:
    (row,) = faults.select_rows(faults.ROWS, ["field day"])
    run = faults.fly(row, REGULAR, seed=1, work=tmp_path, keep=None)
    r_p = mission.load(REGULAR).safety_radius_m
    assert run["status"] == "ran", run
    assert run["ended"] == "completed", run
    assert run["collisions"] == 0, run
    assert run["min_separation"] >= r_p, run
    assert run["window_coverage"] >= faults.MIN_COVERAGE, run
    assert faults.shortfalls(run, r_p) == []
    # The faults were there: the relays lost datagrams both ways, and the filter had work to do.
    assert run["relays"]["dropped_down"] > 0 and run["relays"]["dropped_up"] > 0, run
    assert (run["safety_interventions"] or 0) > 0, run

"""The paper's simulations of section 5.1, flown by the `swarm sim` command and checked against the
paper's figures (and NOTES.md's readings)."""

from __future__ import annotations

import copy
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from swarm.core import metrics
from swarm.io import results
from swarm.mission import loader as mission
from swarm.run import sim
from tests.conftest import MISSIONS

pytestmark = pytest.mark.scenario


def swarm_sim(mission_path: Path, out: Path, *flags: str) -> dict[str, object]:
    proc = subprocess.run(
        [sys.executable, "-m", "swarm.cli", "sim", str(mission_path), "--out", str(out), *flags],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert "min separation" in proc.stdout
    data: dict[str, object] = json.loads((out / "result.json").read_text())
    return data


@pytest.fixture(scope="module")
def regular_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, object], Path]:
    out = tmp_path_factory.mktemp("regular")
    return swarm_sim(MISSIONS / "regular.yaml", out), out


def test_regular_simulation_matches_the_paper(regular_run: tuple[dict[str, object], Path]) -> None:
    res, _ = regular_run
    assert res["ended"] == "completed" and res["engine"] == "sim"
    assert res["steps"] == 500
    assert res["collisions"] == 0
    assert float(res["min_separation"]) >= 1.0  # the paper: 1.13 > R_p = 1
    assert float(res["coverage"]) >= 0.999
    cov_x = res["coverage_x"]
    assert isinstance(cov_x, list) and cov_x[0] == 0 and 280 < cov_x[1] < 295
    assert 0.7 < float(res["lemma5_fraction"]) < 0.95  # NOTES.md: about 82 %
    assert float(res["wall_time_s"]) > 0


def test_regular_run_writes_its_files(regular_run: tuple[dict[str, object], Path]) -> None:
    res, out = regular_run
    traj = results.read_trajectory_csv(out / "trajectory.csv")
    assert traj.n == 6 and traj.steps == 501
    assert traj.x_m[0].tolist() == [0, -5, 0, -5, 0, -5]
    fx = res["final_x"]
    assert isinstance(fx, list)
    assert traj.x_m[-1].min() == pytest.approx(fx[0], abs=1e-5)
    assert (out / "flight.rrd").stat().st_size > 100_000
    png = (out / "figure.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000


def test_extreme_simulation_recovers_as_the_paper_says(tmp_path: Path) -> None:
    # result.json is all this reads: the 1,600 steps' figure and recording are not made (the regular run's are).
    res = swarm_sim(MISSIONS / "extreme.yaml", tmp_path, "--no-figure", "--no-recording")
    episodes = res["collision_episodes"]
    assert isinstance(episodes, list) and res["collisions"] == len(episodes) > 0
    # Collisions only while the UAVs enter the valley...
    assert max(max(e["x_m"], e["x_end_m"]) for e in episodes) < 150
    # ... and full coverage once they are deployed.
    assert res["coverage_x"] == [200.0, pytest.approx(res["final_x"][0])]
    assert float(res["coverage"]) >= 0.99
    assert float(res["final_x"][0]) > 700


def test_the_engine_is_deterministic(regular: mission.Mission) -> None:
    a, b = sim.run(regular, steps=120), sim.run(regular, steps=120)
    np.testing.assert_array_equal(a.trajectory.x_m, b.trajectory.x_m)
    np.testing.assert_array_equal(a.trajectory.heading_rad, b.trajectory.heading_rad)


def test_trajectory_follows_model_3(regular: mission.Mission) -> None:
    traj = sim.run(regular, steps=50).trajectory
    dx = np.diff(traj.x_m, axis=0)
    dy = np.diff(traj.y_m, axis=0)
    # Immediate timing: the step from k to k+1 flies the command stored at k+1.
    np.testing.assert_allclose(dx, traj.speed_m_s[1:] * 0.5 * np.cos(traj.heading_rad[1:]), atol=1e-12)
    np.testing.assert_allclose(dy, traj.speed_m_s[1:] * 0.5 * np.sin(traj.heading_rad[1:]), atol=1e-12)
    assert np.all(np.abs(np.diff(traj.heading_rad, axis=0)) <= regular.law.max_turn_rad + 1e-12)


def regular_with(*, safety_filter: bool = False, **law: object) -> mission.Mission:
    """The regular mission with other readings of the law; the law's alone (the safety filter off) unless
    ``safety_filter``: these are statements about the paper's law."""
    d = yaml.safe_load((MISSIONS / "regular.yaml").read_text())
    d = copy.deepcopy(d)
    d["law"].update(law)
    d["safety"] = {"filter": safety_filter}
    return mission.from_dict(d, "regular-variant")


def evaluate(m: mission.Mission) -> dict[str, object]:
    return metrics.evaluate(sim.run(m).trajectory, m.task)


def test_delayed_timing_crashes_the_middle_uavs_as_notes_says() -> None:
    res = evaluate(regular_with(timing="delayed"))
    assert int(res["collisions"]) > 0


def test_literal_own_border_term_drives_the_uavs_out_of_the_valley() -> None:
    res = evaluate(regular_with(own_border_term="literal"))
    outside = [e for e in res["collision_episodes"] if e["worst_m"] < 0]
    assert outside, "the literal reading pushes UAVs through their borders"


@pytest.fixture(scope="module")
def regular_evaluated(regular: mission.Mission) -> dict[str, object]:
    """The regular mission as shipped, flown once for the comparisons below."""
    return evaluate(regular)


@pytest.mark.parametrize("factor", [1.0, 1.4142135623730951, 0.5])
def test_other_spacing_factors_separate_worse(factor: float, regular_evaluated: dict[str, object]) -> None:
    best = regular_evaluated["min_separation"]
    other = evaluate(regular_with(spacing_factor=factor))["min_separation"]
    assert float(other) < float(best)


def test_sync_gain_makes_the_extreme_uavs_collide_in_the_narrow_part() -> None:
    res = evaluate(regular_with(sync_gain=0.2))
    assert int(res["collisions"]) > 0


def test_the_safety_filter_keeps_apart_what_those_readings_bring_together() -> None:
    assert int(evaluate(regular_with(sync_gain=0.2, safety_filter=True))["collisions"]) == 0
    res = evaluate(regular_with(own_border_term="literal", safety_filter=True))
    assert not [e for e in res["collision_episodes"] if e["worst_m"] < 0]


def test_cruise_along_valley_x_is_an_option_that_flies() -> None:
    res = evaluate(regular_with(cruise_direction="valley_x"))
    assert res["steps"] == 500 and float(res["final_x"][0]) > 200

"""A Rerun recording written by `swarm sim`, read back with Rerun's own reader and CLI."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rerun as rr

from swarm.mission import loader as mission
from swarm.run import record, sim
from tests.conftest import MISSIONS

PER_STEP = (
    "/uavs",
    "/uavs/coverage",
    "/uavs/trails",
    "/chain",
    "/sensed/borders",
    "/coverage/area",
    "/metrics/coverage",
)


def entities(path: Path) -> dict[str, int]:
    rows: dict[str, int] = {}
    for chunk in rr.chunk.RrdReader(path).stream().to_chunks():
        rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    return rows


def rows_by_step(path: Path, entity: str) -> dict[int, dict[str, Any]]:
    """An entity's rows by step: component name -> value (what one log call or one column row holds)."""
    out: dict[int, dict[str, Any]] = {}
    for chunk in rr.chunk.RrdReader(path).stream().to_chunks():
        if chunk.entity_path != entity:
            continue
        batch = chunk.to_record_batch()
        cols = {n: batch.column(n).to_pylist() for n in batch.schema.names if ":" in n or n == "sim_time"}
        for r, step in enumerate(batch.column("step").to_pylist()):
            out.setdefault(step, {}).update({n: v[r] for n, v in cols.items() if v[r] is not None})
    return out


def rerun_cli() -> list[str]:
    exe = shutil.which("rerun", path=str(Path(sys.executable).parent))
    return [exe] if exe else [sys.executable, "-m", "rerun"]


def test_recording_of_a_flight_reads_back(tmp_path: Path) -> None:
    m = mission.load(MISSIONS / "regular.yaml")
    traj = sim.run(m, steps=60).trajectory
    path = tmp_path / "flight.rrd"
    record.record_trajectory(m, traj, path)
    rows = entities(path)
    for name in ("/uavs", "/uavs/coverage", "/uavs/trails", "/chain", "/sensed/borders"):
        assert rows[name] == 61, name
    assert rows["/valley/upper"] == 1 and rows["/valley/lower"] == 1
    for i in range(1, 7):
        assert rows[f"/metrics/speed/{i}"] == 61 and rows[f"/metrics/heading/{i}"] == 61
    assert rows["/metrics/separation"] == 61
    steps = set()
    for chunk in rr.chunk.RrdReader(path).stream().to_chunks():
        if chunk.entity_path == "/uavs":
            steps |= set(chunk.to_record_batch().column("step").to_pylist())
    assert steps == set(range(61))
    verify = subprocess.run(
        [*rerun_cli(), "rrd", "verify", str(path)], capture_output=True, text=True, timeout=120, check=False
    )
    assert verify.returncode == 0, verify.stderr


def test_columns_hold_the_values_of_each_step(tmp_path: Path) -> None:
    m = mission.load(MISSIONS / "regular.yaml")
    traj = sim.run(m, steps=120).trajectory
    path = tmp_path / "flight.rrd"
    record.record_trajectory(m, traj, path)
    f32 = np.float32
    uavs, trails, chain = rows_by_step(path, "/uavs"), rows_by_step(path, "/uavs/trails"), rows_by_step(path, "/chain")
    sensed, disks = rows_by_step(path, "/sensed/borders"), rows_by_step(path, "/uavs/coverage")
    for k in (0, 1, 59, 60, 61, 120):
        here = np.column_stack([traj.x_m[k], traj.y_m[k]]).astype(f32)
        assert uavs[k]["sim_time"].total_seconds() == pytest.approx(traj.t_s[k]), k
        assert np.array_equal(np.array(uavs[k]["Points2D:positions"], dtype=f32), here), k
        assert uavs[k]["Points2D:labels"] == [str(i) for i in range(1, 7)]
        assert uavs[k]["Points2D:radii"] == [pytest.approx(0.6)]
        assert len(set(uavs[k]["Points2D:colors"])) == 6
        assert np.array_equal(np.array(disks[k]["Points2D:positions"], dtype=f32), here)
        assert disks[k]["Points2D:radii"] == [m.coverage_radius_m]
        assert np.array_equal(np.array(chain[k]["LineStrips2D:strips"][0], dtype=f32), here)
        strips = trails[k]["LineStrips2D:strips"]
        first = max(0, k - record.TRAIL_STEPS + 1)
        for i, strip in enumerate(strips):
            back = np.column_stack([traj.x_m[first : k + 1, i], traj.y_m[first : k + 1, i]]).astype(f32)
            assert np.array_equal(np.array(strip, dtype=f32), back), (k, i)
        # What the barrier sensors saw: the upper border's points within R_s, then the lower's.
        want = []
        for border in (m.valley.upper, m.valley.lower):
            near = border.nearest(traj.x_m[k], traj.y_m[k], m.sensing_radius_m)
            ok = np.isfinite(near.distance_m)
            want.append(np.column_stack([near.x_m[ok], near.y_m[ok]]))
        got = np.array(sensed[k]["Points2D:positions"], dtype=f32).reshape(-1, 2)
        assert np.allclose(got, np.vstack(want).astype(f32), atol=1e-5), k
    area = rows_by_step(path, "/coverage/area")
    assert sorted(area) == [50, 100] and len(area[100]["Points2D:positions"]) == 101 * 6
    assert sorted(rows_by_step(path, "/metrics/coverage")) == [50, 100]


def test_columns_hold_what_step_by_step_logging_does(tmp_path: Path) -> None:
    """The whole flight in columns and the live recorder's step-by-step calls write the same rows."""
    m = mission.load(MISSIONS / "u_valley.yaml")
    traj = sim.run(m, steps=110).trajectory
    record.record_trajectory(m, traj, tmp_path / "columns.rrd")
    live = record.Recorder(m, tmp_path / "steps.rrd", x_range=(float(np.nanmin(traj.x_m)), float(np.nanmax(traj.x_m))))
    for k in range(traj.steps):
        live.log_step(k, float(traj.t_s[k]), traj.x_m[k], traj.y_m[k], traj.heading_rad[k], traj.speed_m_s[k])
    live.close()
    for entity in PER_STEP[:-1]:  # u_valley is a polygon: no coverage series
        assert rows_by_step(tmp_path / "columns.rrd", entity) == rows_by_step(tmp_path / "steps.rrd", entity), entity


def test_live_without_a_viewer_still_writes_the_recording(tmp_path: Path) -> None:
    swarm = str(Path(sys.executable).with_name("swarm"))
    env = {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path)}  # no rerun viewer on this PATH
    proc = subprocess.run(
        [swarm, "sim", str(MISSIONS / "regular.yaml"), "--out", str(tmp_path), "--live"],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
        env=env,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "warning: no live Rerun viewer" in proc.stderr
    assert entities(tmp_path / "flight.rrd")["/uavs"] == 501


def test_a_planned_flight_records_its_virtual_borders_and_main_headings(tmp_path: Path) -> None:
    m = mission.load(MISSIONS / "too_few.yaml")
    run = sim.run(m)
    info = sim.plan_summary(run, (-100.0, 300.0, -50.0, 50.0))
    path = tmp_path / "flight.rrd"
    record.record_trajectory(m, run.trajectory, path, plan_info=info)
    rows = entities(path)
    assert rows["/plan/virtual_borders"] == 1
    assert rows["/plan/main_heading"] == len(info["main_heading_changes"]) >= 2

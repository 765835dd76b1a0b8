"""A Rerun recording written by `swarm sim`, read back with Rerun's own reader and CLI."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import rerun as rr

from swarm import mission, record, sim
from tests.conftest import MISSIONS


def entities(path: Path) -> dict[str, int]:
    rows: dict[str, int] = {}
    for chunk in rr.chunk.RrdReader(path).stream().to_chunks():
        rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    return rows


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

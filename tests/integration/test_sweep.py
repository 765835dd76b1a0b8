"""`swarm sweep` as a user runs it: real processes and files; its table checked against `swarm sim` runs, and a
sweep killed with SIGKILL and resumed against one that ran through."""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq

from tests.conftest import MISSIONS

SWARM = str(Path(sys.executable).with_name("swarm"))
TIMINGS = ("wall_time_s",)


def swarm(*args: str, timeout_s: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run([SWARM, *args], capture_output=True, text=True, timeout=timeout_s, check=False)


def study_file(tmp_path: Path, body: str, name: str = "study.yaml") -> Path:
    path = tmp_path / name
    path.write_text(
        f"type: valley-sweep-study\nversion: 1\nname: t\nmission: {MISSIONS / 'regular.yaml'}\nengine: sim\n" + body
    )
    return path


def table(path: Path, drop: tuple[str, ...] = TIMINGS) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return [{k: v for k, v in row.items() if k not in drop} for row in csv.DictReader(f)]


def same_figures(row: dict[str, str], res: dict[str, Any]) -> None:
    """Every scalar figure of a result.json, as the table has it."""
    for key, value in res.items():
        if key in (*TIMINGS, "mission_file") or isinstance(value, list | dict):
            continue
        got = row[key]
        if value is None:
            assert got == "", key
        elif isinstance(value, (bool, str)):
            assert got == str(value), key
        else:
            assert math.isclose(float(got), float(value), rel_tol=0, abs_tol=0), (key, got, value)


def test_a_two_cell_studys_table_is_what_two_swarm_sim_runs_give(tmp_path: Path) -> None:
    path = study_file(
        tmp_path, "seeds: [3]\nset: {duration_s: 40}\ngrid:\n  law.repulsion_radius: [3.45, 3.6]\n", "two.yaml"
    )
    out = tmp_path / "out"
    proc = swarm("sweep", str(path), "--out", str(out), "--workers", "2")
    assert proc.returncode == 0, proc.stderr
    assert "2 cells x 1 seeds = 2 runs" in proc.stdout and "2/2 cells" in proc.stdout
    rows = table(out / "runs.csv", drop=())
    assert [r["law.repulsion_radius"] for r in rows] == ["3.45", "3.6"] and {r["seed"] for r in rows} == {"3"}
    text = (MISSIONS / "regular.yaml").read_text()
    for row, r_m in zip(rows, ("3.45", "3.6"), strict=True):
        mission = tmp_path / f"regular-{r_m}.yaml"
        mission.write_text(
            text.replace("repulsion_radius: 3.5 ", f"repulsion_radius: {r_m} ").replace(
                "duration_s: 250", "duration_s: 40\nfaults: {seed: 3}"
            )
        )
        alone = tmp_path / f"sim-{r_m}"
        proc = swarm("sim", str(mission), "--out", str(alone), "--no-figure", "--no-recording")
        assert proc.returncode == 0, proc.stderr
        res = json.loads((alone / "result.json").read_text())
        assert res["steps"] == 80
        same_figures(row, res)
        mine = json.loads((out / "runs" / row["cell"] / "seed-3" / "result.json").read_text())
        assert {k: v for k, v in mine.items() if k not in ("wall_time_s", "mission_file")} == {
            k: v for k, v in res.items() if k not in ("wall_time_s", "mission_file")
        }
    # The Parquet table is the CSV's, typed.
    parquet = pq.read_table(out / "runs.parquet").to_pylist()
    assert [p["law.repulsion_radius"] for p in parquet] == [3.45, 3.6]
    assert [p["min_separation"] for p in parquet] == [float(r["min_separation"]) for r in rows]
    (s1, _s2) = table(out / "summary.csv", drop=())
    assert s1["runs"] == "1" and s1["min_separation_mean"] == rows[0]["min_separation"]
    assert s1["collision_rate"] == "0.0" and float(s1["collision_rate_hi"]) > 0.5  # one run says little
    plots = sorted(p.name for p in (out / "plots").iterdir())
    assert "min_separation-vs-law.repulsion_radius.png" in plots and "coverage-vs-law.repulsion_radius.png" in plots
    assert "collision_rate-vs-law.repulsion_radius.png" in plots
    assert (out / "plots" / "coverage-vs-law.repulsion_radius.png").read_bytes()[:4] == b"\x89PNG"


def _results(out: Path) -> list[Path]:
    return list((out / "runs").glob("*/*/result.json")) if (out / "runs").is_dir() else []


def _processes_of(out: Path) -> list[int]:
    """The processes whose command line names ``out``."""
    found = []
    for proc in Path("/proc").iterdir():
        if proc.name.isdigit():
            try:
                cmdline = (proc / "cmdline").read_bytes().split(b"\0")
            except OSError:
                continue
            if str(out).encode() in cmdline:
                found.append(int(proc.name))
    return found


def test_a_sweep_killed_with_sigkill_resumes_to_the_table_of_one_that_ran_through(tmp_path: Path) -> None:
    body = (
        "seeds: {from: 1, count: 4}\njitter_m: 0.4\njitter_rad: 0.05\nset: {duration_s: 30}\n"
        "grid:\n  law.repulsion_radius: [3.45, 3.55]\n  law.spacing: [5, 5.5]\n"
    )
    path = study_file(tmp_path, body)
    whole = tmp_path / "whole"
    proc = swarm("sweep", str(path), "--out", str(whole), "--workers", "1")
    assert proc.returncode == 0, proc.stderr
    killed = tmp_path / "killed"
    sweep = subprocess.Popen(
        [SWARM, "sweep", str(path), "--out", str(killed), "--workers", "2"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 120
        while len(_results(killed)) < 3 and time.monotonic() < deadline and sweep.poll() is None:
            time.sleep(0.05)
        assert sweep.poll() is None, "the sweep ended before it could be killed"
        os.kill(sweep.pid, signal.SIGKILL)
        sweep.wait(timeout=10)
    finally:
        if sweep.poll() is None:
            sweep.kill()
    # Its workers (forked: the same command line) go with it.
    deadline = time.monotonic() + 10
    while _processes_of(killed) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _processes_of(killed)
    flown = len(_results(killed))
    assert 3 <= flown < 16 and not (killed / "runs.csv").exists()
    proc = swarm("sweep", str(path), "--out", str(killed))
    assert proc.returncode == 2 and "not empty (--resume goes on" in proc.stderr
    proc = swarm("sweep", str(path), "--out", str(killed), "--resume", "--workers", "2")
    assert proc.returncode == 0, proc.stderr
    assert "done before; 16 of 16 done" in proc.stdout and f"{flown} done before" in proc.stdout
    assert table(killed / "runs.csv") == table(whole / "runs.csv")
    assert len(table(whole / "runs.csv")) == 16
    strip = ("wall_time_s_mean", "wall_time_s_median", "wall_time_s_min", "wall_time_s_max")
    assert table(killed / "summary.csv", strip) == table(whole / "summary.csv", strip)
    # Another study in the same directory is refused.
    other = study_file(tmp_path, body.replace("count: 4", "count: 5"), "other.yaml")
    proc = swarm("sweep", str(other), "--out", str(killed), "--resume")
    assert proc.returncode == 2 and "holds another study (differs in seeds)" in proc.stderr


def test_a_bad_study_is_refused_with_one_line_and_exit_2(tmp_path: Path) -> None:
    path = study_file(tmp_path, "grid:\n  law.repulsion_radiuss: [3.5]\n")
    proc = swarm("sweep", str(path), "--out", str(tmp_path / "out"))
    assert proc.returncode == 2
    assert proc.stderr.startswith(f"error: {path}: grid.law.repulsion_radiuss[0]: the mission refuses it: ")
    assert "law.repulsion_radiuss: unknown key" in proc.stderr and proc.stderr.count("\n") == 1
    assert not (tmp_path / "out").exists()
    proc = swarm("sweep", str(path), "--out", str(tmp_path / "out"), "--workers", "0")
    assert proc.returncode == 2 and "--workers: expected a number of processes >= 1" in proc.stderr


def test_engine_run_flies_each_run_as_swarm_run_with_the_run_options_as_keys(tmp_path: Path) -> None:
    path = study_file(
        tmp_path,
        "seeds: [2]\nset: {duration_s: 20}\ncases:\n  - {name: none}\n"
        "  - {name: killed, set: {run.kill_controller: '3@5', faults.gps.sigma_m: 0.2}}\n",
    )
    path.write_text(path.read_text().replace("engine: sim", "engine: run"))
    out = tmp_path / "out"
    proc = swarm("sweep", str(path), "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "run engine, one flight at a time" in proc.stdout
    rows = table(out / "runs.csv", drop=())
    assert [(r["case"], r["run.kill_controller"], r["faults.gps.sigma_m"]) for r in rows] == [
        ("none", "", ""),
        ("killed", "3@5", "0.2"),
    ]
    assert {r["engine"] for r in rows} == {"mavlink"} and {r["ended"] for r in rows} == {"completed"}
    killed = json.loads((out / "runs" / "cell-0001" / "seed-2" / "result.json").read_text())
    assert [e["uav"] for e in killed["injected"] if e["event"] == "killed"] == [3]
    flown = yaml_mission(out / "runs" / "cell-0001" / "seed-2" / "mission.yaml")
    assert flown["faults"] == {"gps": {"sigma_m": 0.2}, "seed": 2}
    # In lockstep a flight is repeatable: the first row is what `swarm run` gives the same mission.
    alone = tmp_path / "alone"
    proc = swarm("run", str(out / "runs" / "cell-0000" / "seed-2" / "mission.yaml"), "--out", str(alone), "--no-figure")
    assert proc.returncode == 0, proc.stderr
    res = json.loads((alone / "result.json").read_text())
    for key in ("min_separation", "collisions", "coverage", "overlap_ratio", "steps"):
        assert rows[0][key] == str(res[key]), key


def yaml_mission(path: Path) -> dict[str, Any]:
    import yaml

    data = yaml.safe_load(path.read_text())
    assert isinstance(data, dict)
    return data


def test_a_study_on_a_real_local_dask_cluster_gives_the_pools_table(tmp_path: Path) -> None:
    """A scheduler and two workers in processes of their own, as a lab starts them; the study's table is the one the
    process pool gives."""
    dask = str(Path(sys.executable).with_name("dask"))
    path = study_file(
        tmp_path, "seeds: [1, 2]\njitter_m: 0.3\nset: {duration_s: 30}\ngrid:\n  law.repulsion_radius: [3.45, 3.55]\n"
    )
    pool = tmp_path / "pool"
    proc = swarm("sweep", str(path), "--out", str(pool), "--workers", "2")
    assert proc.returncode == 0, proc.stderr
    started: list[subprocess.Popen[bytes]] = []
    quiet = subprocess.DEVNULL
    try:
        scheduler_file = tmp_path / "scheduler.json"
        scheduler = [dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard"]
        started.append(
            subprocess.Popen([*scheduler, "--scheduler-file", str(scheduler_file)], stdout=quiet, stderr=quiet)
        )
        deadline = time.monotonic() + 60
        while not scheduler_file.is_file() and time.monotonic() < deadline:
            time.sleep(0.1)
        address = json.loads(scheduler_file.read_text())["address"]
        for _ in range(2):
            started.append(
                subprocess.Popen(
                    [dask, "worker", address, "--nworkers", "1", "--nthreads", "1", "--no-dashboard"],
                    stdout=quiet,
                    stderr=quiet,
                )
            )
        from distributed import Client

        with Client(address, timeout="30s") as client:
            client.wait_for_workers(2, timeout=90)
        out = tmp_path / "cluster"
        proc = swarm("sweep", str(path), "--out", str(out), "--cluster", address)
        assert proc.returncode == 0, proc.stderr
        assert f"the cluster at {address}" in proc.stdout
        assert table(out / "runs.csv") == table(pool / "runs.csv") and len(table(out / "runs.csv")) == 4
        # engine: run flies on this machine only.
        run_study = study_file(tmp_path, "seeds: [1]\n", "run.yaml")
        run_study.write_text(run_study.read_text().replace("engine: sim", "engine: run"))
        proc = swarm("sweep", str(run_study), "--out", str(tmp_path / "run"), "--cluster", address)
        assert proc.returncode == 2 and "engine: run flies on this machine" in proc.stderr
    finally:
        for p in reversed(started):
            p.terminate()
        for p in reversed(started):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=10)
    proc = swarm("sweep", str(path), "--out", str(tmp_path / "gone"), "--cluster", address)
    assert proc.returncode == 2 and proc.stderr.startswith(f"error: --cluster {address}: no scheduler")

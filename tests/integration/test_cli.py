"""The `swarm` console script as a user runs it: real processes, exit codes, messages."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from tests.conftest import MISSIONS

SWARM = str(Path(sys.executable).with_name("swarm"))


def run(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([SWARM, *args], capture_output=True, text=True, timeout=120, check=False, cwd=cwd)


def test_check_reports_the_assumptions_and_exits_0_for_a_valid_mission() -> None:
    proc = run("check", str(MISSIONS / "regular.yaml"))
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    assert "valid mission 'regular'" in out
    assert "Assumption  2: FAILS" in out and "needs n > 10" in out
    for name in ("6", "9", "10"):
        assert f"Assumption {name:>2}: holds" in out
    assert "warning: 1 of the paper's assumptions fail" in out


def test_check_deep_runs_the_conformance_checks() -> None:
    proc = run("check", str(MISSIONS / "regular.yaml"), "--deep")
    assert proc.returncode == 0, proc.stderr
    deep = [line for line in proc.stdout.splitlines() if line.strip().startswith("Deep:")]
    assert len(deep) == 3 and all(" holds " in line for line in deep), proc.stdout
    assert "2 flights of 500 steps: identical" in proc.stdout


def test_check_rejects_a_broken_file_with_one_clear_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text((MISSIONS / "regular.yaml").read_text().replace("speed_max: 2.5", "speed_max: fast"))
    proc = run("check", str(bad))
    assert proc.returncode == 2
    assert proc.stderr.startswith(f"error: {bad}: law.speed_max: expected")
    assert "Traceback" not in proc.stderr and proc.stderr.count("\n") == 1


def test_sim_of_an_unsafe_mission_is_refused(tmp_path: Path) -> None:
    bad = tmp_path / "evil.yaml"
    bad.write_text(
        (MISSIONS / "regular.yaml")
        .read_text()
        .replace('"15*cos(0.04*x) + 12"', "\"__import__('os').system('touch pwned')\"")
    )
    proc = run("sim", str(bad), "--out", str(tmp_path / "out"), cwd=tmp_path)
    assert proc.returncode == 2
    assert "valley.upper: expected an expression in x" in proc.stderr
    assert not (tmp_path / "pwned").exists()
    assert not (tmp_path / "out").exists()


def test_sim_default_output_directory(tmp_path: Path) -> None:
    proc = run("sim", str(MISSIONS / "regular.yaml"), "--no-figure", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    (run_dir,) = (tmp_path / "runs").iterdir()
    assert run_dir.name.startswith("regular-")
    res = json.loads((run_dir / "result.json").read_text())
    assert res["collisions"] == 0
    assert not (run_dir / "figure.png").exists()
    assert {
        "min_separation",
        "collisions",
        "coverage",
        "coverage_x",
        "final_x",
        "lemma5_fraction",
        "steps",
        "wall_time_s",
        "ended",
    } <= res.keys()


def test_unknown_command_and_missing_file() -> None:
    assert run("fly").returncode == 2
    proc = run("check", "/nonexistent/mission.yaml")
    assert proc.returncode == 2 and "cannot read" in proc.stderr

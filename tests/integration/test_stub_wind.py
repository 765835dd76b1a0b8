"""The stub's wind as a real process: `--wind-sigma` and `--wind-seed` carry a hovering vehicle by exactly the
seeded gusts, step by step, in lockstep; bad values are refused."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np

from autopilot_stub import dynamics
from swarm import mission, results
from swarm.wind import seed_sequence
from tests.integration.test_stub import REGULAR, bring_up, connect, setpoint, stub, wait


def test_a_hovering_vehicle_is_carried_by_the_seeded_gusts(tmp_path: Path) -> None:
    sigma, seed = 0.2, 7
    period_ms = round(mission.load(REGULAR).period_s * 1000)
    args = ("--vehicles", "1", "--lockstep", "--wind-sigma", str(sigma), "--wind-seed", str(seed))
    with stub(tmp_path, *args, "--param", "STUB_READY_S=1") as s:
        assert s.lines[-1].endswith(f"wind sigma {sigma:g} m/s mean north 0 east 0 m/s seed {seed}"), s.lines[-1]
        conn = connect(s.urls[1]["url"])
        bring_up(conn, 1)
        stamps: list[int] = []
        while len(stamps) < 12:  # hold, answering every step
            pos = wait(conn, "GLOBAL_POSITION_INT", lambda g: g.time_boot_ms % period_ms == 0)
            if pos.time_boot_ms not in stamps:
                stamps.append(pos.time_boot_ms)
                setpoint(conn, 1, pos.time_boot_ms, 0.0, 0.0)
        conn.close()
    start = s.read_events()[0]
    assert start["wind"] == {"sigma_m_s": sigma, "mean_north_m_s": 0.0, "mean_east_m_s": 0.0}
    traj = results.read_trajectory_csv(s.truth)
    rng = np.random.default_rng(seed_sequence(seed))
    gusts = np.array([np.concatenate(dynamics.wind_velocity(rng, 1, sigma)) for _ in range(traj.steps)])
    t = period_ms / 1000
    first = stamps[0] // period_ms  # hovering in the air from here on, speed 0: only the wind moves it
    moved = np.column_stack([np.diff(traj.x_m[first:, 0]), np.diff(traj.y_m[first:, 0])])
    assert len(moved) >= 11
    np.testing.assert_allclose(moved, gusts[first : first + len(moved)] * t, atol=2e-6)  # truth has 6 decimals
    assert np.all(traj.speed_m_s[first:, 0] == 0.0)


def test_bad_wind_options_are_refused(tmp_path: Path) -> None:
    def run(*args: str) -> subprocess.CompletedProcess[str]:
        cmd = [sys.executable, "-m", "autopilot_stub", str(REGULAR), *args, "--no-truth"]
        return subprocess.run(cmd, capture_output=True, text=True, timeout=60, check=False, cwd=tmp_path)

    proc = run("--wind-sigma", "-0.5")
    assert proc.returncode == 2 and proc.stderr == "error: --wind-sigma: sigma_m_s: expected a speed >= 0, got -0.5\n"
    proc = run("--wind-sigma", "nan")
    assert proc.returncode == 2 and "--wind-sigma" in proc.stderr
    proc = run("--wind-seed", "-1")
    assert proc.returncode == 2 and "--wind-seed: expected a whole number >= 0" in proc.stderr

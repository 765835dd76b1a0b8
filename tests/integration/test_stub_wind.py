"""The stub's wind as a real process: `--wind-sigma` and `--wind-seed` carry a vehicle flying a velocity by
exactly the seeded gusts, step by step, in lockstep; bad values are refused."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np

from swarm.core import dynamics, frames
from swarm.core.wind import seed_sequence
from swarm.io import results
from swarm.mission import loader as mission
from tests.integration.test_stub import REGULAR, bring_up, connect, setpoint, stub, wait


def test_a_vehicle_flying_a_velocity_is_carried_by_the_seeded_gusts(tmp_path: Path) -> None:
    sigma, seed = 0.2, 7
    m = mission.load(REGULAR)
    period_ms = round(m.period_s * 1000)
    vn, ve = (float(v) for v in frames.velocity_ned(m.site, 0.0, 1.0))  # along +x at 1 m/s
    args = ("--vehicles", "1", "--lockstep", "--wind-sigma", str(sigma), "--wind-seed", str(seed))
    with stub(tmp_path, *args, "--param", "STUB_READY_S=1") as s:
        assert s.lines[-1].endswith(f"wind sigma {sigma:g} m/s mean north 0 east 0 m/s seed {seed}"), s.lines[-1]
        conn = connect(s.urls[1]["url"])
        bring_up(conn, 1)
        stamps: list[int] = []
        while len(stamps) < 15:  # hover 3 steps (lockstepped from the first), then fly on, answering every step
            pos = wait(conn, "GLOBAL_POSITION_INT", lambda g: g.time_boot_ms % period_ms == 0)
            if pos.time_boot_ms not in stamps:
                stamps.append(pos.time_boot_ms)
                flying = len(stamps) > 3
                setpoint(conn, 1, pos.time_boot_ms, vn if flying else 0.0, ve if flying else 0.0)
        stamps = stamps[3:]
        conn.close()
    start = s.read_events()[0]
    assert start["wind"] == {"sigma_m_s": sigma, "mean_north_m_s": 0.0, "mean_east_m_s": 0.0}
    traj = results.read_trajectory_csv(s.truth)
    rng = np.random.default_rng(seed_sequence(seed, 0))  # vehicle 1's stream: one gust per step it flies
    gusts = np.array([np.concatenate(dynamics.wind_velocity(rng, 1, sigma)) for _ in range(len(stamps))])
    t = period_ms / 1000
    first = stamps[0] // period_ms  # the steps from here fly +x at 1 m/s (model (3)), and the wind
    assert traj.x_m[first, 0] == traj.x_m[first - 3, 0]  # hovering held against it
    steps = min(len(stamps), traj.steps - 1 - first)  # the last answer may not have been flown when we stopped
    assert steps >= 10
    flown = slice(first, first + steps + 1)
    moved = np.column_stack([np.diff(traj.x_m[flown, 0]) - 1.0 * t, np.diff(traj.y_m[flown, 0])])
    np.testing.assert_allclose(moved, gusts[:steps] * t, atol=5e-6)  # truth has 6 decimals
    assert np.all(np.abs(moved) > 1e-4)  # really carried: seed 7 draws no gust near 0
    np.testing.assert_allclose(traj.speed_m_s[first + 1 : first + steps + 1, 0], 1.0, rtol=1e-6)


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
    proc = run("--fault-seed", "-1")
    assert proc.returncode == 2 and "--fault-seed: expected a whole number >= 0" in proc.stderr

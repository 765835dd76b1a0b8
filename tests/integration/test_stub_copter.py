"""The stub as a real process flying a copter (``vehicle.velocity_loop``) with GPS noise (``faults.gps``): over a
real socket it reports the seeded noisy positions and the loop's velocity, truth.csv stays true, and a lockstep
run repeats for a seed."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from swarm.core import frames, gps
from swarm.core.gps import GpsNoise
from swarm.io import results
from swarm.mission import loader as mission
from tests.integration.test_stub import REGULAR, bring_up, connect, setpoint, stub, wait

SEED = 11
NOISE = GpsNoise(sigma_m=0.5, bias_sigma_m=0.3, bias_time_constant_s=20.0)


def _mission(tmp_path: Path) -> Path:
    spec = yaml.safe_load(REGULAR.read_text())
    spec["vehicle"] = {"velocity_loop": "arducopter"}
    spec["faults"] = {"seed": SEED, "gps": {"sigma_m": 0.5, "bias_sigma_m": 0.3, "bias_time_constant_s": 20}}
    tmp_path.mkdir(parents=True, exist_ok=True)
    path = tmp_path / "copter.yaml"
    path.write_text(yaml.safe_dump(spec))
    return path


def _run(tmp_path: Path, steps: int = 12, hover: int = 2) -> tuple[list[int], dict[int, Any], Path]:
    """One vehicle in lockstep: hover ``hover`` steps, then fly +x at 1 m/s, answering every step. The step
    stamps answered and each step's LOCAL_POSITION_NED."""
    m = mission.load(_mission(tmp_path))
    period_ms = round(m.period_s * 1000)
    vn, ve = (float(v) for v in frames.velocity_ned(m.site, 0.0, 1.0))
    with stub(
        tmp_path, "--vehicles", "1", "--lockstep", "--param", "STUB_READY_S=1", mission_file=_mission(tmp_path)
    ) as s:
        assert "velocity loop, gps sigma 0.5 m bias 0.3 m over 20 s" in s.lines[-1], s.lines[-1]
        conn = connect(s.urls[1]["url"])
        bring_up(conn, 1)
        stamps: list[int] = []
        local: dict[int, Any] = {}
        while len(stamps) < hover + steps:
            msg = wait(conn, ["LOCAL_POSITION_NED", "GLOBAL_POSITION_INT"], lambda g: g.time_boot_ms % period_ms == 0)
            if msg.get_type() == "LOCAL_POSITION_NED":
                local[msg.time_boot_ms] = msg
            elif msg.time_boot_ms not in stamps:  # GLOBAL_POSITION_INT closes a step's burst
                stamps.append(msg.time_boot_ms)
                flying = len(stamps) > hover
                setpoint(conn, 1, msg.time_boot_ms, vn if flying else 0.0, ve if flying else 0.0)
        conn.close()
    start = s.read_events()[0]
    assert start["velocity_loop"]["accel_max_m_s2"] == 2.11 and start["gps"]["sigma_m"] == 0.5
    return stamps, local, s.truth


def test_the_stub_reports_seeded_noisy_positions_while_the_truth_stays_true(tmp_path: Path) -> None:
    m = mission.load(_mission(tmp_path))
    period_ms = round(m.period_s * 1000)
    stamps, local, truth = _run(tmp_path / "a")
    traj = results.read_trajectory_csv(truth)
    first = stamps[0] // period_ms  # the first setpoint's step: the vehicle draws from here, once a step
    rng = [np.random.default_rng(gps.seed_sequence(SEED, 0))]
    error = gps.no_error(1)
    for j, stamp in enumerate(stamps[1:], start=1):
        error = gps.advance(error, rng, np.ones(1, dtype=bool), m.period_s, NOISE)
        k = stamp // period_ms
        assert k == first + j
        lp = local[stamp]
        x, y = frames.ned_to_valley(m.site, lp.x, lp.y)
        # Reported = truth + the seeded offset of the j-th period (truth has 6 decimals, the wire float32).
        assert math.isclose(float(x) - traj.x_m[k, 0], error.offset_x_m[0], abs_tol=2e-5), j
        assert math.isclose(float(y) - traj.y_m[k, 0], error.offset_y_m[0], abs_tol=2e-5), j
        assert math.hypot(error.offset_x_m[0], error.offset_y_m[0]) > 0.01
        # The velocity reported is the loop's (truth's speed), which a step from a hover reaches gradually.
        vx, vy = frames.ned_to_valley(m.site, lp.vx, lp.vy)
        assert math.isclose(math.hypot(float(vx), float(vy)), traj.speed_m_s[k, 0], abs_tol=1e-5), j
    flown = traj.speed_m_s[first + 3 : first + 14, 0]
    assert 0.2 < flown[0] < 0.6 and np.all(np.diff(flown[:4]) > 0) and abs(flown[-1] - 1.0) < 0.05
    assert np.all(traj.y_m[first:, 0] == traj.y_m[0, 0])  # the truth flies straight on: the noise is only reported


def test_a_lockstep_copter_flight_repeats_for_a_seed(tmp_path: Path) -> None:
    m = mission.load(_mission(tmp_path))
    period_ms = round(m.period_s * 1000)
    flights = []
    for run in ("a", "b"):
        stamps, local, truth = _run(tmp_path / run, steps=8, hover=1)
        traj = results.read_trajectory_csv(truth)
        first = stamps[0] // period_ms  # the bring-up's length follows the wall clock; the flight does not
        rows = np.column_stack([traj.x_m[first:, 0], traj.y_m[first:, 0], traj.speed_m_s[first:, 0]])
        reports = [(local[t].x, local[t].y, local[t].vx) for t in stamps]
        flights.append((rows[: len(stamps)], reports))
    assert np.array_equal(flights[0][0], flights[1][0]) and flights[0][1] == flights[1][1]

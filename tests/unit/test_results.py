"""The one parser of trajectory files (trajectory.csv, the stub's truth.csv): whole, and in pieces as the
runner reads a growing truth.csv."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from swarm.core.metrics import Trajectory
from swarm.io import results


def flight(steps: int = 4, n: int = 3) -> Trajectory:
    rng = np.random.default_rng(1)
    t = np.arange(steps) * 0.5

    def grid() -> np.ndarray:
        return np.round(rng.uniform(-50, 50, (steps, n)), 6)

    return Trajectory(t, grid(), grid(), grid(), grid())


def test_the_rows_of_a_written_trajectory_are_read_back_as_written() -> None:
    traj = flight()
    text = results.trajectory_csv(traj)
    rows = results.trajectory_rows(text.splitlines())
    assert rows.shape == (traj.steps * traj.n, 7)
    assert rows[:, 0].tolist() == [s for s in range(traj.steps) for _ in range(traj.n)]
    assert np.array_equal(rows[:, 3].reshape(traj.steps, traj.n), traj.x_m)


def test_pieces_of_a_growing_file_give_the_rows_of_the_whole(tmp_path: Path) -> None:
    text = results.trajectory_csv(flight())
    whole = results.trajectory_rows(text.splitlines())
    lines = text.splitlines()
    pieces = [results.trajectory_rows(lines[a:b]) for a, b in ((0, 1), (1, 5), (5, 6), (6, len(lines)))]
    assert np.array_equal(np.concatenate(pieces), whole)
    path = tmp_path / "truth.csv"
    path.write_text(text + "3,1.5,1,0.1")  # a writer stopped mid-row: the last piece is left out
    back = results.read_trajectory_csv(path)
    assert back.steps == 4 and np.array_equal(back.x_m, flight().x_m)


def test_a_row_of_the_wrong_width_is_refused_with_the_columns_named(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="expected the columns step,t,uav"):
        results.trajectory_rows(["0,0.0,1,2.0"])
    path = tmp_path / "bad.csv"
    path.write_text(results.TRAJECTORY_HEADER + "\n0,0.0,1,2.0\n")
    with pytest.raises(ValueError, match=f"{path}: expected the columns"):
        results.read_trajectory_csv(path)
    assert results.trajectory_rows([results.TRAJECTORY_HEADER, ""]).shape == (0, 7)

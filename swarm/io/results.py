"""Writing a run's outputs: atomically, so a reader never sees half a file."""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import numpy.typing as npt

from swarm.core.metrics import Trajectory

TRAJECTORY_HEADER = "step,t,uav,x,y,heading,speed"
FloatArray = npt.NDArray[np.float64]


def _plain(value: object) -> object:
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, float) and not np.isfinite(value):
        return None if np.isnan(value) else ("inf" if value > 0 else "-inf")
    return value


def write_atomic(path: Path, text: str) -> None:
    """Write to a temporary file beside ``path``, fsync, then rename over it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_json(path: Path, data: Mapping[str, object]) -> None:
    write_atomic(path, json.dumps(_plain(data), indent=2, allow_nan=False) + "\n")


def trajectory_csv(traj: Trajectory) -> str:
    k, n = traj.x_m.shape
    step = np.repeat(np.arange(k), n)
    uav = np.tile(np.arange(1, n + 1), k)
    t = np.repeat(traj.t_s, n)
    cols = np.column_stack([t, traj.x_m.ravel(), traj.y_m.ravel(), traj.heading_rad.ravel(), traj.speed_m_s.ravel()])
    lines = [TRAJECTORY_HEADER]
    lines += [
        f"{s},{row[0]:.3f},{u},{row[1]:.6f},{row[2]:.6f},{row[3]:.6f},{row[4]:.6f}"
        for s, u, row in zip(step.tolist(), uav.tolist(), cols.tolist(), strict=True)
    ]
    return "\n".join(lines) + "\n"


def trajectory_rows(lines: Sequence[str]) -> FloatArray:
    """The rows of a trajectory CSV (:func:`trajectory_csv`'s, the stub's truth.csv) as an (m, 7) array of
    ``step, t, uav, x, y, heading, speed``, each line a whole row; the header and blank lines are left out.
    The one parser of these files: :func:`read_trajectory_csv` reads a whole file with it, ``swarm run``'s
    progress the rows the stub has added since it last looked."""
    body = [line for line in lines if line.strip() and line != TRAJECTORY_HEADER]
    if not body:
        return np.zeros((0, 7))
    data = np.loadtxt(body, delimiter=",", ndmin=2)
    if data.shape[1] != 7:
        raise ValueError(f"expected the columns {TRAJECTORY_HEADER}, got {data.shape[1]} columns")
    return data


def read_trajectory_csv(path: Path) -> Trajectory:
    """The inverse of :func:`trajectory_csv` (for `swarm plot`, the runner and the tests); also reads
    the stub's truth.csv as it grows. A writer stopped mid-write (killed, a full disk) leaves a last row
    without its newline, or a last step short of some UAVs: both are left out."""
    text = path.read_text(encoding="utf-8", errors="replace")
    try:
        data = trajectory_rows(text.split("\n")[:-1])  # the piece after the last newline is never whole
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
    if not data.shape[0]:
        empty = np.zeros((0, 0))
        return Trajectory(np.zeros(0), empty, empty, empty, empty)
    last = data[:, 0] == data[-1, 0]
    if np.any(~last) and np.count_nonzero(last) < np.count_nonzero(data[:, 0] == data[0, 0]):
        data = data[~last]  # the last step was being written when the writer stopped
    steps = data[:, 0].astype(int)
    uav = data[:, 2].astype(int)
    k, n = int(steps.max()) + 1, int(uav.max())
    grid = np.full((5, k, n), np.nan)
    for c, col in enumerate((1, 3, 4, 5, 6)):
        grid[c, steps, uav - 1] = data[:, col]
    return Trajectory(grid[0][:, 0], grid[1], grid[2], grid[3], grid[4])

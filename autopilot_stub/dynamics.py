"""Model (3) of the paper: the discrete-time unicycle every UAV of valley-swarm flies.

Pure and vectorised; the in-process engine and the autopilot stub both integrate with it.
Valley frame: x along the valley, y across it, heading counter-clockwise from +x.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


def advance(
    x_m: FloatArray, y_m: FloatArray, heading_rad: FloatArray, speed_m_s: FloatArray, dt_s: float
) -> tuple[FloatArray, FloatArray]:
    """x(k+1) = x(k) + v T cos(theta), y(k+1) = y(k) + v T sin(theta)."""
    return x_m + speed_m_s * dt_s * np.cos(heading_rad), y_m + speed_m_s * dt_s * np.sin(heading_rad)

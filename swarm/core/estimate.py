"""A UAV's own position, estimated from noisy fixes and its own motion (beyond the paper).

With GPS/EKF noise declared (``faults.gps``), the position a UAV is told jumps by the noise every period. Fed to
the law as it is, the noise turns into commands; fed to the safety filter, into margins of metres. A UAV knows
how it moved (its velocity telemetry, or the command it flew), so each period it carries its estimate along that
and moves it a share ``alpha`` of the way towards the new fix: a complementary filter, the steady state of a
Kalman filter for a position whose motion is known up to a small error. The white part of the noise shrinks to
sqrt(alpha / (2 - alpha)) of itself; a bias passes through (nothing on board can tell it from the truth).

Without declared noise the estimate is the fix, bit for bit. Pure functions of their inputs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

MOTION_ERROR_M = 0.05  # how far a period's known motion may be off (velocity telemetry over T): the process noise


@dataclass(frozen=True)
class Estimate:
    x_m: FloatArray
    y_m: FloatArray


def gain(noise_sigma_m: float, motion_error_m: float = MOTION_ERROR_M) -> float:
    """The steady-state Kalman gain for a fix with white noise ``noise_sigma_m`` per axis and a period's motion
    known to ``motion_error_m``; 1 (take the fix) without noise."""
    r = noise_sigma_m * noise_sigma_m
    q = motion_error_m * motion_error_m
    if r <= 0.0:
        return 1.0
    prior = 0.5 * (q + math.sqrt(q * q + 4.0 * q * r))
    return prior / (prior + r)


def residual_sigma_m(noise_sigma_m: float, motion_error_m: float = MOTION_ERROR_M) -> float:
    """The estimate's error per axis that the white noise leaves (the posterior's standard deviation)."""
    a = gain(noise_sigma_m, motion_error_m)
    return math.sqrt(a * noise_sigma_m * noise_sigma_m) if a < 1.0 else 0.0


def update(
    previous: Estimate | None,
    fix_x_m: FloatArray,
    fix_y_m: FloatArray,
    moved_x_m: FloatArray,
    moved_y_m: FloatArray,
    alpha: float,
) -> Estimate:
    """The estimate after a new fix: the previous one carried by the known motion since (``moved``), moved
    ``alpha`` of the way to the fix. The first fix is taken as it is."""
    if previous is None or alpha >= 1.0:
        return Estimate(np.asarray(fix_x_m, dtype=np.float64), np.asarray(fix_y_m, dtype=np.float64))
    px = previous.x_m + moved_x_m
    py = previous.y_m + moved_y_m
    return Estimate(px + alpha * (fix_x_m - px), py + alpha * (fix_y_m - py))

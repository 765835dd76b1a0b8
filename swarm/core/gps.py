"""GPS/EKF position noise: the error of the position an autopilot reports (``faults.gps``), beyond the paper.

Per vehicle and horizontal axis, the reported position is the true one plus a bias that wanders, a first-order
Gauss-Markov process (standard deviation ``bias_sigma_m``, time constant ``bias_time_constant_s``: the slow EKF
drift that comes from the satellites' geometry and the atmosphere), plus white noise (``sigma_m``, independent
from one control period to the next). Pure and vectorised; the randomness comes from the generators passed in,
one per vehicle, seeded from ``faults.seed`` on a stream of their own (:func:`seed_sequence`), and each vehicle
draws once per control period it flies a velocity (in the air, in GUIDED velocity control): in lockstep its
k-th such period gets the same error whenever it comes, as with the wind (swarm.core.wind). Only what is reported
changes (the position telemetry, a vehicle's ADS-B as others receive it); the ground truth stays true, and so
do range sensors, which measure from where the vehicle really is.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

# Mixed into the seed so that this stream is independent of the wind's and the links' of the same seed.
GPS_STREAM = 0x475053  # "GPS"
DRAWS = 4  # per vehicle and period: bias x, bias y, white x, white y (whatever the sigmas, so streams align)


@dataclass(frozen=True)
class GpsNoise:
    sigma_m: float = 0.5  # white noise, per horizontal axis
    bias_sigma_m: float = 0.0  # the bias's standard deviation, per axis
    bias_time_constant_s: float = 60.0  # how slowly the bias wanders

    @property
    def active(self) -> bool:
        return self.sigma_m > 0.0 or self.bias_sigma_m > 0.0

    def problem(self) -> str | None:
        """What is wrong with these values, or None."""
        for name in ("sigma_m", "bias_sigma_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                return f"{name}: expected metres >= 0, got {value}"
        t = self.bias_time_constant_s
        if not (math.isfinite(t) and t > 0.0):
            return f"bias_time_constant_s: expected seconds > 0, got {t}"
        return None


@dataclass(frozen=True)
class GpsError:
    """Every vehicle's position error; arrays of shape (n,), valley frame."""

    offset_x_m: FloatArray  # reported minus true position
    offset_y_m: FloatArray
    bias_x_m: FloatArray  # the Gauss-Markov state; NaN before a vehicle's first draw
    bias_y_m: FloatArray


def no_error(n: int) -> GpsError:
    """Before any draw: positions reported as they are; the first draw takes the bias from its stationary
    distribution (an EKF that has converged, not one starting from a perfect fix)."""
    nan = np.full(n, np.nan)
    return GpsError(np.zeros(n), np.zeros(n), nan, nan.copy())


def seed_sequence(seed: int, vehicle: int) -> list[int]:
    """The entropy of one vehicle's generator (numpy's ``default_rng`` takes it) for a fault seed."""
    return [seed, GPS_STREAM, vehicle]


def advance(
    error: GpsError, rngs: Sequence[np.random.Generator], drawn: BoolArray, dt_s: float, noise: GpsNoise
) -> GpsError:
    """The error after one control period of ``dt_s`` for the ``drawn`` vehicles, each drawing DRAWS numbers from
    its own generator ``rngs[i]``; the others keep theirs."""
    which = np.flatnonzero(drawn)
    if which.size == 0:
        return error
    z = np.array([rngs[i].standard_normal(DRAWS) for i in which.tolist()])
    keep = math.exp(-dt_s / noise.bias_time_constant_s)
    # Exact discretisation: the bias keeps its variance bias_sigma^2 from one period to the next.
    fresh = noise.bias_sigma_m * math.sqrt(max(0.0, 1.0 - keep * keep))
    bx, by = error.bias_x_m[which], error.bias_y_m[which]
    new_bx = np.where(np.isnan(bx), noise.bias_sigma_m * z[:, 0], keep * bx + fresh * z[:, 0])
    new_by = np.where(np.isnan(by), noise.bias_sigma_m * z[:, 1], keep * by + fresh * z[:, 1])
    out = GpsError(error.offset_x_m.copy(), error.offset_y_m.copy(), error.bias_x_m.copy(), error.bias_y_m.copy())
    out.bias_x_m[which], out.bias_y_m[which] = new_bx, new_by
    out.offset_x_m[which] = new_bx + noise.sigma_m * z[:, 2]
    out.offset_y_m[which] = new_by + noise.sigma_m * z[:, 3]
    return out

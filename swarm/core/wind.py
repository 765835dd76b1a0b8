"""Wind, as the autopilot stub flies it: a fault of the world, not of a link (see swarm.core.dynamics).

The mission's ``faults.wind`` section, ``swarm run --wind SIGMA`` and the stub's ``--wind-sigma`` give one
:class:`Wind`: a constant mean wind (north, east) plus a gust per control period drawn, for every vehicle
and each horizontal axis, from a Gaussian of standard deviation ``sigma_m_s``. The gusts are drawn from a
generator seeded with ``faults.seed`` (or ``--wind-seed``): the same mission with the same seed is pushed
the same way. The wind carries the vehicles that fly velocity commands (the autopilot's velocity tracking
errs in gusts); a vehicle holding a position (hover, takeoff, landing, RTL) holds it against the wind, as a
copter's position controller does. So a swarm's bring-up, whose timing follows the wall clock, is not
disturbed, and in lockstep the same seed gives the same flight from the law's first step, whichever step
that is.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

# Mixed into the seed so that wind and the peer-link faults of the same seed are independent streams.
WIND_STREAM = 0x57494E44  # "WIND"


@dataclass(frozen=True)
class Wind:
    sigma_m_s: float = 0.0  # standard deviation of a gust, per horizontal axis, per control period
    mean_north_m_s: float = 0.0  # the constant wind, towards north
    mean_east_m_s: float = 0.0  # towards east

    @property
    def active(self) -> bool:
        return self.sigma_m_s > 0.0 or self.mean_north_m_s != 0.0 or self.mean_east_m_s != 0.0

    def problem(self) -> str | None:
        """What is wrong with these values, or None."""
        if not (math.isfinite(self.sigma_m_s) and self.sigma_m_s >= 0.0):
            return f"sigma_m_s: expected a speed >= 0, got {self.sigma_m_s}"
        for name in ("mean_north_m_s", "mean_east_m_s"):
            if not math.isfinite(getattr(self, name)):
                return f"{name}: expected a finite speed, got {getattr(self, name)}"
        return None


def seed_sequence(seed: int, vehicle: int) -> list[int]:
    """The entropy of one vehicle's gust generator (numpy's ``default_rng`` takes it) for a fault seed.
    Each vehicle draws from its own stream, one gust per control period it flies a velocity: its k-th such
    period gets the same gust whenever it comes, so a law that starts a step later meets the same wind."""
    return [seed, WIND_STREAM, vehicle]

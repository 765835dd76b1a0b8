"""Conformance checks a user runs on their own mission and law parameters (`swarm check --deep`).

- **Determinism**: the in-process engine flies the mission twice, and the two flights are identical, bit for
  bit (a run must not depend on anything but its inputs and its seed).
- **A batch is its UAVs one by one**: the law evaluated for every UAV of a batch (the engine's way) and for
  each UAV alone (a controller's way: one UAV, its own observation) give the same command within 1e-12, on
  the observations of the flight itself at sampled steps (as ideal sensors see its states, in the valley's
  frame).
- **The law's outputs within its limits**: every command of those steps, and of seeded random observations
  with garbage in them (NaN, inf, huge values), is finite, its speed within [v_min, v_max], its heading within
  90 degrees of the main heading and its turn within dtheta_max of the heading it came from.

Pure but for the engine runs; the random observations come from a generator seeded by the caller.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from swarm.core import law
from swarm.core.law import Command, Observation
from swarm.core.metrics import Trajectory
from swarm.mission.loader import Mission
from swarm.run import sim

FloatArray = npt.NDArray[np.float64]

BATCH_TOLERANCE = 1e-12  # relative and absolute, between the batch's command and the UAV's alone
SAMPLED_STEPS = 40  # steps of the flight whose observations are checked
RANDOM_OBSERVATIONS = 200  # random batches with garbage in them, for the limits
_LIMIT_SLACK = 1e-9  # float rounding at the limits themselves


@dataclass(frozen=True)
class Conformance:
    name: str
    holds: bool
    detail: str


def _same(a: Trajectory, b: Trajectory) -> bool:
    return all(
        np.array_equal(getattr(a, f), getattr(b, f), equal_nan=True)
        for f in ("t_s", "x_m", "y_m", "heading_rad", "speed_m_s")
    )


def determinism(mission: Mission, first: Trajectory | None = None) -> Conformance:
    """Two flights of the mission in the engine, identical (``first``: one already flown)."""
    first = sim.run(mission).trajectory if first is None else first
    second = sim.run(mission).trajectory
    same = _same(first, second)
    detail = f"2 flights of {first.steps - 1} steps: " + ("identical" if same else "they differ")
    return Conformance("determinism", same, detail)


def single(obs: Observation, i: int) -> Observation:
    """UAV i's observation alone, as its controller builds it: its own values and the UAVs it senses."""
    mine = obs.uav_owner == i
    one = slice(i, i + 1)
    return Observation(
        x_m=obs.x_m[one],
        y_m=obs.y_m[one],
        heading_rad=obs.heading_rad[one],
        speed_m_s=obs.speed_m_s[one],
        role=obs.role[one],
        upper_distance_m=obs.upper_distance_m[one],
        upper_bearing_rad=obs.upper_bearing_rad[one],
        lower_distance_m=obs.lower_distance_m[one],
        lower_bearing_rad=obs.lower_bearing_rad[one],
        prev_x_m=obs.prev_x_m[one],
        prev_y_m=obs.prev_y_m[one],
        next_x_m=obs.next_x_m[one],
        next_y_m=obs.next_y_m[one],
        partner_x_m=obs.partner_x_m[one],
        uav_owner=np.zeros(int(mine.sum()), dtype=np.intp),
        uav_distance_m=obs.uav_distance_m[mine],
        uav_bearing_rad=obs.uav_bearing_rad[mine],
    )


def batch_difference(obs: Observation, params: law.LawParams) -> float:
    """The largest difference, relative to the values' size (1 at least), between the batch's commands and each
    UAV's alone."""
    batch = law.step(obs, params)
    worst = 0.0
    for i in range(obs.size):
        alone = law.step(single(obs, i), params)
        for a, b in ((batch.heading_rad[i], alone.heading_rad[0]), (batch.speed_m_s[i], alone.speed_m_s[0])):
            diff = abs(float(a) - float(b)) / max(1.0, abs(float(a)))
            if not math.isfinite(diff):
                diff = 0.0 if float(a) == float(b) else math.inf
            worst = max(worst, diff)
    return worst


def limit_violations(obs: Observation, command: Command, params: law.LawParams) -> int:
    """How many of a batch's commands are not finite, out of [v_min, v_max], off the half-plane of the main
    heading ([-pi/2, pi/2] in the law's frame), or turned by more than dtheta_max from their UAV's heading
    taken into that half-plane (a non-finite heading counts as 0, as the law reads it; one beyond +-pi/2, a
    UAV that does not face the main heading, may come back to its edge at once)."""
    half = 0.5 * math.pi
    with np.errstate(invalid="ignore"):
        heading = np.clip(np.where(np.isfinite(obs.heading_rad), obs.heading_rad, 0.0), -half, half)
        turn = np.abs(command.heading_rad - heading)
        ok = (
            np.isfinite(command.heading_rad)
            & np.isfinite(command.speed_m_s)
            & (np.abs(command.heading_rad) <= half + _LIMIT_SLACK)
            & (command.speed_m_s >= params.speed_min_m_s - _LIMIT_SLACK)
            & (command.speed_m_s <= params.speed_max_m_s + _LIMIT_SLACK)
            & (turn <= params.max_turn_rad + _LIMIT_SLACK)
        )
    return int((~ok).sum())


def _state_at(traj: Trajectory, k: int) -> sim.SwarmState:
    return sim.SwarmState(
        x_m=traj.x_m[k].copy(),
        y_m=traj.y_m[k].copy(),
        heading_rad=traj.heading_rad[k].copy(),
        speed_m_s=traj.speed_m_s[k].copy(),
    )


def flight_observations(
    mission: Mission, samples: int = SAMPLED_STEPS, traj: Trajectory | None = None
) -> list[Observation]:
    """What ideal sensors tell every UAV at ``samples`` steps spread over the mission's flight in the engine
    (``traj``: that flight, already flown)."""
    traj = sim.run(mission).trajectory if traj is None else traj
    steps = np.unique(np.linspace(0, traj.steps - 1, min(samples, traj.steps)).astype(int))
    return [sim.observe(_state_at(traj, int(k)), mission) for k in steps]


def garbage(obs: Observation, rng: np.random.Generator) -> Observation:
    """The observation with some of its values replaced by NaN, +-inf or huge numbers, drawn from ``rng``."""
    bad = np.array([np.nan, np.inf, -np.inf, 1e300, -1e300])

    def spoil(a: FloatArray) -> FloatArray:
        out = a.copy()
        hit = rng.random(out.size) < 0.2
        out[hit] = rng.choice(bad, int(hit.sum()))
        return out

    fields = {
        f: spoil(getattr(obs, f))
        for f in (
            "x_m",
            "y_m",
            "heading_rad",
            "speed_m_s",
            "upper_distance_m",
            "upper_bearing_rad",
            "lower_distance_m",
            "lower_bearing_rad",
            "prev_x_m",
            "prev_y_m",
            "next_x_m",
            "next_y_m",
            "partner_x_m",
            "uav_distance_m",
            "uav_bearing_rad",
        )
    }
    return Observation(role=obs.role, uav_owner=obs.uav_owner, **fields)


def batch_equals_singles(observations: list[Observation], params: law.LawParams) -> Conformance:
    """The law of each batch against its UAVs' laws one by one, within BATCH_TOLERANCE."""
    worst = max((batch_difference(o, params) for o in observations), default=0.0)
    holds = worst <= BATCH_TOLERANCE
    count = sum(o.size for o in observations)
    detail = f"{count} UAV-steps of the flight: largest difference {worst:.3g} (limit {BATCH_TOLERANCE:g})"
    return Conformance("batch = one by one", holds, detail)


def within_limits(observations: list[Observation], params: law.LawParams, rng: np.random.Generator) -> Conformance:
    """The law's commands for the observations, and for RANDOM_OBSERVATIONS spoilt copies of them, within the
    limits (:func:`limit_violations`)."""
    flown = sum(limit_violations(o, law.step(o, params), params) for o in observations)
    spoilt = [garbage(observations[k % len(observations)], rng) for k in range(RANDOM_OBSERVATIONS)]
    bad = sum(limit_violations(o, law.step(o, params), params) for o in spoilt)
    commands = sum(o.size for o in observations) + sum(o.size for o in spoilt)
    holds = flown == 0 and bad == 0
    detail = (
        f"{commands} commands ({RANDOM_OBSERVATIONS} batches with NaN, inf and huge values in them): "
        f"{flown + bad} outside [v_min, v_max] or turning more than dtheta_max"
    )
    return Conformance("outputs within the limits", holds, detail)


def deep_checks(mission: Mission, seed: int = 0) -> list[Conformance]:
    """Every conformance check of the mission, the random observations drawn from ``seed``."""
    flight = sim.run(mission).trajectory
    observations = flight_observations(mission, traj=flight)
    rng = np.random.default_rng(seed)
    return [
        determinism(mission, flight),
        batch_equals_singles(observations, mission.law),
        within_limits(observations, mission.law, rng),
    ]

"""The conformance checks of `swarm check --deep` (swarm/run/conformance.py): each can fail."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from swarm.core import law
from swarm.core.law import Command
from swarm.core.metrics import Trajectory
from swarm.mission import loader
from swarm.run import conformance

REGULAR = loader.load(Path(__file__).resolve().parents[2] / "missions" / "regular.yaml")


def test_a_uav_alone_sees_only_its_own_sightings() -> None:
    obs = conformance.flight_observations(REGULAR, samples=5)[2]
    for i in range(obs.size):
        one = conformance.single(obs, i)
        assert one.size == 1 and one.x_m[0] == obs.x_m[i]
        assert np.array_equal(one.uav_distance_m, obs.uav_distance_m[obs.uav_owner == i])
        assert np.all(one.uav_owner == 0)


def test_the_law_of_a_batch_is_the_law_of_each_uav() -> None:
    observations = conformance.flight_observations(REGULAR, samples=10)
    got = conformance.batch_equals_singles(observations, REGULAR.law)
    assert got.holds and "largest difference 0 " in got.detail


def test_commands_out_of_the_limits_are_counted() -> None:
    obs = conformance.flight_observations(REGULAR, samples=3)[1]
    p = REGULAR.law
    good = law.step(obs, p)
    assert conformance.limit_violations(obs, good, p) == 0
    speed = good.speed_m_s.copy()
    speed[0] = p.speed_max_m_s + 0.1
    speed[1] = np.nan
    heading = good.heading_rad.copy()
    heading[2] = obs.heading_rad[2] + p.max_turn_rad + 0.01
    heading[3] = 0.6 * math.pi  # facing away from the main heading
    assert conformance.limit_violations(obs, Command(heading, speed), p) == 4


def test_garbage_still_gives_commands_within_the_limits() -> None:
    observations = conformance.flight_observations(REGULAR, samples=5)
    got = conformance.within_limits(observations, REGULAR.law, np.random.default_rng(3))
    assert got.holds, got.detail
    spoilt = conformance.garbage(observations[0], np.random.default_rng(3))
    fields = [f.name for f in dataclasses.fields(spoilt) if f.name not in ("role", "uav_owner")]
    assert any(not np.all(np.isfinite(getattr(spoilt, f))) for f in fields)


def test_flights_that_differ_are_not_the_same() -> None:
    t = np.arange(3.0)
    a = Trajectory(t, np.zeros((3, 2)), np.zeros((3, 2)), np.zeros((3, 2)), np.ones((3, 2)))
    moved = a.x_m.copy()
    moved[2, 1] = 1e-15
    b = dataclasses.replace(a, x_m=moved)
    assert conformance._same(a, a) and not conformance._same(a, b)

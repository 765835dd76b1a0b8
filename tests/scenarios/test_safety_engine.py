"""The safety filter in the in-process engine: the paper kept in lockstep, and the faults the engine models
(a copter's velocity loop, wind, GPS noise) flown without a collision."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import pytest
import yaml

from swarm.core import metrics
from swarm.mission import loader as mission
from swarm.run import sim

MISSIONS = Path(__file__).resolve().parents[2] / "missions"

pytestmark = pytest.mark.scenario


def flown(name: str, override: dict[str, Any]) -> dict[str, Any]:
    d = yaml.safe_load((MISSIONS / f"{name}.yaml").read_text())

    def merge(a: dict[str, Any], b: dict[str, Any]) -> None:
        for k, v in b.items():
            if isinstance(v, dict) and isinstance(a.get(k), dict):
                merge(a[k], v)
            else:
                a[k] = copy.deepcopy(v)

    merge(d, override)
    m = mission.from_dict(d, str(MISSIONS / f"{name}.yaml"))
    run = sim.run(m)
    res = metrics.evaluate(run.trajectory, m.task)
    res["safety"] = run.safety
    res["safety_radius_m"] = m.safety_radius_m
    return res


# The valley's frame is north-east for the shipped missions (site bearing 0): +y, across the valley, is west.
ACROSS_1_M_S = {"wind": {"mean_east_m_s": -1.0, "sigma_m_s": 0.2}}


@pytest.mark.parametrize(
    ("name", "override"),
    [
        ("regular", {"vehicle": {"velocity_loop": "arducopter"}}),
        ("regular", {"faults": {"gps": {"sigma_m": 0.5}, "wind": {"sigma_m_s": 0.3}}}),
        ("regular", {"vehicle": {"velocity_loop": "arducopter"}, "faults": {"gps": {"sigma_m": 0.5}, **ACROSS_1_M_S}}),
        # The U-valley's end wall: a copter that brakes at 1 m/s^2 must start to stop 3.6 m before it.
        ("u_valley", {"vehicle": {"velocity_loop": {"preset": "arducopter", "accel_max_m_s2": 1.0}}}),
    ],
    ids=["arducopter-loop", "gps-gusts", "loop-gps-wind", "u-valley-accel-1"],
)
def test_the_engine_flies_the_faults_it_models_without_a_collision(name: str, override: dict[str, Any]) -> None:
    res = flown(name, override)
    assert res["collisions"] == 0, res["collision_episodes"][:3]
    assert res["min_separation"] >= res["safety_radius_m"]
    assert res["coverage"] >= 0.99
    assert sum(t.interventions for t in res["safety"].values()) > 0  # the filter had work to do


def test_without_the_filter_the_same_faults_collide() -> None:
    res = flown("regular", {"vehicle": {"velocity_loop": "arducopter"}, "safety": {"filter": False}})
    assert res["collisions"] > 0


def test_the_paper_is_kept_with_the_filter() -> None:
    on, off = flown("regular", {}), flown("regular", {"safety": {"filter": False}})
    assert on["collisions"] == 0 and on["min_separation"] >= 1.0 and on["coverage"] >= 0.9999
    assert sum(t.infeasible for t in on["safety"].values()) == 0
    assert off["safety"] is None
    for name in ("u_valley", "too_few"):
        a, b = flown(name, {}), flown(name, {"safety": {"filter": False}})
        assert a["collisions"] == 0
        assert abs(a["coverage"] - b["coverage"]) <= 0.005
    assert flown("too_few_wide", {})["collisions"] == 0

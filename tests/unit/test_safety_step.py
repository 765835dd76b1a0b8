"""The safety step (swarm.node.safety_step): the law's command through the filter with this step's margins."""

from __future__ import annotations

import numpy as np
import pytest

from swarm.core import containment
from swarm.core.law import Command
from swarm.core.sensing import BorderPoints
from swarm.mission import loader
from swarm.node import safety_step
from swarm.node.view import Near, View
from tests.conftest import MISSIONS


def flown(v: View, command: Command, *, lossy: bool = False, lockstep: bool = True) -> safety_step.Filtered:
    m = loader.load(MISSIONS / "regular.yaml")
    return safety_step.filter_step(
        m,
        v,
        command,
        Command(np.array([0.0]), np.array([1.2])),
        0.0,
        contained=containment.Containment(),
        position_time_s=10.0,
        latency_s=0.0,
        hold_periods=1.0,
        lossy=lossy,
        setpoint_timeout_s=3.0,
        expected=None,
        residual_m=0.0,
        flown_velocity=(1.2, 0.0),
        heading_rad=0.0,
        lockstep=lockstep,
        trace=True,
    )


def alone(*near: Near) -> View:
    return View(0.0, 0.0, BorderPoints(None, None), [(u.x_m, u.y_m) for u in near], None, None, None, near=list(near))


def test_a_uav_alone_flies_the_laws_command() -> None:
    command = Command(np.array([0.1]), np.array([1.2]))
    out = flown(alone(), command)
    assert not out.corrected and out.correction_m_s == 0.0 and not out.infeasible
    assert float(out.command.speed_m_s[0]) == pytest.approx(1.2)
    assert out.trace["law"] == [0.1, 1.2] and out.trace["near"] == []


def test_a_hovering_vehicle_just_ahead_is_not_flown_into() -> None:
    obstacle = Near(2.5, 0.0, 0.0, 0.0, 0.0, 0.0, False)
    out = flown(alone(obstacle), Command(np.array([0.0]), np.array([2.5])))
    assert out.corrected and float(out.command.speed_m_s[0]) < 2.5


def test_on_a_lossy_link_any_command_may_fly_until_the_setpoint_timeout_so_the_speed_is_capped() -> None:
    command = Command(np.array([0.0]), np.array([2.5]))
    clean, lossy = flown(alone(), command), flown(alone(), command, lossy=True)
    assert float(lossy.command.speed_m_s[0]) < float(clean.command.speed_m_s[0])
    assert lossy.corrected and lossy.trace["hold_periods"] == pytest.approx(3.0 / 0.5)

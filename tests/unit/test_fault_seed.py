"""One seed for a run's faults: ``--fault-seed``, else the mission's ``faults.seed``, for every generator (the
peer links in each controller, whichever faults they fly; the MAVLink relays; the stub's wind and GPS noise)."""

from __future__ import annotations

import argparse

from swarm import cli
from swarm.mission import loader as mission
from tests.unit.test_mission import variant

MISSION = mission.from_dict(variant({"faults": {"seed": 4, "peer": {"loss": 0.1}}}), "m.yaml")


def run(*flags: str) -> argparse.Namespace:
    return cli.build_parser().parse_args(["run", "m.yaml", *flags])


def controller(*flags: str) -> argparse.Namespace:
    return cli.build_parser().parse_args(["controller", "m.yaml", "--uav", "1", *flags])


def test_without_the_flag_every_generator_takes_the_missions_seed() -> None:
    args = run()
    assert cli.fault_seed(args, MISSION) == 4  # the relays'
    assert "--fault-seed" not in cli._fault_argv(args) and "--fault-seed" not in cli._stub_argv(args)
    assert cli.fault_seed(controller(), MISSION) == 4  # each controller's, from the same mission
    # Peer faults from the flags, no seed given: the mission's still (it was 0 in the controllers, 4 in the relays).
    assert cli._fault_argv(run("--peer-loss", "0.2")) == ["--peer-loss", "0.2"]
    assert cli.fault_seed(controller("--peer-loss", "0.2"), MISSION) == 4


def test_the_flag_reaches_the_controllers_even_when_the_mission_has_its_own_peer_faults() -> None:
    args = run("--fault-seed", "9")
    assert cli.fault_seed(args, MISSION) == 9
    # Before: dropped for the controllers when no peer-fault flag was given, so they flew faults.peer on seed 4.
    assert cli._fault_argv(args) == ["--fault-seed", "9"]
    assert cli.fault_seed(controller(*cli._fault_argv(args)), MISSION) == 9
    assert cli._stub_argv(args) == ["--fault-seed", "9"]  # the stub's wind and GPS noise
    assert cli._fault_argv(run("--peer-loss", "0.2", "--fault-seed", "0")) == [
        "--peer-loss",
        "0.2",
        "--fault-seed",
        "0",
    ]

"""The view's fusion (swarm.node.view.fuse): the sensor's traffic first, then the peers' states, dead-reckoned."""

from __future__ import annotations

import pytest

from swarm.core import frames
from swarm.core.law import Role
from swarm.mavlink.link import Telemetry, Traffic
from swarm.net.protocol import PeerState, StateFlags
from swarm.node import view

SITE = frames.Site()


def seeing(uav: int, role: Role, lockstep: bool = True) -> view.Seeing:
    return view.Seeing(
        uav=uav,
        n=4,
        role=role,
        lockstep=lockstep,
        site=SITE,
        sensing_radius_m=7.0,
        sync_range_m=20.0,
        speed_min_m_s=0.5,
    )


def traffic(icao: int, x_m: float, y_m: float, speed_m_s: float, seq: int) -> Traffic:
    n, e = frames.valley_to_ned(SITE, x_m, y_m)
    lat, lon = frames.ned_to_geodetic(SITE, n, e)
    yaw = float(frames.heading_to_yaw(SITE, 0.0))  # flying along +x
    return Traffic(icao, float(lat), float(lon), 0.0, seq, speed_m_s, yaw)


def state(sender: int, x_m: float, y_m: float, step: int, sysid: int = 0) -> PeerState:
    return PeerState(
        sender, 0, step, step * 0.5, x_m, y_m, 0.0, 1.0, StateFlags.AIRBORNE | StateFlags.FLYING_LAW, sysid
    )


def cooperating(st: PeerState) -> bool:
    return bool(st.flags & StateFlags.FLYING_LAW)


def nobody_released(j: int) -> bool:
    return False


def older_than_a_step_and_a_half(j: int, age_s: float) -> bool:
    return age_s > 0.75


def test_the_sensor_first_a_hovering_vehicle_is_an_obstacle_and_a_peer_only_heard_is_dead_reckoned() -> None:
    tel = Telemetry(system_id=2, position_seq=5)
    tel.traffic = {
        1: traffic(1, 3.0, 0.0, 1.0, seq=4),  # peer 1's vehicle, this burst
        9: traffic(9, 0.0, 3.0, 0.0, seq=4),  # a vehicle that hovers: its controller is gone
        8: traffic(8, 1.0, 1.0, 1.0, seq=2),  # an old report: not this burst's
        2: traffic(2, 0.0, 0.0, 1.0, seq=4),  # our own vehicle
    }
    newest = {1: state(1, 3.0, 0.0, 10, sysid=1), 3: state(3, -2.0, -2.0, 9)}
    ages = {1: 0.0, 3: 0.5}
    got = view.fuse(
        seeing(2, Role.MIDDLE),
        tel,
        (0.0, 0.0),
        (0.0, 0.0),
        0.0,
        newest,
        ages,
        newest,
        {1, 3},
        cooperating,
        nobody_released,
        older_than_a_step_and_a_half,
    )
    assert got.stopped == [pytest.approx((0.0, 3.0), abs=1e-6)]
    assert got.heard[1] == pytest.approx((3.0, 0.0), abs=1e-6)  # its state: of this step
    assert got.heard[3] == pytest.approx((-2.0 + 0.5, -2.0))  # half a second along its command
    assert len(got.sensed) == 3 and len(got.near) == 3  # the peer's vehicle, the obstacle, peer 3 from its state
    by_place = {(round(u.x_m, 3), round(u.y_m, 3)): u for u in got.near}
    assert not by_place[(0.0, 3.0)].cooperating and by_place[(3.0, 0.0)].cooperating
    assert by_place[(-1.5, -2.0)].age_s == 0.5
    assert got.missed_steps == 0 and got.ages_s == [0.0, 0.5] and got.partner is None


def test_a_peer_that_missed_a_step_is_kept_clear_of_where_it_is_and_not_trusted_to_cooperate() -> None:
    tel = Telemetry(system_id=2, position_seq=5)
    tel.traffic = {1: traffic(1, 3.0, 0.0, 1.0, seq=4)}
    newest = {1: state(1, 2.0, 0.0, 8, sysid=1)}
    ages = {1: 1.0}  # two steps old
    got = view.fuse(
        seeing(2, Role.MIDDLE),
        tel,
        (0.0, 0.0),
        (0.0, 0.0),
        0.0,
        newest,
        ages,
        newest,
        {1},
        cooperating,
        nobody_released,
        older_than_a_step_and_a_half,
    )
    assert got.missed_steps == 1
    assert [u.cooperating for u in got.near] == [False, False]  # where it is, and where it goes
    assert got.heard[1] == pytest.approx((3.0, 0.0), abs=1e-6)  # the sensor's position, not its old state
    # In lockstep a peer not waited for may merely not have been read yet: nothing is concluded.
    got = view.fuse(
        seeing(2, Role.MIDDLE),
        tel,
        (0.0, 0.0),
        (0.0, 0.0),
        0.0,
        newest,
        ages,
        newest,
        set(),
        cooperating,
        nobody_released,
        older_than_a_step_and_a_half,
    )
    assert got.missed_steps == 0


def test_the_extremes_partner_is_the_other_extreme_within_sync_range_unless_it_let_go() -> None:
    tel = Telemetry(system_id=1, position_seq=1)
    newest = {4: state(4, 0.0, -15.0, 10)}
    ages = {4: 0.0}
    got = view.fuse(
        seeing(1, Role.UPPER),
        tel,
        (0.0, 0.0),
        (0.0, 0.0),
        0.0,
        newest,
        ages,
        newest,
        set(),
        cooperating,
        nobody_released,
        older_than_a_step_and_a_half,
    )
    assert got.partner == pytest.approx((0.0, -15.0))
    assert got.sensed == []  # beyond R_s: a partner, not a neighbour
    got = view.fuse(
        seeing(1, Role.UPPER),
        tel,
        (0.0, 0.0),
        (0.0, 0.0),
        0.0,
        newest,
        ages,
        newest,
        set(),
        cooperating,
        {4}.__contains__,
        older_than_a_step_and_a_half,
    )
    assert got.partner is None

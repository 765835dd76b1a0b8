"""The controller's telemetry cache and observation building, fed with real pymavlink messages."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm.core import frames, law
from swarm.core.law import Command, Role
from swarm.core.sensing import Beam, BorderPoints
from swarm.mavlink.link import Telemetry, beam_yaw_offset, mavlink
from swarm.node import view as node_view
from tests.conftest import MISSIONS

MAV = mavlink.MAVLink(None, srcSystem=3, srcComponent=1)


def packed(msg: object) -> object:
    """Encode and decode a message, as it crosses a real link."""
    data = msg.pack(MAV)
    parser = mavlink.MAVLink(None)
    (got,) = parser.parse_buffer(data)
    return got


def test_telemetry_tracks_heartbeat_position_attitude_and_prearm() -> None:
    t = Telemetry(system_id=3)
    hb = mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_QUADROTOR,
        mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
        mavlink.MAV_MODE_FLAG_SAFETY_ARMED | 1,
        4,
        mavlink.MAV_STATE_ACTIVE,
        3,
    )
    t.ingest(packed(hb), 10.0)
    assert t.armed and t.custom_mode == 4 and not t.is_px4 and t.heartbeat_s == 10.0
    t.ingest(
        packed(mavlink.MAVLink_global_position_int_message(1500, -353632610, 1491652300, 10000, 10000, 0, 0, 0, 9000)),
        10.1,
    )
    assert t.position_time_ms == 1500 and t.lat_deg == pytest.approx(-35.363261)
    assert t.relative_alt_m == pytest.approx(10.0)
    t.ingest(packed(mavlink.MAVLink_attitude_message(1500, 0, 0, 1.25, 0, 0, 0)), 10.1)
    assert t.yaw_rad == pytest.approx(1.25)
    pre = mavlink.MAV_SYS_STATUS_PREARM_CHECK
    # present, enabled, health: the prearm bit in health means the checks pass
    t.ingest(packed(mavlink.MAVLink_sys_status_message(pre, pre, 0, 0, 12000, -1, -1, 0, 0, 0, 0, 0, 0)), 10.2)
    assert not t.armable
    t.ingest(packed(mavlink.MAVLink_sys_status_message(pre, pre, pre, 0, 12000, -1, -1, 0, 0, 0, 0, 0, 0)), 10.3)
    assert t.armable
    t.ingest(packed(mavlink.MAVLink_sys_status_message(0, 0, 0, 0, 12000, -1, -1, 0, 0, 0, 0, 0, 0)), 10.4)
    assert t.armable  # an autopilot that does not report prearm checks at all


def test_distance_sensor_beams_and_out_of_range() -> None:
    t = Telemetry(system_id=3)
    for beam, (orient, cm) in enumerate([(0, 350), (2, 701), (100, 200)]):
        quat = [math.cos(-math.pi / 8), 0, 0, math.sin(-math.pi / 8)] if orient == 100 else [0, 0, 0, 0]
        msg = mavlink.MAVLink_distance_sensor_message(2000, 10, 700, cm, 0, beam, orient, 255, 0, 0, quat, 0)
        t.ingest(packed(msg), 1.0)
    assert t.beams[0].distance_m == pytest.approx(3.5) and t.beams[0].yaw_offset_rad == 0.0
    assert t.beams[1].distance_m is None and t.beams[1].yaw_offset_rad == pytest.approx(math.pi / 2)
    assert t.beams[2].yaw_offset_rad == pytest.approx(-math.pi / 4)
    assert t.ring_complete(2000) and not t.ring_complete(2500)


def test_beam_orientations() -> None:
    assert beam_yaw_offset(7, None) == pytest.approx(7 * math.pi / 4)
    assert beam_yaw_offset(24, None) is None  # PITCH_90 etc.: not a horizontal beam
    assert beam_yaw_offset(100, [math.nan, 0, 0, 0]) is None
    assert beam_yaw_offset(100, [0, 0, 0, 0]) is None


def test_adsb_traffic_needs_valid_coordinates() -> None:
    t = Telemetry(system_id=3)
    good = mavlink.MAVLink_adsb_vehicle_message(
        5, -353632000, 1491652000, 0, 10000, 0, 0, 0, b"UAV5", 0, 1, mavlink.ADSB_FLAGS_VALID_COORDS, 0
    )
    bad = mavlink.MAVLink_adsb_vehicle_message(6, 0, 0, 0, 0, 0, 0, 0, b"UAV6", 0, 1, 0, 0)
    t.ingest(packed(good), 2.0)
    t.ingest(packed(bad), 2.0)
    assert list(t.traffic) == [5] and t.traffic[5].received_s == 2.0


def test_beams_turn_into_the_valley_frame() -> None:
    t = Telemetry(system_id=3)
    for beam, orient in enumerate([0, 2, 4, 6]):
        t.ingest(packed(mavlink.MAVLink_distance_sensor_message(0, 10, 700, 300, 0, beam, orient, 255)), 0.0)
    beams = node_view.beams_in_valley_frame(t, heading_rad=0.3)
    # clockwise yaw offsets 0, 90, 180, 270 degrees: valley directions 0.3, 0.3 - pi/2, ...
    assert [b.direction_rad for b in beams] == pytest.approx(
        [0.3, 0.3 - math.pi / 2, 0.3 - math.pi, 0.3 - 1.5 * math.pi]
    )


def test_observation_matches_what_the_engine_builds() -> None:
    view = node_view.View(
        x_m=10.0,
        y_m=2.0,
        borders=BorderPoints((10.0, 6.0), None),
        uavs=[(12.0, 3.0)],
        prev=(8.0, 7.0),
        next=(9.0, -3.0),
        partner=None,
    )
    previous = Command(np.array([0.1]), np.array([1.0]))
    obs = node_view.observation_for(view, Role.MIDDLE, previous)
    want = law.observe(
        x_m=[10.0],
        y_m=[2.0],
        heading_rad=[0.1],
        speed_m_s=[1.0],
        role=[0],
        upper_x_m=[10.0],
        upper_y_m=[6.0],
        prev_x_m=[8.0],
        prev_y_m=[7.0],
        next_x_m=[9.0],
        next_y_m=[-3.0],
        uav_owner=[0],
        uav_x_m=[12.0],
        uav_y_m=[3.0],
    )
    params = law.LawParams(5, 3.5, 0.5, 2.5, 1.2, math.pi / 4)
    a, b = law.step(obs, params), law.step(want, params)
    assert a.heading_rad[0] == b.heading_rad[0] and a.speed_m_s[0] == b.speed_m_s[0]
    assert obs.upper_distance_m[0] == pytest.approx(4.0) and math.isnan(obs.lower_distance_m[0])


def test_map_borders_are_the_ideal_sensor() -> None:
    from swarm.mission import loader as mission

    m = mission.load(MISSIONS / "regular.yaml")
    got = node_view.map_borders(m, 0.0, 23.5)
    assert got.upper is not None and math.hypot(got.upper[0], got.upper[1] - 23.5) <= 3.5 + 1e-9
    assert got.lower is None
    site = m.site
    n, e = frames.valley_to_ned(site, 5.0, 1.0)
    assert frames.ned_to_valley(site, n, e)[0] == pytest.approx(5.0)


def test_system_time_gives_gps_time_only_when_it_is_gps_time() -> None:
    t = Telemetry(system_id=3)
    t.ingest(packed(mavlink.MAVLink_system_time_message(0, 5000)), 1.0)  # ArduPilot without a fix
    assert t.gps_offset_us is None
    t.ingest(packed(mavlink.MAVLink_system_time_message(1_700_000_000_000_000, 5000)), 2.0)
    assert t.gps_offset_us == 1_700_000_000_000_000 - 5_000_000


def test_timesync_answers_feed_the_clock_estimator_and_others_are_counted() -> None:
    t = Telemetry(system_id=3)
    t.timesync_asked.append(10_000_000_000)  # our request, sent at 10 s on our clock
    t.ingest(packed(mavlink.MAVLink_timesync_message(0, 123)), 10.0)  # the autopilot's own request: not ours
    t.ingest(packed(mavlink.MAVLink_timesync_message(77_000_000_000, 999)), 10.0)  # an answer to someone else
    assert t.counts["timesync_not_ours"] == 1 and not t.timesync.synced
    t.ingest(packed(mavlink.MAVLink_timesync_message(77_010_000_000, 10_000_000_000)), 10.02)
    assert t.timesync.remote_at(10.01) == pytest.approx(77.01)
    assert not t.timesync_asked  # answered once: a replay of it is not ours either
    # A position report in hand is a bound: the autopilot's clock is not behind its stamp.
    t.ingest(packed(mavlink.MAVLink_global_position_int_message(80_000, 0, 0, 0, 0, 0, 0, 0, 0)), 10.5)
    assert t.timesync.remote_at(10.5) == pytest.approx(80.0)


def test_adsb_traffic_carries_its_course_when_valid() -> None:
    t = Telemetry(system_id=3)
    flags = mavlink.ADSB_FLAGS_VALID_COORDS | mavlink.ADSB_FLAGS_VALID_VELOCITY | mavlink.ADSB_FLAGS_VALID_HEADING
    msg = mavlink.MAVLink_adsb_vehicle_message(5, 1, 2, 0, 0, 9000, 150, 0, b"UAV5", 0, 0, flags, 0)
    t.ingest(packed(msg), 1.0)
    assert t.traffic[5].yaw_rad == pytest.approx(math.pi / 2) and t.traffic[5].speed_m_s == pytest.approx(1.5)
    no_course = flags & ~mavlink.ADSB_FLAGS_VALID_HEADING
    msg = mavlink.MAVLink_adsb_vehicle_message(6, 1, 2, 0, 0, 9000, 150, 0, b"UAV6", 0, 0, no_course, 0)
    t.ingest(packed(msg), 1.0)
    assert math.isnan(t.traffic[6].yaw_rad)


def _position(t: Telemetry, time_ms: int, hdg_cdeg: int) -> None:
    msg = mavlink.MAVLink_global_position_int_message(time_ms, -353632610, 1491652300, 10000, 10000, 0, 0, 0, hdg_cdeg)
    t.ingest(packed(msg), time_ms / 1000.0)


def _beam(t: Telemetry, time_ms: int, beam: int, cm: int) -> None:
    # An 8-beam ring: orientation j is j * 45 degrees clockwise from the nose.
    t.ingest(packed(mavlink.MAVLink_distance_sensor_message(time_ms, 10, 700, cm, 0, beam, beam, 255)), 0.0)


def test_each_beam_is_placed_by_its_own_time() -> None:
    """A burst read as it arrives: this step's position (heading north, the valley's +x, from its hdg: the
    ATTITUDE was lost) and the beams 0-3 of this burst, the beams 4-7 of the last one, taken 1 m further back
    along x and before the vehicle turned. Each beam's hit is where the border really is, seen from here."""
    site = frames.Site()
    t = Telemetry(system_id=3)
    _position(t, 1000, 9000)  # the last burst: heading east (valley -y), the UAV at x = -1
    for beam in range(8):
        _beam(t, 1000, beam, 200)
    _position(t, 1500, 0)  # this one: heading north, at x = 0
    for beam in range(4):
        _beam(t, 1500, beam, 300)
    fixes = {1000: (-1.0, 0.0), 1500: (0.0, 0.0)}

    def hits(ring: list[Beam]) -> list[float]:
        """The hits as seen from here, sorted, flattened (x, y, x, y, ...)."""
        pts = sorted(
            (round(b.distance_m * math.cos(b.direction_rad), 6), round(b.distance_m * math.sin(b.direction_rad), 6))
            for b in ring
            if b.distance_m is not None
        )
        return [c for p in pts for c in p]

    def flat(points: list[tuple[float, float]]) -> list[float]:
        return [round(c, 6) for p in sorted((round(x, 6), round(y, 6)) for x, y in points) for c in p]

    ring = node_view.beams_in_valley_frame(t, 0.0, within_ms=250.0, site=site, fixes=fixes)
    # This burst's beams 0-3, 3 m from here at 0, -45, -90, -135 degrees; the last one's beams 4-7, clockwise
    # from a nose east (valley -y): west (+y), north-west, north (+x), north-east, 2 m from (-1, 0).
    d = 3.0 / math.sqrt(2.0)
    s2 = 2.0 / math.sqrt(2.0)
    want = [(3.0, 0.0), (d, -d), (0.0, -3.0), (-d, -d), (-1.0, 2.0), (-1.0 + s2, s2), (1.0, 0.0), (-1.0 + s2, -s2)]
    assert hits(ring) == pytest.approx(flat(want), abs=1e-5)
    bearings = [b.direction_rad % (2 * math.pi) for b in ring]
    assert bearings == sorted(bearings)  # seen from elsewhere: the ring in the order of the bearings
    # Its position report lost, where it was taken from is dead-reckoned back along the velocity (2 m/s
    # along x for 0.5 s); without a velocity either, an old beam reads as unknown, not as a border where
    # there is none.
    here = {1500: (0.0, 0.0)}
    ring = node_view.beams_in_valley_frame(t, 0.0, within_ms=250.0, site=site, fixes=here, velocity=(2.0, 0.0))
    assert hits(ring) == pytest.approx(flat(want), abs=1e-5)
    ring = node_view.beams_in_valley_frame(t, 0.0, within_ms=250.0, site=site, fixes=here)
    assert hits(ring) == pytest.approx(flat(want[:4]), abs=1e-5)

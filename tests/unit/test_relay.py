from __future__ import annotations

from swarm.link import mavlink
from swarm.relay import Cut, position_time_ms

MAV = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)


def frame(msg: object) -> bytes:
    return bytes(msg.pack(MAV))


def test_position_time_is_read_from_frame_headers() -> None:
    gpi = frame(mavlink.MAVLink_global_position_int_message(123456, 1, 2, 3, 4, 5, 6, 7, 8))
    att = frame(mavlink.MAVLink_attitude_message(999, 0, 0, 0, 0, 0, 0))
    assert position_time_ms(gpi) == 123456
    assert position_time_ms(att) is None
    assert position_time_ms(att + gpi) == 123456
    assert position_time_ms(gpi[:-3]) is None  # truncated
    assert position_time_ms(b"") is None and position_time_ms(b"\xfd\x01") is None


def test_cut_window() -> None:
    cut = Cut(from_ms=50_000, for_ms=5_000)
    assert not cut.active(None) and not cut.active(49_999)
    assert cut.active(50_000) and cut.active(54_999)
    assert not cut.active(55_000)

from __future__ import annotations

import contextlib
import math
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm.core.heading import HeadingEpoch
from swarm.core.plan import Beacon
from swarm.core.virtual import BorderSample
from swarm.net import protocol
from swarm.net.peers import PeerTable, Verdict
from swarm.net.protocol import DecodeError, PeerState, StateFlags

KEY = bytes(range(32))


def state(sender: int = 3, seq: int = 7, time_s: float = 12.5, **kw: object) -> PeerState:
    base = {
        "step": 25,
        "x_m": 10.25,
        "y_m": -3.5,
        "heading_rad": 0.25,
        "speed_m_s": 1.5,
        "flags": StateFlags.AIRBORNE | StateFlags.FLYING_LAW,
    }
    base.update(kw)
    return PeerState(sender=sender, seq=seq, time_s=time_s, **base)


def test_round_trip_without_and_with_a_key() -> None:
    s = state()
    plain = s.to_bytes()
    assert len(plain) == 12 + 40 and plain[:2] == b"VS" and plain[2] == 1
    assert PeerState.from_bytes(plain) == s
    signed = s.to_bytes(KEY)
    assert len(signed) == len(plain) + protocol.MAC_SIZE
    assert PeerState.from_bytes(signed, KEY) == s
    assert PeerState.from_bytes(signed) == s  # no key: accepted unchecked


def test_layout_is_the_documented_one() -> None:
    data = state(sender=258, seq=0x01020304).to_bytes()
    assert data[6:8] == (258).to_bytes(2, "little")
    assert data[8:12] == bytes([4, 3, 2, 1])
    step, time_s, x, *_ = struct.unpack_from("<Iddd", data, 12)
    assert (step, time_s, x) == (25, 12.5, 10.25)


@pytest.mark.parametrize(
    ("mutate", "reason"),
    [
        (lambda d: d[:10], "short"),
        (lambda d: b"XX" + d[2:], "magic"),
        (lambda d: d[:2] + b"\x02" + d[3:], "version"),
        (lambda d: d[:3] + b"\x09" + d[4:], "kind"),
        (lambda d: d[:4] + b"\x80" + d[5:], "flags"),
        (lambda d: d + b"\x00", "length"),
        (lambda d: d[:6] + b"\x00\x00" + d[8:], "sender"),
        (lambda d: d[:24] + struct.pack("<d", math.nan) + d[32:], "value"),
        (lambda d: d[:44] + struct.pack("<f", -1.0) + d[48:], "value"),
        (lambda d: d * 20, "size"),
    ],
)
def test_bad_datagrams_are_typed_errors(mutate: object, reason: str) -> None:
    with pytest.raises(DecodeError) as info:
        protocol.decode(mutate(state().to_bytes()))
    assert info.value.reason == reason


def test_a_keyed_receiver_rejects_unsigned_and_forged_messages() -> None:
    with pytest.raises(DecodeError, match="unsigned"):
        protocol.decode(state().to_bytes(), KEY)
    forged = bytearray(state().to_bytes(KEY))
    forged[20] ^= 0x01  # move the sender's x, keep the old MAC
    with pytest.raises(DecodeError, match="mac"):
        protocol.decode(bytes(forged), KEY)
    with pytest.raises(DecodeError, match="mac"):
        protocol.decode(state().to_bytes(b"another key" * 3), KEY)


@settings(max_examples=2000, deadline=None)
@given(st.binary(max_size=200))
def test_random_bytes_never_raise_anything_but_decode_error(data: bytes) -> None:
    with contextlib.suppress(DecodeError):
        protocol.decode(data, KEY if data[:1] == b"\x01" else None)


@settings(max_examples=1000, deadline=None)
@given(st.integers(0, 52 - 1), st.integers(0, 255), st.booleans())
def test_mutated_datagrams_never_raise_anything_but_decode_error(pos: int, value: int, keyed: bool) -> None:
    data = bytearray(state().to_bytes(KEY if keyed else None))
    data[pos] = value
    try:
        got = protocol.decode(bytes(data), KEY if keyed else None)
    except DecodeError:
        return
    assert isinstance(got, PeerState)


@given(
    st.integers(1, 0xFFFF),
    st.integers(0, 2**32 - 1),
    st.integers(0, 2**32 - 1),
    st.floats(-1e6, 1e6),
    st.floats(-1e6, 1e6),
    st.floats(-1e6, 1e6),
    st.floats(-3.0, 3.0, width=32),
    st.floats(0, 100, width=32),
)
def test_any_state_round_trips(
    sender: int, seq: int, step: int, t: float, x: float, y: float, h: float, v: float
) -> None:
    s = PeerState(sender, seq, step, t, x, y, h, v, StateFlags.AIRBORNE)
    assert PeerState.from_bytes(s.to_bytes(KEY), KEY) == s


# -- STATE_PLAN: a state with its sender's plan beacon --------------------------------------------


def beacon(sample: bool = True) -> Beacon:
    return Beacon(
        sender=3,
        step=24,
        heading=HeadingEpoch(2, 1.25, 1),
        law_on=True,
        sample=BorderSample(3, 24, 0, 10.5, -1.25, 10.5, -6.0) if sample else None,
    )


@pytest.mark.parametrize("sample", [True, False])
def test_a_plan_beacon_round_trips_after_the_state(sample: bool) -> None:
    s = state(beacon=beacon(sample))
    data = s.to_bytes(KEY)
    assert data[3] == protocol.Kind.STATE_PLAN and len(data) == 12 + 40 + 60 + protocol.MAC_SIZE
    plain = state().to_bytes(KEY)
    assert data[:52] == plain[:3] + b"\x02" + plain[4:52]  # the STATE part as in a STATE
    assert protocol.decode(data, KEY) == s


@pytest.mark.parametrize(
    ("offset", "value", "detail"),
    [
        (12 + 40 + 18, struct.pack("<H", 0x80), "flags"),  # unknown plan flag
        (12 + 40 + 8, struct.pack("<d", math.inf), "main heading"),
        (12 + 40 + 4, struct.pack("<I", 5_000_000), "main heading"),  # an absurd epoch
        (12 + 40 + 16, struct.pack("<H", 0), "proposer"),  # a changed heading nobody proposed
        (12 + 40 + 28, struct.pack("<d", math.nan), "border sample"),
    ],
)
def test_bad_plan_beacons_are_typed_errors(offset: int, value: bytes, detail: str) -> None:
    data = bytearray(state(beacon=beacon()).to_bytes())
    data[offset : offset + len(value)] = value
    with pytest.raises(DecodeError, match=detail) as info:
        protocol.decode(bytes(data))
    assert info.value.reason == "plan"


def test_a_state_plan_cut_to_a_state_is_rejected() -> None:
    data = state(beacon=beacon()).to_bytes()
    with pytest.raises(DecodeError, match="length"):
        protocol.decode(data[:52])


@settings(max_examples=1000, deadline=None)
@given(st.integers(0, 112 - 1), st.integers(0, 255))
def test_mutated_plan_datagrams_never_raise_anything_but_decode_error(pos: int, value: int) -> None:
    data = bytearray(state(beacon=beacon()).to_bytes())
    data[pos] = value
    with contextlib.suppress(DecodeError):
        got = protocol.decode(bytes(data))
        assert got.beacon is None or got.beacon.sender == got.sender


# -- the peer table ------------------------------------------------------------------------------


def table() -> PeerTable:
    return PeerTable(own=2, swarm_size=6, max_age_s=1.5)


def test_table_drops_duplicates_old_self_and_strangers() -> None:
    t = table()
    assert t.ingest(state(seq=5), 0.0) is Verdict.ACCEPTED
    assert t.ingest(state(seq=5), 0.1) is Verdict.DUPLICATE
    assert t.ingest(state(seq=4, time_s=12.0), 0.2) is Verdict.OLD
    assert t.ingest(state(seq=6, time_s=13.0), 0.3) is Verdict.ACCEPTED
    assert t.ingest(state(sender=2), 0.3) is Verdict.SELF
    assert t.ingest(state(sender=9), 0.3) is Verdict.UNKNOWN
    assert t.counts == {"accepted": 2, "duplicate": 1, "old": 1, "self": 1, "unknown": 1}
    newest = t.fresh(3, 0.5)
    assert newest is not None and newest.seq == 6


def test_table_ages_states_out() -> None:
    t = table()
    t.ingest(state(), 10.0)
    assert t.fresh(3, 11.4) is not None
    assert t.fresh(3, 11.6) is None
    assert t.stale(11.6) == [3]
    assert t.newest(3) is not None and t.heard() == [3]
    assert t.fresh(4, 11.0) is None


def test_a_restarted_sender_is_heard_again_but_a_replay_is_not() -> None:
    t = table()
    t.ingest(state(seq=900, time_s=100.0), 0.0)
    assert t.ingest(state(seq=899, time_s=99.5), 0.1) is Verdict.OLD  # reordered
    assert t.ingest(state(seq=0, time_s=140.0), 0.2) is Verdict.ACCEPTED  # it rebooted
    assert t.ingest(state(seq=900, time_s=100.0), 0.3) is Verdict.OLD  # the old message replayed
    assert t.ingest(state(seq=1, time_s=140.0), 0.3) is Verdict.ACCEPTED  # a repeat within the step
    assert t.ingest(state(seq=5, time_s=140.5), 0.4) is Verdict.ACCEPTED
    assert t.counts["lost"] == 3


def test_the_autopilot_system_id_travels_with_the_state() -> None:
    s = PeerState(3, 1, 2, 1.0, 0.0, 0.0, 0.0, 1.0, StateFlags.NONE, autopilot_sysid=42)
    assert PeerState.from_bytes(s.to_bytes(KEY), KEY).autopilot_sysid == 42
    assert PeerState.from_bytes(state().to_bytes()).autopilot_sysid == 0  # unknown

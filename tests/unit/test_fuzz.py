"""100,000 random and mutated inputs to each decoder of ours: nothing but the typed errors (or a counted drop)
comes out, and what does decode is well formed. Seeded (a failure names the input that caused it), plus
Hypothesis where a generator of structure finds more than bytes do. The stub's MAVLink input is fuzzed
through its real socket in tests/integration/test_stub_fuzz.py.

- the peer decoder (swarm/net/protocol.py): random bytes and mutated valid messages of both kinds, with random
  fields, with and without a key; mutated messages are also re-MACed so the checks behind the MAC run;
- the controller's MAVLink input: pymavlink's parser on mutated frames, every message into the telemetry
  cache (swarm/mavlink/link.py), then the cache into the barrier sensor (swarm/core/sensing.py), as a controller does;
- the mission loader (swarm/mission/loader.py): mutated mission trees and mutated YAML text give a Mission or a
  MissionError, nothing else, and nested YAML aliases do not make it take exponential time.
"""

from __future__ import annotations

import contextlib
import copy
import math
import random
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from swarm.core.heading import HeadingEpoch
from swarm.core.plan import Beacon
from swarm.core.sensing import borders_from_beams
from swarm.core.virtual import BorderSample
from swarm.mavlink.link import Telemetry, mavlink
from swarm.mission import loader as mission
from swarm.net import protocol
from swarm.net.protocol import DecodeError, PeerState, StateFlags
from swarm.node.view import beams_in_valley_frame
from tests.conftest import MISSIONS

N = 100_000
KEY = bytes(range(32))


def inputs(valid: bytes, rng: np.random.Generator, n: int) -> list[bytes]:
    """A mix: random bytes of random lengths, valid messages with bytes flipped, cut or extended."""
    out: list[bytes] = []
    for k in range(n):
        kind = k % 4
        if kind == 0:
            out.append(rng.bytes(int(rng.integers(0, 80))))
        elif kind == 1:
            b = bytearray(valid)
            for pos in rng.integers(0, len(b), int(rng.integers(1, 4))):
                b[pos] = int(rng.integers(0, 256))
            out.append(bytes(b))
        elif kind == 2:
            out.append(valid[: int(rng.integers(0, len(valid)))])
        else:
            out.append(valid + rng.bytes(int(rng.integers(1, 20))))
    return out


# -- the peer decoder ---------------------------------------------------------------------------------


def random_state(rnd: random.Random) -> PeerState:
    """A valid message with random fields, half of them STATE_PLAN (with a plan beacon)."""
    sender = rnd.randint(1, 0xFFFF)
    beacon = None
    if rnd.random() < 0.5:
        epoch = rnd.randint(0, 50)
        sample = None
        if rnd.random() < 0.5:
            xy = [rnd.uniform(-1e6, 1e6) for _ in range(4)]
            sample = BorderSample(sender, rnd.randint(0, 2**32 - 1), rnd.randint(0, 9), *xy)
        heading = HeadingEpoch(epoch, rnd.uniform(-math.pi, math.pi), rnd.randint(1, 99) if epoch else 0)
        beacon = Beacon(sender, rnd.randint(0, 2**32 - 1), heading, rnd.random() < 0.5, sample)
    return PeerState(
        sender,
        rnd.randint(0, 2**32 - 1),
        rnd.randint(0, 2**32 - 1),
        rnd.uniform(0, 1e7),
        rnd.uniform(-1e6, 1e6),
        rnd.uniform(-1e6, 1e6),
        rnd.uniform(-math.pi, math.pi),
        rnd.uniform(0, 30),
        StateFlags(rnd.randint(0, 15)),
        rnd.randint(0, 255),
        beacon,
    )


def remac(data: bytes) -> bytes:
    """A mutated keyed message with its MAC made right again: what a sender with the key (a buggy peer)
    could send. Only the header's MAC flag and the length decide where the MAC sits."""
    if len(data) <= protocol.MAC_SIZE:
        return data
    body = data[: -protocol.MAC_SIZE]
    return body + protocol.mac(KEY, body)


def assert_well_formed(msg: PeerState) -> None:
    assert isinstance(msg, PeerState) and 1 <= msg.sender <= 0xFFFF
    values = (msg.time_s, msg.x_m, msg.y_m, msg.heading_rad, msg.speed_m_s)
    assert all(math.isfinite(v) for v in values) and 0 <= msg.speed_m_s <= 1000
    if msg.beacon is not None:
        assert msg.beacon.sender == msg.sender and math.isfinite(msg.beacon.heading.heading_rad)
        s = msg.beacon.sample
        assert s is None or all(math.isfinite(v) for v in (s.uav_x_m, s.uav_y_m, s.border_x_m, s.border_y_m))


def test_peer_decoder_takes_100k_fuzzed_datagrams() -> None:
    rnd = random.Random(2026)
    rng = np.random.default_rng(2026)
    reasons: dict[str, int] = {}
    accepted = 0
    per_valid = 50
    for start in range(0, N, per_valid):
        keyed = (start // per_valid) % 2 == 1
        valid = random_state(rnd).to_bytes(KEY if keyed else None)
        for i, data in enumerate(inputs(valid, rng, per_valid)):
            if keyed and i % 5 == 1:
                data = remac(data)
            try:
                msg = protocol.decode(data, KEY if keyed or i % 7 == 0 else None)
            except DecodeError as exc:
                reasons[exc.reason] = reasons.get(exc.reason, 0) + 1
                continue
            accepted += 1
            assert_well_formed(msg)
    assert sum(reasons.values()) + accepted == N
    assert {"short", "magic", "length", "mac", "unsigned", "value", "plan", "kind", "version"} <= reasons.keys()
    assert accepted > 1000


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=200), st.booleans())
def test_peer_decoder_on_arbitrary_bytes(data: bytes, keyed: bool) -> None:
    with contextlib.suppress(DecodeError):
        assert_well_formed(protocol.decode(data, KEY if keyed else None))


# -- the controller's MAVLink input -------------------------------------------------------------------

FLOATS = [0.0, -0.0, 1.0, -1.0, 1e-45, 3.4e38, -3.4e38, math.nan, math.inf, -math.inf]


def random_telemetry(rnd: random.Random) -> Any:
    """A valid frame of what the controller ingests, every field random within its wire type."""
    cls = rnd.choice(
        [
            mavlink.MAVLink_global_position_int_message,
            mavlink.MAVLink_local_position_ned_message,
            mavlink.MAVLink_attitude_message,
            mavlink.MAVLink_distance_sensor_message,
            mavlink.MAVLink_adsb_vehicle_message,
            mavlink.MAVLink_heartbeat_message,
            mavlink.MAVLink_sys_status_message,
            mavlink.MAVLink_extended_sys_state_message,
            mavlink.MAVLink_home_position_message,
            mavlink.MAVLink_command_ack_message,
        ]
    )
    args: list[Any] = []
    for name, kind in zip(cls.fieldnames, cls.fieldtypes, strict=True):
        length = cls.array_lengths[cls.ordered_fieldnames.index(name)]
        if kind == "char":
            args.append(rnd.randbytes(rnd.randint(0, length)))
            continue
        if kind in ("float", "double"):
            draw: Any = lambda: rnd.choice(FLOATS) if rnd.random() < 0.3 else rnd.uniform(-1e4, 1e4)  # noqa: E731
        else:
            bits = int("".join(c for c in kind if c.isdigit()))
            lo, hi = (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1) if kind.startswith("int") else (0, 2**bits - 1)
            draw = lambda lo=lo, hi=hi: rnd.choice([lo, hi, 0, 1, rnd.randint(lo, hi)])  # noqa: E731
        args.append([draw() for _ in range(length)] if length else draw())
    return cls(*args)


def test_controller_mavlink_input_takes_100k_fuzzed_frames() -> None:
    rnd = random.Random(7)
    rng = np.random.default_rng(7)
    sender = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    frames = [
        mavlink.MAVLink_global_position_int_message(1000, -353632610, 1491652300, 10000, 10000, 0, 0, 0, 0),
        mavlink.MAVLink_distance_sensor_message(1000, 10, 700, 350, 0, 3, 100, 255, 0, 0, [1, 0, 0, 0], 0),
        mavlink.MAVLink_adsb_vehicle_message(2, 0, 0, 0, 0, 0, 0, 0, b"UAV2", 0, 1, 1, 0),
        mavlink.MAVLink_heartbeat_message(2, 3, 217, 4, 4, 3),
    ]
    valid = [bytes(f.pack(sender)) for f in frames]
    tel = Telemetry(system_id=1)
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    ingested = bad = 0
    batches = [inputs(valid[0], rng, N // 4), inputs(valid[1] + valid[2] + valid[3], rng, N // 4)]
    # Valid frames with random fields (NaN, infinities, any enum), alone or mutated: past the CRC.
    for _ in range(N // 2 // 20):
        frame = bytes(random_telemetry(rnd).pack(sender))
        batches.append([frame] * 10 + inputs(frame, rng, 10))
    for k, data in enumerate(d for batch in batches for d in batch):
        try:
            msgs = parser.parse_buffer(data) or []
        except mavlink.MAVError:
            bad += 1
            continue
        for msg in msgs:
            if msg.get_type() == "BAD_DATA":
                bad += 1
                continue
            tel.ingest(msg, float(k))
            ingested += 1
        if k % 50 == 0:
            # What the controller does with the cache: the ring, turned into the nearest border points.
            heading = tel.yaw_rad if math.isfinite(tel.yaw_rad) else 0.0
            borders = borders_from_beams(0.0, 0.0, beams_in_valley_frame(tel, heading), 7.0)
            for q in (borders.upper, borders.lower):
                assert q is None or all(math.isfinite(v) for v in q)
    assert sum(len(b) for b in batches) >= N
    assert ingested > N // 4 and bad > 1000
    for beam in tel.beams.values():
        assert beam.distance_m is None or 0.0 <= beam.distance_m <= beam.max_m


# -- the mission loader -------------------------------------------------------------------------------

BASES = [yaml.safe_load(p.read_text()) for p in sorted(MISSIONS.glob("*.yaml"))]
TOKENS = ["x", "y", "1", "0", "2.5", "1e308", "-", "+", "*", "/", "**", "(", ")", "sin", "cos", "exp", "log"]
TOKENS += ["sqrt", "abs", "pi", ",", ".", "e", "__class__", "[", "]", "lambda", "import", "nan", "inf", " "]
ODD: list[Any] = [None, True, False, 0, -1, 1, 7, 2**64, -(2**63), 1e308, -1e308, math.nan, math.inf, -math.inf]
ODD += ["", " ", "x", "nan", "1e999", "sin(x", "x**x**x**x", "1/0", "log(0)", "sqrt(-1)", "x" * 5000]
ODD += ["udpout:", "host:port", "a" * 64, "0" * 64, [], [[]], [None], [1, 2], {}, {"": None}, {"x": 1}, [{}]]


def expression(rnd: random.Random) -> str:
    return "".join(rnd.choice(TOKENS) for _ in range(rnd.randint(1, 12)))


def mutate(tree: Any, rnd: random.Random) -> Any:
    """The tree with one random change at a random place, copying only the path to it."""
    if not isinstance(tree, dict | list) or not tree or rnd.random() < 0.25:
        return rnd.choice([*ODD, expression(rnd), rnd.uniform(-1e3, 1e3), rnd.randint(-(10**6), 10**6)])
    out: Any = copy.copy(tree)
    keys = list(out) if isinstance(out, dict) else list(range(len(out)))
    key = rnd.choice(keys)
    op = rnd.random()
    if op < 0.6:
        out[key] = mutate(out[key], rnd)
    elif op < 0.75:
        del out[key]
    elif op < 0.85 and isinstance(out, dict):
        out[rnd.choice(["bogus", "peer", "mavlink", "seed", "upper", 3, None, True])] = rnd.choice(ODD)
    elif isinstance(out, list):
        out.insert(rnd.randrange(len(out) + 1), copy.deepcopy(rnd.choice(out)))
    else:
        out[key] = expression(rnd)
    return out


def load_or_refuse(loader: Any, arg: Any) -> bool:
    """Loads, or refuses with a MissionError whose message names the file; anything else fails the test."""
    try:
        loader(arg, "fuzz.yaml")
    except mission.MissionError as exc:
        assert str(exc).startswith("fuzz.yaml"), exc
        return False
    return True


def test_mission_loader_takes_100k_mutated_missions() -> None:
    rnd = random.Random(11)
    loaded = refused = 0
    for k in range(N - 3000):
        tree = BASES[k % len(BASES)]
        for _ in range(rnd.randint(1, 3)):
            tree = mutate(tree, rnd)
        try:
            ok = load_or_refuse(mission.from_dict, tree)
        except Exception as exc:  # pragma: no cover - the report of a failure
            raise AssertionError(f"input {k}: {type(exc).__name__}: {exc}\n{str(tree)[:2000]}") from exc
        loaded += ok
        refused += not ok
    # And as text: the YAML itself cut, spliced and garbled (slower: the YAML parser is pure Python).
    texts = [p.read_text() for p in sorted(MISSIONS.glob("*.yaml"))]
    for k in range(3000):
        text = texts[k % len(texts)]
        a, b = sorted(rnd.randrange(len(text) + 1) for _ in range(2))
        choice = k % 4
        if choice == 0:
            text = text[:a]
        elif choice == 1:
            text = text[:a] + text[b:]
        elif choice == 2:
            text = text[:a] + rnd.choice(["\t", ":", "- ", "&a ", "*a", "!!python/object:os.system ", "{"]) + text[a:]
        else:
            text = text[:a] + "".join(rnd.choice("\x00\n :-[]{}&*!|>'\"#%@`,?x1") for _ in range(8)) + text[b:]
        try:
            ok = load_or_refuse(mission.loads, text)
        except Exception as exc:  # pragma: no cover
            raise AssertionError(f"text {k}: {type(exc).__name__}: {exc}\n{text[:2000]}") from exc
        loaded += ok
        refused += not ok
    assert loaded + refused == N
    assert refused > N // 2 and loaded > 100  # most changes break a mission; some leave a valid one


_SCALARS = st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=30)
_TREES = st.recursive(
    _SCALARS, lambda kids: st.lists(kids, max_size=4) | st.dictionaries(st.text(max_size=10), kids, max_size=4)
)


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, len(BASES) - 1), st.lists(st.sampled_from(list(BASES[0])), min_size=1, max_size=3), _TREES)
def test_mission_loader_on_generated_sections(base: int, keys: list[str], value: Any) -> None:
    """Any YAML value in place of any top-level section of a real mission."""
    tree = dict(BASES[base])
    for key in keys:
        tree[key] = value
    load_or_refuse(mission.from_dict, tree)


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=400))
def test_mission_loader_on_arbitrary_text(text: str) -> None:
    load_or_refuse(mission.loads, text)


def test_nested_yaml_aliases_load_in_linear_time(tmp_path: Path) -> None:
    """A 'billion laughs': nine levels of lists of ten aliases, 10^9 leaves if walked as a tree."""
    bomb = "l0: &l0 [a, a, a, a, a, a, a, a, a, a]\n"
    bomb += "".join(f"l{i}: &l{i} [{', '.join([f'*l{i - 1}'] * 10)}]\n" for i in range(1, 9))
    started = time.monotonic()
    assert not load_or_refuse(mission.loads, bomb + (MISSIONS / "regular.yaml").read_text())
    assert time.monotonic() - started < 2.0


def test_a_sensing_radius_too_large_to_sample_the_valley_over_is_refused_by_name() -> None:
    # Found by the mutations above on a mission with a vehicle section: R_s = 1e308 widened the x range to sample
    # the borders over to an infinite one, and the sampler's ValueError escaped the loader.
    tree = yaml.safe_load((MISSIONS / "regular.yaml").read_text())
    tree["law"]["sensing_radius"] = 1e308
    with pytest.raises(mission.MissionError, match=r"^fuzz\.yaml: law\.sensing_radius: .*got 1e\+308"):
        mission.from_dict(tree, "fuzz.yaml")

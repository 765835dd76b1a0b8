"""Keys: signing key files (32 raw bytes or 64 hex digits), secrets files, and missions that must hold no key;
key files others can read are refused; new key files; the stub's vehicle answers SETUP_SIGNING as ArduPilot."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import yaml
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot_stub.world import World, WorldConfig
from swarm.mavlink import provision
from swarm.mission import loader as mission
from swarm.mission.loader import Mission, MissionError
from swarm.net import keys, signing
from swarm.net.keys import KeyFileError
from tests.conftest import MISSIONS

M = mavlink

KEY = bytes(range(1, 33))


def private(path: Path, content: bytes | str) -> Path:
    """A key or secrets file as one should be: readable by its owner only (others' access is refused)."""
    path.write_bytes(content.encode() if isinstance(content, str) else content)
    path.chmod(0o600)
    return path


def test_a_signing_key_file_holds_32_raw_bytes_or_64_hex_digits(tmp_path: Path) -> None:
    # 32 bytes, whitespace bytes among them: taken as they are
    raw = private(tmp_path / "raw.key", b"\n" + KEY[1:30] + b" \n")
    assert keys.read_signing_key(raw) == b"\n" + KEY[1:30] + b" \n"
    hexed = private(tmp_path / "hex.key", "  " + KEY.hex().upper() + "\n\n")
    assert keys.read_signing_key(hexed) == KEY
    for name, content, message in (
        ("short", b"abc", "expected a MAVLink signing key: 32 raw bytes or 64 hex digits, got 3 bytes"),
        ("hex62", KEY.hex()[:62].encode() + b"\n", "got 63 bytes (62 hex digits)"),
        ("nothex", b"z" * 64, "got 64 bytes"),
        ("zero", b"0" * 64, "an all-zero signing key"),
        ("big", b"0" * 5000, "larger than 4096 bytes"),
    ):
        path = private(tmp_path / name, content)
        with pytest.raises(KeyFileError) as err:
            keys.read_signing_key(path)
        assert str(err.value).startswith(f"{path}: ") and message in str(err.value), str(err.value)
    with pytest.raises(KeyFileError, match="cannot read the signing key file"):
        keys.read_signing_key(tmp_path / "missing")


def test_a_secrets_file_names_key_files_or_holds_hex_keys(tmp_path: Path) -> None:
    (tmp_path / "keys").mkdir()
    private(tmp_path / "keys" / "signing.key", KEY.hex())
    private(tmp_path / "keys" / "peer.key", b"swarm secret\n")
    by_file = private(
        tmp_path / "keys" / "secrets.yaml", "mavlink_signing_key_file: signing.key\npeer_key_file: peer.key\n"
    )
    got = keys.load_secrets(by_file)
    assert got.signing_key == KEY and got.peer_key == b"swarm secret"
    assert KEY.hex() not in repr(got) and "secret" not in repr(got).replace("Secrets", "")
    inline = private(tmp_path / "inline.yaml", f"mavlink_signing_key: {KEY.hex()}\npeer_key: 'c0ffee'\n")
    assert keys.load_secrets(inline) == keys.Secrets(KEY, bytes.fromhex("c0ffee"))
    # The command line's key files win over the secrets file.
    other = private(tmp_path / "other.key", bytes(range(100, 132)))
    assert keys.resolve(other, None, by_file) == keys.Secrets(bytes(range(100, 132)), b"swarm secret")
    assert keys.resolve(None, None, None) == keys.Secrets()
    for text, message in (
        ("- a list", "expected a mapping with some of"),
        ("signing_key: abc", "signing_key: unknown key"),
        (f"mavlink_signing_key: {KEY.hex()}\nmavlink_signing_key_file: x", "give one of them"),
        ("mavlink_signing_key: abc", "expected hex digits"),
        ("mavlink_signing_key: abcd", "expected 64 hex digits, got 4"),
        ("mavlink_signing_key_file: 3", "expected the path of a key file"),
        ("mavlink_signing_key_file: nowhere.key", "nowhere.key: cannot read the signing key file"),
        ("peer_key: ''", "expected hex digits"),
        ("{", "not a YAML secrets file"),
    ):
        bad = private(tmp_path / "bad.yaml", text)
        with pytest.raises(KeyFileError) as err:
            keys.load_secrets(bad)
        assert message in str(err.value), str(err.value)


def _mission(tmp_path: Path, **extra: object) -> Path:
    d = yaml.safe_load((MISSIONS / "regular.yaml").read_text())
    d.update(extra)
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump(d))
    return path


def test_a_mission_names_its_secrets_file_relative_to_itself(tmp_path: Path) -> None:
    m = mission.load(_mission(tmp_path, secrets="keys/run.yaml"))
    assert m.secrets_file == tmp_path / "keys" / "run.yaml"
    assert mission.load(MISSIONS / "regular.yaml").secrets_file is None


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        ({"secrets": {"mavlink_signing_key": KEY.hex()}}, "secrets.mavlink_signing_key: key material does not belong"),
        ({"secrets": {"file": "s.yaml"}}, "secrets: expected the path of a secrets file, relative to the mission"),
        ({"secrets": 7}, "secrets: expected the path of a secrets file"),
        ({"mavlink_signing_key": "x"}, "mavlink_signing_key: key material does not belong in a mission"),
        ({"network": {"peer_key": "hunter2"}}, "network.peer_key: key material does not belong"),
        ({"secrets": KEY.hex()}, "secrets: this looks like a 32-byte key in hex"),
        ({"description": KEY.hex()}, "description: this looks like a 32-byte key in hex"),
    ],
)
def test_a_mission_with_key_material_is_refused(tmp_path: Path, extra: dict[str, object], message: str) -> None:
    path = _mission(tmp_path, **extra)
    with pytest.raises(MissionError) as err:
        mission.load(path)
    assert str(err.value).startswith(f"{path}: {message}"), str(err.value)
    assert "secrets file" in str(err.value)
    assert KEY.hex() not in str(err.value)  # the error never repeats the key


@pytest.mark.parametrize("mode", [0o644, 0o640, 0o604, 0o620, 0o602, 0o660, 0o666])
def test_a_key_file_others_may_read_or_write_is_refused_as_ssh_does(tmp_path: Path, mode: int) -> None:
    for name, what, content, read in (
        ("signing.key", "signing key file", KEY.hex(), keys.read_signing_key),
        ("peer.key", "peer key file", "a swarm secret", keys.read_peer_key),
        ("secrets.yaml", "secrets file", f"mavlink_signing_key: {KEY.hex()}\n", keys.load_secrets),
    ):
        path = private(tmp_path / name, content)
        path.chmod(mode)
        with pytest.raises(KeyFileError) as err:
            read(path)
        assert str(err.value) == (
            f"{path}: permissions {mode:04o} are too open: a {what} must be readable by its owner only "
            f"(as ssh requires of private keys); fix it with: chmod 600 {path}"
        )
        path.chmod(0o600)
        read(path)  # fixed as the message says, it is taken
        path.chmod(0o400)
        read(path)


def test_a_key_file_named_by_a_secrets_file_or_a_command_line_is_checked_too(tmp_path: Path) -> None:
    key = private(tmp_path / "signing.key", KEY.hex())
    secrets = private(tmp_path / "run.yaml", "mavlink_signing_key_file: signing.key\n")
    key.chmod(0o644)
    with pytest.raises(KeyFileError, match=r"signing\.key: permissions 0644 are too open"):
        keys.load_secrets(secrets)
    with pytest.raises(KeyFileError, match=r"signing\.key: permissions 0644 are too open"):
        keys.resolve(key, None, None)
    # A path that needs quoting is quoted in the fix, so that it can be pasted into a shell as it is.
    odd = tmp_path / "my keys" / "it's.key"
    odd.parent.mkdir()
    private(odd, KEY.hex()).chmod(0o640)
    with pytest.raises(KeyFileError) as err:
        keys.read_signing_key(odd)
    assert str(err.value).endswith(f"chmod 600 '{tmp_path}/my keys/it'\"'\"'s.key'")


def test_a_new_key_file_is_private_from_the_start_and_never_overwrites(tmp_path: Path) -> None:
    path = keys.write_new_key(tmp_path / "new.key", KEY)
    assert path.stat().st_mode & 0o777 == 0o600
    assert path.read_text() == KEY.hex() + "\n" and keys.read_signing_key(path) == KEY
    assert keys.read_peer_key(path) == KEY.hex().encode()  # the same file serves as a peer key
    with pytest.raises(KeyFileError, match=r"new\.key: already exists: not overwritten"):
        keys.write_new_key(path, bytes(range(2, 34)))
    assert keys.read_signing_key(path) == KEY
    with pytest.raises(KeyFileError, match="an all-zero signing key"):
        keys.write_new_key(tmp_path / "zero.key", bytes(32))
    with pytest.raises(KeyFileError, match="cannot create the key file: No such file or directory"):
        keys.write_new_key(tmp_path / "nowhere" / "k.key", KEY)
    assert not (tmp_path / "zero.key").exists()


class _Ground:
    """An unsigned world of one vehicle on the ground, as the stub boots without a key; frames in from any
    sender (one link each), frames out kept as they were sent."""

    BOOT_UNIX_US = 1_760_000_000 * 1_000_000  # a fixed wall time of boot: the world has no clock of its own

    def __init__(self, regular: Mission) -> None:
        self.out: list[bytes] = []
        cfg = WorldConfig(1, {"STUB_READY_S": 0.0}, boot_unix_us=self.BOOT_UNIX_US)
        self.world = World(regular, cfg, lambda _v, _l, frames: self.out.extend(frames))
        self.vehicle = self.world.vehicles[0]
        self.now = signing.timestamp_now(self.BOOT_UNIX_US / 1e6)

    def sender(self, key: bytes | None, component: int = 190) -> Any:
        mav = M.MAVLink(None, srcSystem=255, srcComponent=component)
        if key is not None:
            mav.signing.secret_key, mav.signing.sign_outgoing, mav.signing.timestamp = key, True, self.now + 10
        return mav

    def tx(self, mav: Any, msg: Any) -> bool:
        """Did the vehicle take ``msg`` (its frame got through the signing check)?"""
        link = mav.srcComponent
        new = link not in self.vehicle.links
        return self.world.receive(0, link, bytes(msg.pack(mav)), decoder=link, datagram=True, new_link=new)

    def request(self, mav: Any) -> bool:
        cmd = M.MAVLink_command_long_message(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0)
        return self.tx(mav, cmd)

    def setup(self, mav: Any, key: bytes, stamp: int) -> bool:
        return self.tx(mav, M.MAVLink_setup_signing_message(1, 1, list(key), stamp))

    def sent(self) -> list[bytes]:
        out, self.out = self.out, []
        return out


def test_the_stub_takes_a_key_from_setup_signing_on_the_ground_and_drops_it_for_an_all_zero_one(
    regular: Mission,
) -> None:
    g = _Ground(regular)
    unsigned = g.sender(None)
    assert g.request(unsigned) and not any(signing.is_signed(f) for f in g.sent())  # signing off: all taken
    assert g.setup(unsigned, KEY, g.now)
    assert g.vehicle.counters["setup_signing"] == 1 and g.sent() == []  # a message, not a command: no ACK
    # From now on: unsigned and wrongly signed frames are dropped, frames signed with the key are taken,
    # and all the vehicle sends is signed with the key, from the given timestamp on.
    assert not g.request(g.sender(None, component=191))
    assert not g.request(g.sender(bytes(range(2, 34)), component=192))
    assert g.vehicle.counters["signing_unsigned"] == 1 and g.vehicle.counters["signing_bad_signature"] == 1
    signed = g.sender(KEY, component=193)
    assert g.request(signed)
    answers = g.sent()
    check = signing.Verifier(KEY, g.now)
    assert answers and all(check.check(f) is None for f in answers)
    assert int.from_bytes(answers[0][-12:-6], "little") >= g.now
    # A zero key with a timestamp is a key (ArduPilot's rule); a zero key with a zero timestamp turns signing
    # off, but only when it comes signed with the key in force.
    assert not g.setup(unsigned, bytes(32), 0) and g.vehicle.verifier is not None
    assert g.setup(signed, bytes(32), 0) and g.vehicle.verifier is None
    assert g.request(unsigned) and not any(signing.is_signed(f) for f in g.sent())
    assert g.vehicle.counters["setup_signing"] == 2


def test_the_stub_refuses_setup_signing_while_armed(regular: Mission) -> None:
    g = _Ground(regular)
    client = g.sender(None)
    assert g.tx(client, M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
    assert g.vehicle.armed
    g.sent()
    assert g.setup(client, KEY, g.now)
    assert g.vehicle.counters["setup_signing_refused"] == 1 and g.vehicle.counters["setup_signing"] == 0
    (text,) = [m for f in g.sent() for m in M.MAVLink(None).parse_buffer(f) or [] if m.get_type() == "STATUSTEXT"]
    assert text.severity == M.MAV_SEVERITY_ERROR and "armed" in text.text
    assert g.vehicle.verifier is None and g.request(client)  # nothing changed: unsigned still taken


def test_swarm_keys_takes_urls_pymavlink_can_open() -> None:
    for url in ("udpin:0.0.0.0:14550", "udpout:127.0.0.1:14561", "tcp:[::1]:5760", "/dev/null", "/dev/null,57600"):
        assert provision.url_problem(url) is None, url
    for url, message in (
        ("udpout:localhost", "udpout:localhost: expected udpout:HOST:PORT"),
        ("tcp:host:99999", "expected tcp:HOST:PORT"),
        ("udp127.0.0.1:14550", "or a serial device that exists"),
        ("", "or a serial device that exists"),
    ):
        assert message in (provision.url_problem(url) or ""), url


def _heartbeat(base_mode: int, key: bytes | None, kind: int = M.MAV_TYPE_QUADROTOR) -> tuple[Any, bytes]:
    mav = M.MAVLink(None, srcSystem=3, srcComponent=1)
    if key is not None:
        mav.signing.secret_key, mav.signing.sign_outgoing, mav.signing.timestamp = key, True, 1000
    autopilot = M.MAV_AUTOPILOT_INVALID if kind == M.MAV_TYPE_GCS else M.MAV_AUTOPILOT_ARDUPILOTMEGA
    frame = bytes(M.MAVLink_heartbeat_message(kind, autopilot, base_mode, 4, 3, 3).pack(mav))
    (msg,) = M.MAVLink(None).parse_buffer(frame)
    return msg, frame


def test_an_armed_vehicle_gets_no_key_and_a_heartbeat_says_how_the_vehicle_signs() -> None:
    armed = M.MAV_MODE_FLAG_SAFETY_ARMED | M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    hb = provision.autopilot_heartbeat(*_heartbeat(armed, None), KEY)
    assert hb is not None and (hb.system, hb.component, hb.armed, hb.signing) == (3, 1, True, "unsigned")
    assert "armed" in (provision.refusal(hb) or "") and "disarm it first" in (provision.refusal(hb) or "")
    on_ground = provision.autopilot_heartbeat(*_heartbeat(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, KEY), KEY)
    assert on_ground is not None and provision.refusal(on_ground) is None
    assert on_ground.signing == "signed with the key"
    other = provision.autopilot_heartbeat(*_heartbeat(0, bytes(range(2, 34))), KEY)
    assert other is not None and other.signing == "signed with another key"
    assert provision.autopilot_heartbeat(*_heartbeat(0, None, kind=M.MAV_TYPE_GCS), KEY) is None  # a GCS's


def test_the_check_takes_the_key_as_set_only_from_an_answer_signed_with_it() -> None:
    def ack(key: bytes | None, stamp: int = 5000) -> bytes:
        mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
        if key is not None:
            mav.signing.secret_key, mav.signing.sign_outgoing, mav.signing.timestamp = key, True, stamp
        return bytes(M.MAVLink_command_ack_message(512, 0, 0, 0, 255, 190).pack(mav))

    assert provision.judge_answer(ack(KEY), signing.Verifier(KEY, 5000)) is None
    assert "did not take the key" in (provision.judge_answer(ack(None), signing.Verifier(KEY, 5000)) or "")
    assert "another key" in (provision.judge_answer(ack(bytes(range(2, 34))), signing.Verifier(KEY, 5000)) or "")
    old = provision.judge_answer(ack(KEY, stamp=10), signing.Verifier(KEY, 10 + signing.NEW_STREAM_WINDOW + 1))
    assert "refused (stale_timestamp)" in (old or "")
    # Off: an unsigned answer is what was asked for; a signed one says signing is still on.
    assert provision.judge_answer(ack(None), None) is None
    assert "still on" in (provision.judge_answer(ack(KEY), None) or "")

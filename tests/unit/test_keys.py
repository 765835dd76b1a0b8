"""Keys: signing key files (32 raw bytes or 64 hex digits), secrets files, and missions that must hold no key."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from swarm import keys, mission
from swarm.keys import KeyFileError
from swarm.mission import MissionError
from tests.conftest import MISSIONS

KEY = bytes(range(1, 33))


def test_a_signing_key_file_holds_32_raw_bytes_or_64_hex_digits(tmp_path: Path) -> None:
    raw = tmp_path / "raw.key"
    raw.write_bytes(b"\n" + KEY[1:30] + b" \n")  # 32 bytes, whitespace bytes among them: taken as they are
    assert keys.read_signing_key(raw) == b"\n" + KEY[1:30] + b" \n"
    hexed = tmp_path / "hex.key"
    hexed.write_text("  " + KEY.hex().upper() + "\n\n")
    assert keys.read_signing_key(hexed) == KEY
    for name, content, message in (
        ("short", b"abc", "expected a MAVLink signing key: 32 raw bytes or 64 hex digits, got 3 bytes"),
        ("hex62", KEY.hex()[:62].encode() + b"\n", "got 63 bytes (62 hex digits)"),
        ("nothex", b"z" * 64, "got 64 bytes"),
        ("zero", b"0" * 64, "an all-zero signing key"),
        ("big", b"0" * 5000, "larger than 4096 bytes"),
    ):
        path = tmp_path / name
        path.write_bytes(content)
        with pytest.raises(KeyFileError) as err:
            keys.read_signing_key(path)
        assert str(err.value).startswith(f"{path}: ") and message in str(err.value), str(err.value)
    with pytest.raises(KeyFileError, match="cannot read the signing key file"):
        keys.read_signing_key(tmp_path / "missing")


def test_a_secrets_file_names_key_files_or_holds_hex_keys(tmp_path: Path) -> None:
    (tmp_path / "keys").mkdir()
    (tmp_path / "keys" / "signing.key").write_text(KEY.hex())
    (tmp_path / "keys" / "peer.key").write_bytes(b"swarm secret\n")
    by_file = tmp_path / "keys" / "secrets.yaml"
    by_file.write_text("mavlink_signing_key_file: signing.key\npeer_key_file: peer.key\n")
    got = keys.load_secrets(by_file)
    assert got.signing_key == KEY and got.peer_key == b"swarm secret"
    assert KEY.hex() not in repr(got) and "secret" not in repr(got).replace("Secrets", "")
    inline = tmp_path / "inline.yaml"
    inline.write_text(f"mavlink_signing_key: {KEY.hex()}\npeer_key: 'c0ffee'\n")
    assert keys.load_secrets(inline) == keys.Secrets(KEY, bytes.fromhex("c0ffee"))
    # The command line's key files win over the secrets file.
    other = tmp_path / "other.key"
    other.write_bytes(bytes(range(100, 132)))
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
        bad = tmp_path / "bad.yaml"
        bad.write_text(text)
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

"""Keys: the MAVLink 2 signing key and the peer HMAC key, from key files or a run's secrets file.

Keys never sit in a mission (missions are shared, copied into run directories and logged) nor on a command
line (any user can read another's): a process is given the path of a file that holds the key. A mission
may name a secrets file (``secrets: FILE``, relative to the mission), a small YAML mapping::

    mavlink_signing_key_file: signing.key   # relative to the secrets file; or inline:
    # mavlink_signing_key: 64 hex digits
    peer_key_file: peer.key                 # or peer_key: hex digits

A signing key file holds the 32-byte key as 32 raw bytes or as 64 hex digits (whitespace around them is
ignored). A peer key file holds any non-empty byte string (whitespace around it stripped), as before.

As ssh does with private keys, a key file or secrets file that its group or others may read or write is
refused (every command reads keys here, so every command refuses it): a key others can read is no longer
a secret, and one they can write is theirs. :func:`write_new_key` makes a key file the right way.
"""

from __future__ import annotations

import os
import shlex
import stat
import string
from dataclasses import dataclass
from pathlib import Path

import yaml

from swarm.io import readfile
from swarm.net.signing import KEY_LEN

MAX_KEY_FILE_BYTES = 4096
MAX_SECRETS_BYTES = 64 * 1024
SECRETS_KEYS = ("mavlink_signing_key_file", "mavlink_signing_key", "peer_key_file", "peer_key")


class KeyFileError(ValueError):
    """A key file or secrets file that cannot be used; the message names the file and what was expected."""


PRIVATE_MODE = 0o600
OPEN_BITS = 0o077  # group and others: any of these on a key file and it is refused


def too_open(mode: int) -> bool:
    """Does a file's mode let its group or others at it (ssh's rule for private keys)?"""
    return bool(stat.S_IMODE(mode) & OPEN_BITS)


def _read(path: Path, limit: int, what: str) -> bytes:
    def check(mode: int) -> None:
        # The mode of the file actually opened (fstat), not of whatever the path names a moment later.
        if os.name == "posix" and stat.S_ISREG(mode) and too_open(mode):
            raise KeyFileError(
                f"{path}: permissions {stat.S_IMODE(mode):04o} are too open: a {what} must be readable by its "
                f"owner only (as ssh requires of private keys); fix it with: chmod 600 {shlex.quote(str(path))}"
            )

    try:
        return readfile.read_bytes(path, limit, check_mode=check)
    except readfile.ReadError as exc:
        if exc.os_error is not None:
            raise KeyFileError(f"{path}: cannot read the {what}: {exc.os_error}") from None
        raise KeyFileError(f"{exc}: not a {what}") from None


def _is_hex(text: bytes | str) -> bool:
    s = text.decode("ascii", "replace") if isinstance(text, bytes) else text
    return bool(s) and all(c in string.hexdigits for c in s)


def signing_key(data: bytes, where: str) -> bytes:
    """A 32-byte signing key from what a key file (or an inline secret) holds."""
    if len(data) == KEY_LEN:
        key = data  # 32 raw bytes, taken as they are (whitespace bytes included)
    else:
        text = data.strip()
        if len(text) != 2 * KEY_LEN or not _is_hex(text):
            raise KeyFileError(
                f"{where}: expected a MAVLink signing key: {KEY_LEN} raw bytes or {2 * KEY_LEN} hex digits, "
                f"got {len(data)} bytes" + (f" ({len(text)} hex digits)" if _is_hex(text) else "")
            )
        key = bytes.fromhex(text.decode("ascii"))
    if key == bytes(KEY_LEN):
        raise KeyFileError(f"{where}: an all-zero signing key (SETUP_SIGNING's 'signing off') is not a key")
    return key


def read_signing_key(path: str | Path) -> bytes:
    p = Path(path)
    return signing_key(_read(p, MAX_KEY_FILE_BYTES, "signing key file"), str(p))


def read_peer_key(path: str | Path) -> bytes:
    p = Path(path)
    key = _read(p, MAX_KEY_FILE_BYTES, "peer key file").strip()
    if not key:
        raise KeyFileError(f"{p}: an empty peer key file")
    return key


@dataclass(frozen=True)
class Secrets:
    """What a secrets file gives; None where it gives nothing."""

    signing_key: bytes | None = None
    peer_key: bytes | None = None

    def __repr__(self) -> str:  # never print a key, even by accident
        return (
            f"Secrets(signing_key={'set' if self.signing_key else None}, peer_key={'set' if self.peer_key else None})"
        )


def load_secrets(path: str | Path) -> Secrets:
    """Read and check a secrets file (see the module's docstring)."""
    p = Path(path)
    raw = _read(p, MAX_SECRETS_BYTES, "secrets file")
    try:
        data = yaml.safe_load(raw.decode("utf-8"))
    except (ValueError, yaml.YAMLError, RecursionError):  # ValueError: undecodable, or a constructor's
        raise KeyFileError(f"{p}: not a YAML secrets file") from None
    if not isinstance(data, dict):
        raise KeyFileError(f"{p}: expected a mapping with some of {', '.join(SECRETS_KEYS)}")
    unknown = [str(k) for k in data if k not in SECRETS_KEYS]
    if unknown:
        raise KeyFileError(f"{p}: {unknown[0]}: unknown key (known: {', '.join(SECRETS_KEYS)})")
    for name in ("mavlink_signing_key", "peer_key"):
        if data.get(name) is not None and data.get(f"{name}_file") is not None:
            raise KeyFileError(f"{p}: {name} and {name}_file: give one of them")

    def file_of(name: str) -> Path | None:
        value = data.get(name)
        if value is None:
            return None
        if not isinstance(value, str) or not value.strip():
            raise KeyFileError(f"{p}: {name}: expected the path of a key file (relative to {p.name})")
        return p.parent / value

    def inline_hex(name: str) -> bytes | None:
        value = data.get(name)
        if value is None:
            return None
        if not isinstance(value, str) or len(value) % 2 or not _is_hex(value):
            raise KeyFileError(f"{p}: {name}: expected hex digits (an even number of them)")
        return bytes.fromhex(value)

    signing = inline_hex("mavlink_signing_key")
    if signing is not None:
        if len(signing) != KEY_LEN:
            raise KeyFileError(f"{p}: mavlink_signing_key: expected {2 * KEY_LEN} hex digits, got {2 * len(signing)}")
        signing = signing_key(signing, f"{p}: mavlink_signing_key")
    elif (f := file_of("mavlink_signing_key_file")) is not None:
        signing = read_signing_key(f)
    peer = inline_hex("peer_key")
    if peer is not None and not peer:
        raise KeyFileError(f"{p}: peer_key: an empty key")
    if peer is None and (f := file_of("peer_key_file")) is not None:
        peer = read_peer_key(f)
    return Secrets(signing_key=signing, peer_key=peer)


def resolve(
    signing_key_file: str | Path | None, peer_key_file: str | Path | None, secrets_file: Path | None
) -> Secrets:
    """The keys of one process: each from its command-line key file if given, else from the secrets file."""
    needed = not signing_key_file or not peer_key_file
    secrets = load_secrets(secrets_file) if secrets_file is not None and needed else Secrets()
    return Secrets(
        signing_key=read_signing_key(signing_key_file) if signing_key_file else secrets.signing_key,
        peer_key=read_peer_key(peer_key_file) if peer_key_file else secrets.peer_key,
    )


def resolve_signing_key(signing_key_file: str | Path | None, secrets_file: Path | None) -> bytes | None:
    """The signing key alone (the autopilot stub's): the key file if given, else the secrets file's."""
    if signing_key_file:
        return read_signing_key(signing_key_file)
    return load_secrets(secrets_file).signing_key if secrets_file is not None else None


def write_new_key(path: str | Path, key: bytes) -> Path:
    """Write ``key`` (32 bytes, e.g. from os.urandom) to a new key file as 64 hex digits and a newline, mode
    0600 from its creation on (never readable by others, not even for a moment). An existing file is never
    overwritten: it may be the only copy of a key some vehicle holds."""
    p = Path(path)
    signing_key(key, str(p))  # refuse what would not read back as a key (the all-zero key, a wrong length)
    try:
        fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_EXCL, PRIVATE_MODE)
    except FileExistsError:
        raise KeyFileError(f"{p}: already exists: not overwritten (a vehicle may hold that key)") from None
    except OSError as exc:
        raise KeyFileError(f"{p}: cannot create the key file: {exc.strerror or exc}") from None
    try:
        with os.fdopen(fd, "w", encoding="ascii") as f:
            f.write(key.hex() + "\n")
    except OSError as exc:
        p.unlink(missing_ok=True)  # half a key is no key: leave nothing that looks like one
        raise KeyFileError(f"{p}: cannot write the key file: {exc.strerror or exc}") from None
    return p

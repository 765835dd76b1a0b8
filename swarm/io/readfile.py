"""Reading a file a user hands us (a mission, a key, a secrets file) with a byte limit and a time limit.

A size cap on ``st_size`` holds for regular files only: a device reports 0 bytes and then never ends
(``/dev/zero``), a FIFO nobody writes to blocks forever. So the file is opened without blocking, its type is
taken from the descriptor actually opened (fstat), devices, sockets and directories are refused, and at most
``limit_bytes + 1`` bytes are read: from a regular file at once, from a FIFO or pipe (``<(...)``, a shell
redirection) as they come until ``timeout_s`` has passed.
"""

from __future__ import annotations

import errno
import os
import select
import stat
import time
from collections.abc import Callable
from pathlib import Path

DEFAULT_TIMEOUT_S = 1.0
_CHUNK_BYTES = 64 * 1024


class ReadError(ValueError):
    """A file that cannot be read as asked; the message names the file and why, on one line. ``os_error`` is
    the system's reason when the file could not be opened or read at all (None when it was refused)."""

    def __init__(self, path: Path, problem: str, os_error: str | None = None) -> None:
        super().__init__(f"{path}: {problem}")
        self.path = path
        self.problem = problem
        self.os_error = os_error


def _os_error(path: Path, exc: OSError) -> ReadError:
    reason = exc.strerror or str(exc)
    return ReadError(path, f"cannot read: {reason}", reason)


def _kind(mode: int) -> str:
    for test, name in (
        (stat.S_ISDIR, "a directory"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISSOCK, "a socket"),
        (stat.S_ISFIFO, "a FIFO"),
    ):
        if test(mode):
            return name
    return "not a regular file"


def _open(path: Path) -> int:
    flags = os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_NOCTTY", 0) | getattr(os, "O_CLOEXEC", 0)
    try:
        return os.open(path, flags)
    except OSError as exc:
        if exc.errno == errno.ENXIO:  # opening a socket (or a device without its driver) by name
            try:
                kind = _kind(os.stat(path).st_mode)
            except OSError:
                kind = "not a regular file"
            raise ReadError(path, f"{kind}, not a file") from None
        raise _os_error(path, exc) from None


def _read_regular(fd: int, limit_bytes: int) -> bytes:
    parts: list[bytes] = []
    got = 0
    while got <= limit_bytes:
        chunk = os.read(fd, min(_CHUNK_BYTES, limit_bytes + 1 - got))
        if not chunk:
            break
        parts.append(chunk)
        got += len(chunk)
    return b"".join(parts)


def _read_pipe(fd: int, limit_bytes: int, timeout_s: float, path: Path, start: float) -> bytes:
    """A FIFO or pipe: whatever its writer sends until it closes, within the deadline. Nobody writing to it
    at all reads as an end at once (a writer blocked opening it counts as one: it is waiting for us)."""
    deadline = start + timeout_s
    parts: list[bytes] = []
    got = 0
    poller = select.poll()
    poller.register(fd, select.POLLIN | select.POLLHUP | select.POLLERR)
    while got <= limit_bytes:
        try:
            chunk = os.read(fd, min(_CHUNK_BYTES, limit_bytes + 1 - got))
        except BlockingIOError:  # a writer, nothing written yet
            left_s = deadline - time.monotonic()
            if left_s <= 0 or not poller.poll(max(1, int(left_s * 1000))):
                raise ReadError(path, f"not written and closed within {timeout_s:g} s (a FIFO or pipe)") from None
            continue
        if not chunk:
            break
        parts.append(chunk)
        got += len(chunk)
    if not parts:
        raise ReadError(path, "nothing to read: a FIFO or pipe nobody writes to")
    return b"".join(parts)


def read_bytes(
    path: str | Path,
    limit_bytes: int,
    timeout_s: float = DEFAULT_TIMEOUT_S,
    check_mode: Callable[[int], None] | None = None,
) -> bytes:
    """The bytes of ``path``, at most ``limit_bytes`` of them (more is a :class:`ReadError`). Regular files,
    FIFOs and pipes only; a FIFO or pipe must be written and closed within ``timeout_s``. ``check_mode`` is
    given the mode of the file actually opened before anything is read (it raises to refuse it)."""
    p = Path(path)
    start = time.monotonic()
    fd = _open(p)
    try:
        mode = os.fstat(fd).st_mode
        if check_mode is not None:
            check_mode(mode)
        try:
            if stat.S_ISREG(mode):
                data = _read_regular(fd, limit_bytes)
            elif stat.S_ISFIFO(mode):
                data = _read_pipe(fd, limit_bytes, timeout_s, p, start)
            else:
                raise ReadError(p, f"{_kind(mode)}, not a file")
        except OSError as exc:
            raise _os_error(p, exc) from None
    finally:
        os.close(fd)
    if len(data) > limit_bytes:
        raise ReadError(p, f"larger than {limit_bytes} bytes")
    return data


def require_regular(path: str | Path) -> Path:
    """``path`` if it names a regular file now, else a :class:`ReadError`: for a reader that cannot take
    bytes (numpy's on a run's CSV) to be kept off devices and FIFOs."""
    p = Path(path)
    try:
        mode = os.stat(p).st_mode
    except OSError as exc:
        raise _os_error(p, exc) from None
    if not stat.S_ISREG(mode):
        raise ReadError(p, f"{_kind(mode)}, not a file")
    return p


def read_text(path: str | Path, limit_bytes: int, timeout_s: float = DEFAULT_TIMEOUT_S) -> str:
    """:func:`read_bytes` as UTF-8 text."""
    data = read_bytes(path, limit_bytes, timeout_s)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        raise ReadError(Path(path), "not UTF-8 text") from None

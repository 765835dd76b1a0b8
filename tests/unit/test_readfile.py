"""swarm.io.readfile: a byte limit and a time limit that hold for devices, FIFOs and sockets too."""

from __future__ import annotations

import contextlib
import os
import socket
import threading
import time
from pathlib import Path

import pytest

from swarm.io import readfile
from swarm.net import keys


def test_a_regular_file_is_read_up_to_its_limit(tmp_path: Path) -> None:
    path = tmp_path / "m.yaml"
    path.write_bytes(b"x" * 100)
    assert readfile.read_bytes(path, 100) == b"x" * 100
    with pytest.raises(readfile.ReadError, match=r"m\.yaml: larger than 99 bytes"):
        readfile.read_bytes(path, 99)


@pytest.mark.parametrize(("path", "kind"), [("/dev/zero", "a character device"), ("/dev/null", "a character device")])
def test_a_device_is_refused_without_reading(path: str, kind: str) -> None:
    with pytest.raises(readfile.ReadError, match=f"^{path}: {kind}, not a file$"):
        readfile.read_bytes(path, 1 << 20)


def test_a_directory_and_a_socket_are_refused(tmp_path: Path) -> None:
    with pytest.raises(readfile.ReadError, match="a directory, not a file"):
        readfile.read_bytes(tmp_path, 10)
    sock_path = tmp_path / "s"
    with socket.socket(socket.AF_UNIX) as s:
        s.bind(str(sock_path))
        with pytest.raises(readfile.ReadError, match="a socket, not a file"):
            readfile.read_bytes(sock_path, 10)


def test_a_missing_file_names_the_reason(tmp_path: Path) -> None:
    with pytest.raises(readfile.ReadError, match=r"nothing.yaml: cannot read: No such file") as err:
        readfile.read_bytes(tmp_path / "nothing.yaml", 10)
    assert err.value.os_error == "No such file or directory"


def test_a_fifo_nobody_writes_to_is_refused_at_once(tmp_path: Path) -> None:
    fifo = tmp_path / "f"
    os.mkfifo(fifo)
    start = time.monotonic()
    with pytest.raises(readfile.ReadError, match="nobody writes to"):
        readfile.read_bytes(fifo, 10)
    assert time.monotonic() - start < 0.5


def test_a_fifo_whose_writer_stays_silent_is_refused_at_the_time_limit(tmp_path: Path) -> None:
    fifo = tmp_path / "f"
    os.mkfifo(fifo)
    writer = os.open(fifo, os.O_RDWR)  # holds a writing end open, writes nothing
    try:
        start = time.monotonic()
        with pytest.raises(readfile.ReadError, match=r"not written and closed within 0.3 s"):
            readfile.read_bytes(fifo, 10, timeout_s=0.3)
        assert 0.25 < time.monotonic() - start < 1.0
    finally:
        os.close(writer)


def test_a_fifo_is_read_as_its_writer_sends_within_the_limits(tmp_path: Path) -> None:
    fifo = tmp_path / "f"
    os.mkfifo(fifo)

    def write(data: bytes) -> None:
        with contextlib.suppress(BrokenPipeError), open(fifo, "wb") as f:  # blocks until the reader opens
            f.write(data[:3])
            f.flush()
            time.sleep(0.05)
            f.write(data[3:])  # the reader may have gone: it took what it wanted

    for data, limit, ok in ((b"abcdef", 10, True), (b"abcdef" * 10, 10, False)):
        t = threading.Thread(target=write, args=(data,))
        t.start()
        time.sleep(0.05)  # the writer is blocked opening it: it counts as one
        try:
            if ok:
                assert readfile.read_bytes(fifo, limit) == data
            else:
                with pytest.raises(readfile.ReadError, match="larger than 10 bytes"):
                    readfile.read_bytes(fifo, limit)
        finally:
            t.join(timeout=5)


def test_text_must_be_utf8(tmp_path: Path) -> None:
    path = tmp_path / "m.yaml"
    path.write_bytes(b"\xff\xfe")
    with pytest.raises(readfile.ReadError, match="not UTF-8 text"):
        readfile.read_text(path, 10)


def test_key_files_read_through_it(tmp_path: Path) -> None:
    with pytest.raises(keys.KeyFileError, match=r"^/dev/zero: a character device, not a file: not a signing key file"):
        keys.read_signing_key("/dev/zero")
    fifo = tmp_path / "k"
    os.mkfifo(fifo)
    with pytest.raises(keys.KeyFileError, match=r"nobody writes to.*not a peer key file"):
        keys.read_peer_key(fifo)

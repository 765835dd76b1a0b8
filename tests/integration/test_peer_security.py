"""Forged and unsigned peer messages against a keyed controller (issue 6): a real controller process
flying a real stub in lockstep, a real UDP socket throwing datagrams at its peer port. They change
nothing (the ground truth is the same, byte for byte, as without them) and are counted."""

from __future__ import annotations

import json
import socket
import subprocess
import threading
import time
from pathlib import Path

import numpy as np

from swarm.io import results
from swarm.net.protocol import PeerState, StateFlags
from swarm.run.runner import free_udp_ports
from tests.integration import one_vehicle

KEY = b"the swarm key of this test run"


def flown_path(tmp_path: Path) -> np.ndarray:
    """UAV 1's horizontal path from the first step it moved: the same flight whatever the bring-up took."""
    truth = results.read_trajectory_csv(tmp_path / "truth.csv")
    xy = np.column_stack([truth.x_m[:, 0], truth.y_m[:, 0]])
    moved = np.flatnonzero(np.any(xy != xy[0], axis=1))
    assert moved.size > 10
    return xy[moved[0] - 1 :]


def fly(tmp_path: Path, forge: bool) -> tuple[dict[str, object], np.ndarray]:
    path = one_vehicle.short_mission(tmp_path)
    key_file = tmp_path / "swarm.key"
    key_file.write_bytes(KEY + b"\n")
    key_file.chmod(0o600)  # key files readable by others are refused
    port, peer_port = free_udp_ports(2)
    stop = threading.Event()
    sent = {"n": 0}

    def forger() -> None:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        seq = 0
        while not stop.is_set():
            # "UAV 2" a metre from UAV 1, newer than anything: accepted, it would push UAV 1 away.
            fake = PeerState(2, seq, 10_000 + seq, 1e6 + seq, 1.0, 23.0, 0.0, 1.0, StateFlags.AIRBORNE)
            for data in (fake.to_bytes(b"not the swarm key" * 2), fake.to_bytes()):
                sock.sendto(data, ("127.0.0.1", peer_port))
                sent["n"] += 1
            seq += 1
            time.sleep(0.02)
        sock.close()

    thread = threading.Thread(target=forger, daemon=True)
    with one_vehicle.stub(path, tmp_path, "--lockstep", "--base-port", str(port)):
        if forge:
            thread.start()
        try:
            ctl = subprocess.run(
                [
                    one_vehicle.SWARM,
                    "controller",
                    str(path),
                    "--uav",
                    "1",
                    "--mavlink",
                    f"udpout:127.0.0.1:{port}",
                    "--lockstep",
                    "--start-step",
                    "0",
                    "--peers",
                    "",
                    "--peer-bind",
                    f"127.0.0.1:{peer_port}",
                    "--peer-key-file",
                    str(key_file),
                ],
                capture_output=True,
                text=True,
                timeout=120,
                check=False,
                env=one_vehicle.ENV,
            )
        finally:
            stop.set()
            if forge:
                thread.join(5)
    assert ctl.returncode == 0, ctl.stdout[-2000:] + ctl.stderr[-2000:]
    (done,) = [e for e in map(json.loads, ctl.stdout.splitlines()) if e["event"] == "done"]
    if forge:
        assert sent["n"] > 100
    return done, flown_path(tmp_path)


def test_forged_and_unsigned_peer_messages_change_nothing_and_are_counted(tmp_path: Path) -> None:
    (tmp_path / "clean").mkdir()
    (tmp_path / "forged").mkdir()
    clean, clean_truth = fly(tmp_path / "clean", forge=False)
    forged, forged_truth = fly(tmp_path / "forged", forge=True)
    counts = forged["counts"]
    assert isinstance(counts, dict)
    assert counts.get("mac", 0) > 20 and counts.get("unsigned", 0) > 20
    assert counts.get("accepted", 0) == 0  # not one reached the peer table
    assert forged["flown"] == clean["flown"] == 20
    # The vehicle flew exactly as without the forger.
    n = min(len(forged_truth), len(clean_truth))
    assert n > 10
    np.testing.assert_array_equal(forged_truth[:n], clean_truth[:n])

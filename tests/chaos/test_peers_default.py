"""Nobody in by default (issue 11): a `swarm run` given no keys makes its own (peer.key, signing.key, mode 0600),
so forged peer datagrams without the run's key, and ones with it but stamped far in the future (which used to
mute the real UAV for the rest of the flight), change nothing: the run completes, no collision, full coverage,
and every one is counted as rejected in result.json. A field controller without a peer key does not start."""

from __future__ import annotations

import json
import socket
import subprocess
import threading
import time
from pathlib import Path

from swarm.net import keys
from swarm.net.protocol import PeerState, StateFlags
from tests.chaos.test_takeover import QUICK, SWARM, mission


def forge(out: Path, stop: threading.Event, sent: dict[str, int]) -> None:
    """Until ``stop``: to every controller, an unkeyed "UAV 2" a metre from UAV 1's start, and a "UAV 2" signed
    with the run's own peer key but stamped 1e9 s (about 32 years ahead)."""
    while not (out / "join.json").exists():
        if stop.wait(0.01):
            return
    join = json.loads((out / "join.json").read_text())
    key = keys.read_peer_key(out / join["peer_key_file"])
    ports = [("127.0.0.1", int(a.rpartition(":")[2])) for a in join["peers"].values()]
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    seq = 0
    while not stop.is_set():
        near = PeerState(2, seq, seq, 1.0 * seq, 1.0, 23.0, 0.0, 1.0, StateFlags.AIRBORNE | StateFlags.FLYING_LAW)
        future = PeerState(2, 1_000_000 + seq, 2_000_000_000, 1e9, 40.0, 0.0, 0.0, 1.0, StateFlags.AIRBORNE)
        for data in (near.to_bytes(), future.to_bytes(key)):
            for port in ports:
                sock.sendto(data, port)
                sent["n"] += 1
        seq += 1
        time.sleep(0.01)
    sock.close()


def test_forged_and_future_stamped_peers_change_nothing_in_a_default_run(tmp_path: Path) -> None:
    out = tmp_path / "run"
    stop, sent = threading.Event(), {"n": 0}
    thread = threading.Thread(target=forge, args=(out, stop, sent), daemon=True)
    thread.start()
    try:
        proc = subprocess.run(
            [SWARM, "run", str(mission(tmp_path)), "--out", str(out), "--no-figure", "--no-recording", *QUICK],
            capture_output=True,
            text=True,
            timeout=90,
            check=False,
        )
    finally:
        stop.set()
        thread.join(5)
    res = json.loads((out / "result.json").read_text())
    assert proc.returncode == 0 and res["ended"] == "completed", proc.stdout[-2000:] + proc.stderr[-2000:]
    assert res["collisions"] == 0 and res["coverage"] > 0.999 and res["lost_vehicles"] == []
    assert sent["n"] > 500
    rejected = res["rejected"]
    assert rejected["peer"]["unsigned"] > 100 and rejected["peer"]["stamp_future"] > 100
    # Every UAV got its share, the real UAV 2 too (its own port: the future "UAV 2" is refused before it counts).
    assert all(u["peer"].get("unsigned", 0) > 10 for u in rejected["per_uav"].values())
    assert rejected["mavlink_total"] == 0
    for name in ("peer.key", "signing.key"):
        assert (out / name).stat().st_mode & 0o777 == 0o600


def test_a_field_controller_without_a_peer_key_refuses_to_start(tmp_path: Path) -> None:
    argv = [SWARM, "controller", str(mission(tmp_path)), "--uav", "1", "--mavlink", "udpout:127.0.0.1:9"]
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=60, check=False)
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.startswith("error: no peer key") and proc.stderr.count("\n") == 1 and "--insecure" in proc.stderr

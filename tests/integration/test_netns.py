"""Controllers in their own network namespaces: no shared loopback, every datagram crosses a real link.

The autopilot stub runs in a hub namespace on a bridge (10.77.0.1/24), each controller in a namespace of its
own joined to the bridge by a veth pair (10.77.0.1i/24); controllers reach the stub and each other only by
those addresses. Where netem exists the controllers' links also lose 2 % of what they send. Needs root and
``ip`` (iproute2); skipped with the reason otherwise. The namespaces are unique to the test run and always
deleted.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
import yaml

from swarm.io import results
from tests.conftest import MISSIONS, ROOT

UAVS = 3
STUB_IP = "10.77.0.1"
STUB_BASE_PORT = 14560  # inside the hub namespace: nothing else can hold it
PEER_PORT = 47001
NETEM_LOSS = "2%"


def controller_ip(uav: int) -> str:
    return f"10.77.0.{10 + uav}"


def ip(*args: str, netns: str | None = None) -> None:
    argv = ["ip", *(["-n", netns] if netns else []), *args]
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=20, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)}: {proc.stderr.strip()}")


@dataclass
class Lab:
    hub: str
    controllers: list[str]  # namespace of UAV i at [i - 1]
    netem: bool = False
    procs: list[subprocess.Popen[bytes]] = field(default_factory=list)

    def spawn(self, netns: str, argv: list[str], stdout: Path, stderr: Path) -> subprocess.Popen[bytes]:
        env = dict(os.environ, MAVLINK20="1", PYTHONUNBUFFERED="1")
        with open(stdout, "wb") as out, open(stderr, "wb") as err:
            proc = subprocess.Popen(["ip", "netns", "exec", netns, *argv], stdout=out, stderr=err, env=env, cwd=ROOT)
        self.procs.append(proc)
        return proc


def _namespaces_or_skip(probe: str) -> None:
    if shutil.which("ip") is None:
        pytest.skip("network namespaces: `ip` (iproute2) is not installed")
    if os.geteuid() != 0:
        pytest.skip("network namespaces: needs root (ip netns add)")
    try:
        ip("netns", "add", probe)
    except RuntimeError as exc:
        pytest.skip(f"network namespaces are not allowed here: {exc}")
    ip("netns", "del", probe)


@pytest.fixture
def lab() -> Iterator[Lab]:
    tag = f"vs{os.getpid() % 100000}{secrets.token_hex(2)}"  # unique per test run
    _namespaces_or_skip(f"{tag}-probe")
    made = Lab(f"{tag}-hub", [f"{tag}-c{i}" for i in range(1, UAVS + 1)])
    created: list[str] = []
    try:
        for ns in (made.hub, *made.controllers):
            ip("netns", "add", ns)
            created.append(ns)
            ip("link", "set", "lo", "up", netns=ns)
        ip("link", "add", "br0", "type", "bridge", netns=made.hub)
        ip("addr", "add", f"{STUB_IP}/24", "dev", "br0", netns=made.hub)
        ip("link", "set", "br0", "up", netns=made.hub)
        for i, ns in enumerate(made.controllers, start=1):
            ip("link", "add", f"v{i}", "type", "veth", "peer", "name", f"e{i}", netns=made.hub)
            ip("link", "set", f"e{i}", "netns", ns, netns=made.hub)
            ip("link", "set", f"v{i}", "master", "br0", "up", netns=made.hub)
            ip("link", "set", f"e{i}", "name", "eth0", netns=ns)
            ip("addr", "add", f"{controller_ip(i)}/24", "dev", "eth0", netns=ns)
            ip("link", "set", "eth0", "up", netns=ns)
        # netem is a kernel module that containers often lack: the flight is still flown without it.
        netem = [
            subprocess.run(
                ["tc", "-n", ns, "qdisc", "add", "dev", "eth0", "root", "netem", "loss", NETEM_LOSS],
                capture_output=True,
                timeout=20,
                check=False,
            ).returncode
            == 0
            for ns in made.controllers
        ]
        made.netem = all(netem)
        yield made
    finally:
        for proc in made.procs:
            if proc.poll() is None:
                proc.kill()
            proc.wait(10)
        for ns in created:
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=20, check=False)


def link_packets(netns: str, dev: str) -> tuple[int, int]:
    """(received, sent) packets of a device, from the kernel's counters."""
    out = subprocess.run(
        ["ip", "-n", netns, "-s", "-j", "link", "show", dev], capture_output=True, text=True, timeout=20, check=True
    )
    stats = json.loads(out.stdout)[0]["stats64"]
    return int(stats["rx"]["packets"]), int(stats["tx"]["packets"])


def events(path: Path) -> list[dict[str, Any]]:
    out = []
    for line in path.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return out


def test_controllers_in_their_own_namespaces_fly_the_law(lab: Lab, tmp_path: Path) -> None:
    d = yaml.safe_load((MISSIONS / "regular.yaml").read_text())
    d["name"] = "netns"
    d["uavs"] = [d["uavs"][0], d["uavs"][2], d["uavs"][5]]  # the upper, a middle and the lower UAV
    d["duration_s"] = 15
    mission_path = tmp_path / "netns.yaml"
    mission_path.write_text(yaml.safe_dump(d))
    steps = 30
    py = sys.executable
    argv = [py, "-m", "autopilot_stub", str(mission_path), "--bind", STUB_IP, "--base-port", str(STUB_BASE_PORT)]
    argv += ["--lockstep", "--speedup", "10", "--truth", str(tmp_path / "truth.csv")]
    argv += ["--events", str(tmp_path / "stub-events.jsonl")]
    stub = lab.spawn(lab.hub, argv, tmp_path / "stub.out", tmp_path / "stub.log")
    deadline = time.monotonic() + 20
    while "ready" not in (tmp_path / "stub.out").read_text():
        assert stub.poll() is None and time.monotonic() < deadline, (tmp_path / "stub.log").read_text()[-2000:]
        time.sleep(0.05)
    assert f"url udpout:{STUB_IP}:{STUB_BASE_PORT}" in (tmp_path / "stub.out").read_text()
    controllers = []
    for i, ns in enumerate(lab.controllers, start=1):
        peers = ",".join(f"{controller_ip(j)}:{PEER_PORT}" for j in range(1, UAVS + 1) if j != i)
        argv = [py, "-m", "swarm.cli", "controller", str(mission_path), "--uav", str(i), "--lockstep", "--insecure"]
        argv += ["--mavlink", f"udpout:{STUB_IP}:{STUB_BASE_PORT + i - 1}", "--tlog", str(tmp_path / f"uav-{i}.tlog")]
        argv += ["--peer-bind", f"{controller_ip(i)}:{PEER_PORT}", "--peers", peers]
        controllers.append(lab.spawn(ns, argv, tmp_path / f"controller-{i}.jsonl", tmp_path / f"controller-{i}.log"))
    deadline = time.monotonic() + 50
    while any(c.poll() is None for c in controllers):
        if time.monotonic() > deadline:
            logs = "".join((tmp_path / f"controller-{i}.jsonl").read_text()[-600:] for i in range(1, UAVS + 1))
            pytest.fail(f"the controllers did not finish in 50 s (netem {lab.netem}): {logs}")
        time.sleep(0.1)
    for (i, c), ns in zip(enumerate(controllers, start=1), lab.controllers, strict=True):
        assert c.returncode == 0, (tmp_path / f"controller-{i}.log").read_text()[-2000:]
        # Everything crossed the controller's own link: telemetry and peer states in, setpoints and states out.
        rx, tx = link_packets(ns, "eth0")
        assert rx > 2 * steps and tx > 2 * steps, (rx, tx)
    stub.terminate()
    stub.wait(20)

    # Each controller flew the whole law, from the step they all agreed on, hearing its peers over the bridge.
    starts = set()
    for i in range(1, UAVS + 1):
        ev = events(tmp_path / f"controller-{i}.jsonl")
        kinds = [e["event"] for e in ev]
        assert "law_start" in kinds and "error" not in kinds, kinds
        starts.add(next(e["step"] for e in ev if e["event"] == "law_start"))
        done = next(e for e in ev if e["event"] == "done")
        assert done["flown"] == steps
        # Accepted peer states: the other two UAVs' every step at least (lost ones only with netem).
        assert done["counts"].get("accepted", 0) >= (UAVS - 1) * steps * (0.8 if lab.netem else 1.0), done
        assert (tmp_path / f"uav-{i}.tlog").stat().st_size > 10_000
    assert len(starts) == 1
    # The stub's truth: every UAV advanced along the valley at about v0x, none collided.
    start = starts.pop()
    truth = results.read_trajectory_csv(tmp_path / "truth.csv")
    assert truth.steps > start + steps  # one row a step from boot
    moved = truth.x_m[start + steps] - truth.x_m[start]
    assert all(0.5 * 1.2 * 15 < float(v) < 2.5 * 15 + 5 for v in moved), moved
    stub_events = events(tmp_path / "stub-events.jsonl")
    assert [e for e in stub_events if e["event"] == "collision"] == []
    counters = stub_events[-1]["counters"]["uav"]
    assert all(counters[str(i)]["setpoints"] >= steps for i in range(1, UAVS + 1))

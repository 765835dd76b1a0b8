"""`swarm run` with faults on the MAVLink links: a relay per UAV between its controller and the stub."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import yaml

from tests.conftest import MISSIONS

SWARM = str(Path(sys.executable).with_name("swarm"))


def short_regular(tmp_path: Path, duration_s: float) -> Path:
    d = yaml.safe_load((MISSIONS / "regular.yaml").read_text())
    d["duration_s"] = duration_s
    path = tmp_path / "short.yaml"
    path.write_text(yaml.safe_dump(d))
    return path


def run(mission: Path, out: Path, *extra: str) -> tuple[subprocess.CompletedProcess[str], dict[str, Any]]:
    proc = subprocess.run(
        [SWARM, "run", str(mission), "--out", str(out), "--no-recording", "--no-figure", "--timeout", "150", *extra],
        capture_output=True,
        text=True,
        timeout=200,
        check=False,
    )
    result = json.loads((out / "result.json").read_text()) if (out / "result.json").exists() else {}
    return proc, result


def relays(res: dict[str, Any]) -> dict[int, dict[str, int]]:
    return {int(e["uav"]): e["counts"] for e in res.get("injected", []) if e["event"] == "relay"}


def test_lockstep_mavlink_loss_completes_repeats_and_never_waits_out_the_lockstep_timeout(tmp_path: Path) -> None:
    path = short_regular(tmp_path, 15)
    flags = ("--mavlink-loss", "0.1", "--fault-seed", "1", "--min-coverage", "0")
    proc, res = run(path, tmp_path / "a", *flags)
    assert res["ended"] == "completed", proc.stdout[-1500:] + proc.stderr[-1500:]
    counts = relays(res)
    assert sorted(counts) == [1, 2, 3, 4, 5, 6]
    dropped_down = sum(c.get("dropped_down", 0) for c in counts.values())
    dropped_up = sum(c.get("dropped_up", 0) for c in counts.values())
    assert dropped_down > 0 and dropped_up > 0
    # Every step whose exchange was lost was answered by the relay, so within the flight the stub never
    # waited out its lockstep timeout (afterwards it does: a controller that lost steps flies on alone).
    assert sum(c.get("answered_last", 0) + c.get("answered_hold", 0) for c in counts.values()) >= dropped_up
    end = res["first_autopilot_step"] + res["steps"]
    events = [json.loads(x) for x in (tmp_path / "a" / "stub-events.jsonl").read_text().splitlines()]
    assert [e["step"] for e in events if e["event"] == "lockstep_timeout" and e["step"] < end] == []
    # The same seed flies the same flight, to the last digit of the ground truth; signed too (the relay signs
    # its answers on a signing stream of its own, and the stub takes every one of them).
    key = tmp_path / "signing.key"
    key.write_bytes(bytes(range(32)))
    key.chmod(0o600)  # key files readable by others are refused
    _, again = run(path, tmp_path / "b", *flags, "--signing-key-file", str(key))
    assert again["ended"] == "completed"
    assert (tmp_path / "a" / "trajectory.csv").read_bytes() == (tmp_path / "b" / "trajectory.csv").read_bytes()
    signed = [json.loads(x) for x in (tmp_path / "b" / "stub-events.jsonl").read_text().splitlines()][-1]
    assert all(c["signing_rejected"] == 0 for c in signed["counters"]["uav"].values())
    assert sum(c.get("answered_last", 0) for c in relays(again).values()) > 0


@pytest.mark.wall_clock
def test_wall_clock_mavlink_delay_on_one_uav(tmp_path: Path) -> None:
    path = short_regular(tmp_path, 10)
    proc, res = run(
        path, tmp_path / "run", "--speedup", "5", "--mavlink-delay", "0.25", "--mavlink-uavs", "2", "--min-coverage=0"
    )
    assert res["ended"] == "completed", proc.stdout[-1500:] + proc.stderr[-1500:]
    counts = relays(res)
    assert list(counts) == [2]
    c = counts[2]
    # Every datagram held from the law on was delivered (nothing lost), and the relay forwarded the rest.
    assert c["in_down"] > 20 and c["out_down"] >= c["in_down"] - 2 and c["out_up"] >= c["in_up"] - 2
    assert c["down"] >= c["out_down"] and "dropped_down" not in c


@pytest.mark.parametrize("flag", ["--mavlink-delay", "--mavlink-jitter", "--mavlink-reorder"])
def test_lockstep_refuses_mavlink_delays(tmp_path: Path, flag: str) -> None:
    proc, _ = run(MISSIONS / "regular.yaml", tmp_path / "run", flag, "0.1")
    assert proc.returncode == 2 and "need the wall clock" in proc.stderr

"""Our controller's PX4 bring-up (setpoint stream, OFFBOARD, arm, climb on setpoints) against the
autopilot stub's PX4 personality: two real processes over real MAVLink/UDP sockets, in lockstep and on
the wall clock at 5x."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from swarm import results
from swarm.runner import free_udp_ports
from tests.conftest import MISSIONS

SWARM = str(Path(sys.executable).with_name("swarm"))


@pytest.mark.parametrize("clock", ["lockstep", "realtime-x5"])
def test_our_controller_brings_up_and_flies_a_px4_vehicle(tmp_path: Path, clock: str) -> None:
    timing = ["--lockstep"] if clock == "lockstep" else ["--speedup", "5"]
    d = yaml.safe_load((MISSIONS / "regular.yaml").read_text())
    d["duration_s"] = 10
    path = tmp_path / "short.yaml"
    path.write_text(yaml.safe_dump(d))
    port = free_udp_ports(1, contiguous=True)[0]
    env = dict(os.environ, MAVLINK20="1")
    stub = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "autopilot_stub",
            str(path),
            "--autopilot",
            "px4",
            "--vehicles",
            "1",
            *timing,
            "--base-port",
            str(port),
            "--truth",
            str(tmp_path / "truth.csv"),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        assert stub.stdout is not None
        line = stub.stdout.readline()
        assert line.startswith("vehicle 1 sysid 1 url "), line
        ctl = subprocess.run(
            [
                SWARM,
                "controller",
                str(path),
                "--uav",
                "1",
                "--mavlink",
                f"udpout:127.0.0.1:{port}",
                *timing,
                "--start-step",
                "0",
                "--peers",
                "",
            ],
            capture_output=True,
            text=True,
            timeout=120,
            check=False,
            env=env,
        )
        assert ctl.returncode == 0, ctl.stdout[-2000:] + ctl.stderr[-2000:]
        events = [json.loads(x) for x in ctl.stdout.splitlines()]
        kinds = [e["event"] for e in events if e["event"] in ("connected", "law_start", "done")]
        assert kinds == ["connected", "law_start", "done"]
        (connected,) = [e for e in events if e["event"] == "connected"]
        assert connected["autopilot"] == "px4"
        phases = [e["phase"] for e in events if e["event"] == "phase"]
        assert phases[:6] == ["connecting", "configuring", "streaming", "arming", "climbing", "hover"]
        (done,) = [e for e in events if e["event"] == "done"]
        assert done["flown"] == 20
    finally:
        stub.terminate()
        stub.wait(10)
    time.sleep(0.1)
    stub_events = [json.loads(x) for x in (tmp_path / "events.jsonl").read_text().splitlines()]
    # What the stub saw while our controller flew it (after its last step the stub outlives it: the
    # stream stops, and PX4 holds in AUTO.LOITER; that is not the bring-up's doing).
    (law_start,) = [e for e in events if e["event"] == "law_start"]
    last_step = law_start["step"] + done["flown"]
    during = [e for e in stub_events if e["event"] not in ("start", "param", "end") and e["step"] <= last_step]
    # OFFBOARD once the stream stood, then lockstepped from the ground; never lost, never waited for.
    expected = ["mode", "lockstep_join", "arm", "takeoff", "liftoff"]
    if clock != "lockstep":
        expected.remove("lockstep_join")  # not logged on the wall clock
    assert [e["event"] for e in during] == expected, during
    assert during[0]["mode"] == "OFFBOARD"
    truth = results.read_trajectory_csv(tmp_path / "truth.csv")
    moved = truth.x_m[-1, 0] - truth.x_m[0, 0]
    assert 8.0 < moved < 20 * 0.5 * 2.5

"""One controller against one separately started autopilot stub: the pieces the transport and PX4 tests
share (the stub as a subprocess, the controller as a subprocess, what its events must say)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import yaml

from swarm.io import results
from tests.conftest import MISSIONS

SWARM = str(Path(sys.executable).with_name("swarm"))
ENV = dict(os.environ, MAVLINK20="1")


def short_mission(tmp_path: Path, duration_s: float = 10) -> Path:
    d = yaml.safe_load((MISSIONS / "regular.yaml").read_text())
    d["duration_s"] = duration_s
    path = tmp_path / "short.yaml"
    path.write_text(yaml.safe_dump(d))
    return path


@contextmanager
def stub(path: Path, tmp_path: Path, *args: str) -> Iterator[None]:
    """``autopilot-stub PATH --vehicles 1 ARGS`` recording truth.csv in tmp_path, until the block ends."""
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "autopilot_stub",
            str(path),
            "--vehicles",
            "1",
            *args,
            "--truth",
            str(tmp_path / "truth.csv"),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
    )
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        assert line.startswith("vehicle 1 sysid 1 url "), line
        yield
    finally:
        proc.terminate()
        proc.wait(10)
        time.sleep(0.1)


def fly_one(path: Path, url: str, *timing: str) -> list[dict[str, Any]]:
    """Run UAV 1's controller from step 0 to the end; check it connected, started the law and flew every
    step; return its events."""
    ctl = subprocess.run(
        # --insecure: one UAV and no peers, nobody to authenticate.
        [
            SWARM,
            "controller",
            str(path),
            "--uav",
            "1",
            "--mavlink",
            url,
            *timing,
            "--start-step",
            "0",
            "--peers",
            "",
            "--insecure",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
        env=ENV,
    )
    assert ctl.returncode == 0, ctl.stdout[-2000:] + ctl.stderr[-2000:]
    events = [json.loads(x) for x in ctl.stdout.splitlines()]
    assert [e["event"] for e in events if e["event"] in ("connected", "law_start", "done")] == [
        "connected",
        "law_start",
        "done",
    ]
    (done,) = [e for e in events if e["event"] == "done"]
    assert done["flown"] == 20
    return events


def moved_along_x_m(tmp_path: Path) -> float:
    """How far UAV 1 flew along +x in the stub's ground truth."""
    truth = results.read_trajectory_csv(tmp_path / "truth.csv")
    return float(truth.x_m[-1, 0] - truth.x_m[0, 0])

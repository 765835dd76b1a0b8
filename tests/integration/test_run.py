"""`swarm run` end to end: the autopilot stub and one controller process per UAV, over real MAVLink and
UDP sockets; and one controller pointed at a stub started on its own, over every transport."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
import yaml

from swarm.core import metrics
from swarm.io import results
from swarm.mission import loader as mission
from swarm.run import sim
from swarm.run.runner import free_udp_ports
from tests.conftest import MISSIONS
from tests.integration import one_vehicle
from tests.integration.test_record import entities, rerun_cli

SWARM = str(Path(sys.executable).with_name("swarm"))


@pytest.fixture(scope="module")
def regular_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, object], Path]:
    out = tmp_path_factory.mktemp("run")
    proc = subprocess.run(
        [SWARM, "run", str(MISSIONS / "regular.yaml"), "--out", str(out), "--timeout", "240"],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    return json.loads((out / "result.json").read_text()), out


def test_regular_mission_flies_as_in_the_engine(regular_run: tuple[dict[str, object], Path]) -> None:
    res, _ = regular_run
    assert res["engine"] == "mavlink" and res["ended"] == "completed" and res["lockstep"] is True
    assert res["collisions"] == 0
    assert float(res["coverage"]) >= 0.999
    assert res["steps"] == 500
    m = mission.load(MISSIONS / "regular.yaml")
    engine = metrics.evaluate(sim.run(m).trajectory, m.task)
    assert abs(float(res["min_separation"]) - engine["min_separation"]) <= 0.1


def test_lockstep_timing_is_zero_by_construction_and_the_filter_reports(
    regular_run: tuple[dict[str, object], Path],
) -> None:
    res, _ = regular_run
    timing = res["timing"]
    assert isinstance(timing, dict)
    assert timing["telemetry_age_s"] == {"mean": 0.0, "max": 0.0} and timing["latency_s"] == {"mean": 0.0, "max": 0.0}
    per_uav = timing["per_uav"]
    assert sorted(per_uav) == [str(i) for i in range(1, 7)]
    assert all(t["clock"] == "lockstep" and t["latency_s"]["count"] == 500 for t in per_uav.values())
    sec = res["safety"]
    assert isinstance(sec, dict) and sec["filter"] is True
    assert all(t["steps"] == 500 for t in sec["per_uav"].values())
    assert sec["interventions"] == sum(t["interventions"] for t in sec["per_uav"].values())


def test_run_leaves_its_files(regular_run: tuple[dict[str, object], Path]) -> None:
    _, out = regular_run
    traj = results.read_trajectory_csv(out / "trajectory.csv")
    assert traj.n == 6 and traj.steps == 501
    for i in range(1, 7):
        assert (out / f"uav-{i}.tlog").stat().st_size > 10_000
        events = [json.loads(line) for line in (out / f"controller-{i}.jsonl").read_text().splitlines()]
        assert any(e["event"] == "law_start" for e in events)
        done = [e for e in events if e["event"] == "done"]
        assert done and done[0]["flown"] == 500
    rows = entities(out / "flight.rrd")
    assert rows["/uavs"] == 501 and rows["/metrics/separation"] == 501
    verify = subprocess.run(
        [*rerun_cli(), "rrd", "verify", str(out / "flight.rrd")], capture_output=True, timeout=120, check=False
    )
    assert verify.returncode == 0
    png = (out / "figure.png").read_bytes()
    assert png[:4] == b"\x89PNG"


def test_bring_up_reads_the_setpoint_timeout_and_leaves_it(regular_run: tuple[dict[str, object], Path]) -> None:
    # By default each controller reads GUID_TIMEOUT, plans for what it says and changes nothing.
    _, out = regular_run
    stub = [json.loads(line) for line in (out / "stub-events.jsonl").read_text().splitlines()]
    assert not [e for e in stub if e["event"] == "param"]
    for i in range(1, 7):
        events = [json.loads(line) for line in (out / f"controller-{i}.jsonl").read_text().splitlines()]
        told = [e for e in events if e["event"] == "setpoint_timeout"]
        assert told == [
            {
                "event": "setpoint_timeout",
                "uav": i,
                "param": "GUID_TIMEOUT",
                "was_s": 3.0,
                "now_s": 3.0,
                "settled": True,
            }
        ]
        assert not [e for e in events if e["event"] == "setpoint_timeout_restored"]


def test_tlog_reads_back_with_pymavlink(regular_run: tuple[dict[str, object], Path]) -> None:
    from swarm.mavlink.link import connection

    _, out = regular_run
    log = connection(str(out / "uav-3.tlog"))
    kinds: dict[str, int] = {}
    while (msg := log.recv_match(blocking=False)) is not None:
        kinds[msg.get_type()] = kinds.get(msg.get_type(), 0) + 1
    assert kinds.get("GLOBAL_POSITION_INT", 0) > 500
    assert kinds.get("DISTANCE_SENSOR", 0) > 500 * 30
    assert kinds.get("HEARTBEAT", 0) > 5


# -- one controller, one separately started stub, each transport --------------------------------


def short_mission(tmp_path: Path) -> Path:
    d = yaml.safe_load((MISSIONS / "regular.yaml").read_text())
    d["duration_s"] = 10
    path = tmp_path / "short.yaml"
    path.write_text(yaml.safe_dump(d))
    return path


@pytest.mark.parametrize("transport", ["udpout", "udpin", "tcp"])
def test_one_controller_flies_a_separately_started_stub(tmp_path: Path, transport: str) -> None:
    path = one_vehicle.short_mission(tmp_path)
    port = free_udp_ports(1, contiguous=True)[0]
    if transport == "tcp":
        stub_args, url = ["--tcp", "--base-port", str(port)], f"tcp:127.0.0.1:{port}"
    elif transport == "udpin":
        base = free_udp_ports(1, contiguous=True)[0]
        stub_args = ["--base-port", str(base), "--udp-out-base-port", str(port)]
        url = f"udpin:127.0.0.1:{port}"
    else:
        stub_args, url = ["--base-port", str(port)], f"udpout:127.0.0.1:{port}"
    with one_vehicle.stub(path, tmp_path, "--lockstep", *stub_args):
        one_vehicle.fly_one(path, url, "--lockstep")
    # UAV 1 flew the law: along the valley, at about v0x, near its border.
    assert 8.0 < one_vehicle.moved_along_x_m(tmp_path) < 20 * 0.5 * 2.5


def test_setpoint_timeout_auto_is_set_for_the_flight_and_put_back(tmp_path: Path) -> None:
    # safety.setpoint_timeout_s: auto: ArduPilot's 3 s becomes the longest blind time that still lets the UAV
    # cruise, 4 periods (2 s) on the regular mission (swarm.core.safety.auto_setpoint_timeout_s); set back at the end.
    d = yaml.safe_load((MISSIONS / "regular.yaml").read_text())
    d["duration_s"] = 10
    d["safety"] = {"setpoint_timeout_s": "auto"}
    path = tmp_path / "auto.yaml"
    path.write_text(yaml.safe_dump(d))
    port = free_udp_ports(1, contiguous=True)[0]

    def stub_values() -> list[float]:
        lines = (tmp_path / "events.jsonl").read_text().splitlines() if (tmp_path / "events.jsonl").exists() else []
        return [e["value"] for e in map(json.loads, lines) if e["event"] == "param" and e["name"] == "GUID_TIMEOUT"]

    with one_vehicle.stub(path, tmp_path, "--lockstep", "--base-port", str(port)):
        events = one_vehicle.fly_one(path, f"udpout:127.0.0.1:{port}", "--lockstep")
        deadline = time.monotonic() + 10.0
        while stub_values()[-1:] != [3.0] and time.monotonic() < deadline:
            time.sleep(0.1)  # the stub takes the last PARAM_SET after the controller has gone
    told = [e for e in events if e["event"] == "setpoint_timeout"]
    assert told == [
        {"event": "setpoint_timeout", "uav": 1, "param": "GUID_TIMEOUT", "was_s": 3.0, "now_s": 2.0, "settled": True}
    ]
    assert [e["now_s"] for e in events if e["event"] == "setpoint_timeout_restored"] == [3.0]
    assert stub_values() == [2.0, 3.0]


def test_a_run_stopped_with_sigterm_still_leaves_its_results(tmp_path: Path) -> None:
    out = tmp_path / "stopped"
    proc = subprocess.Popen(
        [SWARM, "run", str(MISSIONS / "regular.yaml"), "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 120
        # Stop it once the law has flown a while: the controllers' events say so (every 20 steps).
        while time.monotonic() < deadline:
            logs = list(out.glob("controller-*.jsonl"))
            if logs and any('"flown": 40' in p.read_text() for p in logs):
                break
            time.sleep(0.1)
        proc.terminate()
        proc.wait(60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1
    res = json.loads((out / "result.json").read_text())
    assert res["ended"] == "interrupted"
    assert 30 < res["steps"] < 500
    verify = subprocess.run(
        [*rerun_cli(), "rrd", "verify", str(out / "flight.rrd")], capture_output=True, timeout=120, check=False
    )
    assert verify.returncode == 0
    leftovers = subprocess.run(["pgrep", "-f", f"autopilot_stub .*{out}"], capture_output=True, check=False)
    assert leftovers.stdout == b""


@pytest.mark.wall_clock
def test_a_vehicles_mission_flies_given_endpoints_on_the_wall_clock(tmp_path: Path) -> None:
    """Real vehicles are MAVLink URLs in the mission; the runner starts no stub and judges the flight on
    the vehicles' own telemetry. Here the 'real vehicles' are a stub started on its own, at real time."""
    base = free_udp_ports(6, contiguous=True)[0]
    d = yaml.safe_load((MISSIONS / "regular.yaml").read_text())
    d["duration_s"] = 8
    d["vehicles"] = [f"udpout:127.0.0.1:{base + i}" for i in range(6)]
    path = tmp_path / "field.yaml"
    path.write_text(yaml.safe_dump(d))
    stub = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "autopilot_stub",
            str(path),
            "--base-port",
            str(base),
            "--speedup",
            "1",
            "--truth",
            str(tmp_path / "stub-truth.csv"),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=dict(os.environ, MAVLINK20="1"),
    )
    try:
        assert stub.stdout is not None
        assert stub.stdout.readline().startswith("vehicle 1 ")
        out = tmp_path / "run"
        proc = subprocess.run(
            [SWARM, "run", str(path), "--out", str(out), "--no-recording", "--timeout", "150", "--min-coverage", "0"],
            capture_output=True,
            text=True,
            timeout=200,
            check=False,
        )
    finally:
        stub.terminate()
        stub.wait(10)
    res = json.loads((out / "result.json").read_text())
    assert res["ended"] == "completed", proc.stdout[-1500:]
    assert res["lockstep"] is False and not (out / "truth.csv").exists()
    assert 14 <= res["steps"] <= 16  # 8 s of telemetry sampled every 0.5 s (the last sample may be missing)
    # On the wall clock (and a loaded machine) the flight is not repeatable: judge that it was judged.
    assert isinstance(res["collisions"], int) and math.isfinite(res["min_separation"])
    # The telemetry-based flight agrees with the stub's own record of it.
    traj = results.read_trajectory_csv(out / "trajectory.csv")
    truth = results.read_trajectory_csv(tmp_path / "stub-truth.csv")
    moved = traj.x_m[-1] - traj.x_m[0]
    # Forward, all of them: real vehicles are taken for copters that cannot stop at once (swarm.node.margins), and the
    # safety filter holds some back in the zig-zag start.
    # (A fixed metre was not derived: on a fresh clone's full run the filter held UAV 3 to 0.83 m in those 8 s.)
    assert all(0.0 < float(v) < 8 * 2.5 for v in moved), (moved.tolist(), res.get("safety"))
    assert float(truth.x_m[-1].max()) >= float(traj.x_m[-1].max()) - 1.0


def test_a_cut_autopilot_link_is_noticed_and_recovered(tmp_path: Path) -> None:
    d = yaml.safe_load((MISSIONS / "regular.yaml").read_text())
    d["duration_s"] = 40
    path = tmp_path / "cut.yaml"
    path.write_text(yaml.safe_dump(d))
    out = tmp_path / "run"
    proc = subprocess.run(
        [
            SWARM,
            "run",
            str(path),
            "--out",
            str(out),
            "--no-recording",
            "--no-figure",
            "--cut-link",
            "3@10+5",
            "--min-coverage",
            "0",
            "--timeout",
            "200",
        ],
        capture_output=True,
        text=True,
        timeout=260,
        check=False,
    )
    res = json.loads((out / "result.json").read_text())
    assert res["ended"] == "completed", proc.stdout[-1500:]
    relay = next(e for e in res["injected"] if e["event"] == "relay")["counts"]
    assert relay["cut_down"] > 0 and relay["down"] > relay["cut_down"]
    events = [json.loads(x)["event"] for x in (out / "controller-3.jsonl").read_text().splitlines()]
    assert "autopilot_lost" in events and "autopilot_back" in events
    assert events.index("autopilot_lost") < events.index("autopilot_back") < events.index("done")


@pytest.mark.parametrize(
    ("name", "extra", "why"),
    [
        ("extreme.yaml", [], "collisions"),  # it starts outside the valley: collisions from the first step
        # Coverage counted from 30 m before the start: the first 18 m of it nobody sweeps.
        ("regular.yaml", ["--min-coverage", "0.999"], "coverage"),
    ],
)
def test_run_exits_1_when_the_flight_falls_short(tmp_path: Path, name: str, extra: list[str], why: str) -> None:
    d = yaml.safe_load((MISSIONS / name).read_text())
    d["duration_s"] = 5
    if why == "coverage":
        d["coverage_from_x"] = -30
    path = tmp_path / name
    path.write_text(yaml.safe_dump(d))
    proc = subprocess.run(
        [
            SWARM,
            "run",
            str(path),
            "--out",
            str(tmp_path / "run"),
            "--no-recording",
            "--no-figure",
            "--timeout",
            "120",
            *extra,
        ],
        capture_output=True,
        text=True,
        timeout=200,
        check=False,
    )
    assert proc.returncode == 1, proc.stdout[-1500:]
    res = json.loads((tmp_path / "run" / "result.json").read_text())
    assert res["ended"] == "completed"
    assert res["collisions"] > 0 if why == "collisions" else res["coverage"] < 0.999


def test_a_controller_killed_with_sigkill_loses_nothing_and_its_vehicle_is_avoided(tmp_path: Path) -> None:
    # The regular mission to t = 60 s, UAV 3's controller SIGKILLed 20 s into the law: its vehicle brakes
    # on the GUIDED timeout and hovers; UAVs 2 and 4 re-link and pass it.
    d = yaml.safe_load((MISSIONS / "regular.yaml").read_text())
    d["duration_s"] = 60
    path = tmp_path / "kill.yaml"
    path.write_text(yaml.safe_dump(d))
    out = tmp_path / "killed"
    proc = subprocess.run(
        [SWARM, "run", str(path), "--out", str(out), "--kill-controller", "3@20", "--timeout", "200"],
        capture_output=True,
        text=True,
        timeout=260,
        check=False,
    )
    res = json.loads((out / "result.json").read_text())
    assert res["ended"] == "completed", proc.stdout[-2000:] + proc.stderr[-2000:]
    assert {"event": "killed", "uav": 3, "law_time_s": 20.0} in res["injected"]
    assert not [e for e in res["collision_episodes"] if 3 in e["uavs"]]
    traj = results.read_trajectory_csv(out / "trajectory.csv")
    assert traj.steps == 121
    # UAV 3 stopped (it moved less than 3 m over the last 30 s), the others went on.
    assert math.hypot(traj.x_m[-1, 2] - traj.x_m[60, 2], traj.y_m[-1, 2] - traj.y_m[60, 2]) < 3.0
    assert traj.x_m[-1, 3] - traj.x_m[60, 3] > 20.0
    relinked = [
        json.loads(line)
        for i in (2, 4)
        for line in (out / f"controller-{i}.jsonl").read_text().splitlines()
        if '"relinked"' in line
    ]
    assert {(e["uav"], e.get("prev"), e.get("next")) for e in relinked} >= {(2, 1, 4), (4, 2, 5)}
    # The dead controller's tlog up to its last flush still reads back.
    from swarm.mavlink.link import connection

    log = connection(str(out / "uav-3.tlog"))
    positions = 0
    while (msg := log.recv_match(blocking=False)) is not None:
        positions += msg.get_type() == "GLOBAL_POSITION_INT"
    assert positions > 20
    verify = subprocess.run(
        [*rerun_cli(), "rrd", "verify", str(out / "flight.rrd")], capture_output=True, timeout=120, check=False
    )
    assert verify.returncode == 0


def _fly(tmp_path: Path, name: str, changes: dict[str, object], *args: str) -> tuple[dict[str, Any], Path]:
    d = yaml.safe_load((MISSIONS / "regular.yaml").read_text())
    d.update(changes)
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(d))
    out = tmp_path / name
    proc = subprocess.run(
        [SWARM, "run", str(path), "--out", str(out), "--no-recording", "--no-figure", "--timeout", "200", *args],
        capture_output=True,
        text=True,
        timeout=260,
        check=False,
    )
    res = json.loads((out / "result.json").read_text())
    assert res["ended"] == "completed", proc.stdout[-1500:] + proc.stderr[-1500:]
    return res, out


def test_in_lockstep_prediction_changes_nothing_and_without_the_filter_the_engine_is_flown(tmp_path: Path) -> None:
    """Every prediction term measures 0 in lockstep (the step's setpoint acts from the step's position, peers'
    states are of the same step): the same trajectory to the byte. Without the filter it is the paper's law,
    as the engine flies it (up to the barrier sensor's ring: the engine's borders are exact)."""
    plain = {"duration_s": 60, "safety": {"filter": "off", "prediction": "off"}}
    predicted = {"duration_s": 60, "safety": {"filter": "off", "prediction": "on"}}
    res, out_plain = _fly(tmp_path, "plain", plain)
    _, out_predicted = _fly(tmp_path, "predicted", predicted)
    assert (out_plain / "trajectory.csv").read_bytes() == (out_predicted / "trajectory.csv").read_bytes()
    m = mission.load(tmp_path / "plain.yaml")
    engine = metrics.evaluate(sim.run(m).trajectory, m.task)
    assert res["steps"] == engine["steps"] == 120 and res["safety"]["interventions"] == 0
    assert abs(float(res["min_separation"]) - engine["min_separation"]) <= 0.1


@pytest.mark.wall_clock
def test_a_wall_clock_run_reports_each_uavs_timing(tmp_path: Path) -> None:
    """On the wall clock every controller measures its telemetry's age, the latency until its setpoint acts
    and its peers' ages (the stub answers TIMESYNC and sends GPS time in SYSTEM_TIME), and reports them."""
    res, out = _fly(tmp_path, "wall", {"duration_s": 8}, "--speedup", "5", "--min-coverage", "0")
    assert res["lockstep"] is False
    per_uav = res["timing"]["per_uav"]
    assert sorted(per_uav) == [str(i) for i in range(1, 7)]
    for uav, t in per_uav.items():
        done = next(
            json.loads(line)
            for line in (out / f"controller-{uav}.jsonl").read_text().splitlines()
            if json.loads(line)["event"] == "done"
        )
        assert t["clock"] == "gps" and t["timesync_exchanges"] > 0 and t["one_way_s"] >= 0
        assert t["telemetry_age_s"]["count"] == t["latency_s"]["count"] == done["flown"]
        # A report is never younger than nothing, and its setpoint acts after it was answered.
        assert t["telemetry_age_s"]["min"] >= 0 and t["latency_s"]["min"] >= t["telemetry_age_s"]["min"]
        assert t["peer_age_s"]["count"] > 0
        assert res["safety"]["per_uav"][uav]["steps"] == done["flown"]
    for name in ("telemetry_age_s", "latency_s", "peer_age_s"):
        assert res["timing"][name]["max"] >= res["timing"][name]["mean"] >= 0

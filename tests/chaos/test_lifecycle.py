"""No orphans, nothing lost: `swarm run` killed, interrupted, stalled and out of disk, against real
processes; `swarm sim` sent SIGTERM. Each run is a two-UAV mission signalled as soon as its processes
are up, so the whole file stays short."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
import yaml

from swarm.io import lifecycle, results
from swarm.run import runner
from tests.conftest import MISSIONS

SWARM = str(Path(sys.executable).with_name("swarm"))
GONE_WITHIN_S = 3.0  # after the runner dies, its children follow (parent-death signal, closed pipe)


def two_uavs(tmp_path: Path, duration_s: float = 60.0, name: str = "two.yaml") -> Path:
    d = yaml.safe_load((MISSIONS / "regular.yaml").read_text())
    d["duration_s"] = duration_s
    d["uavs"] = [d["uavs"][0], d["uavs"][-1]]
    path = tmp_path / name
    path.write_text(yaml.safe_dump(d))
    return path


def start_run(mission: Path, out: Path, *extra: str, figure: bool = False) -> subprocess.Popen[bytes]:
    log = open(out.with_name(out.name + ".log"), "wb")  # noqa: SIM115  # the child holds it
    quick = ["--no-recording"] + ([] if figure else ["--no-figure"])
    with log:
        return subprocess.Popen(
            [SWARM, "run", str(mission), "--out", str(out), *quick, *extra],
            stdout=log,
            stderr=subprocess.STDOUT,
        )


def result(out: Path) -> dict[str, Any]:
    res = json.loads((out / "result.json").read_text())
    assert isinstance(res, dict)
    return res


def wait_for_children(proc: subprocess.Popen[bytes], out: Path, timeout_s: float = 60.0) -> list[int]:
    """The run's processes, once result.json names them all and the stub has recorded a step."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        assert proc.poll() is None, (out.with_name(out.name + ".log")).read_text()[-2000:]
        with_truth = (out / "truth.csv").is_file() and (out / "truth.csv").stat().st_size > 100
        try:
            pids = result(out).get("processes")
        except (OSError, ValueError):
            pids = None
        if isinstance(pids, dict) and len(pids) == 3 and with_truth:
            return [int(p) for p in pids.values()]
        time.sleep(0.05)
    raise AssertionError("the run's processes did not come up")


def started(tmp_path: Path, out: Path, cleanup: Any) -> tuple[subprocess.Popen[bytes], list[int]]:
    """A two-UAV run into ``out``, handed to the cleanup, once its children are up: the runner and their pids."""
    proc = start_run(two_uavs(tmp_path), out)
    cleanup[0].append(proc)
    cleanup[1].append(out)
    return proc, wait_for_children(proc, out)


def wait_for_flight(proc: subprocess.Popen[bytes], out: Path, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    log = out / "controller-1.jsonl"
    while not (log.is_file() and '"event": "progress"' in log.read_text()):
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.05)


def alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat[stat.rfind(")") + 2] not in "ZX"


def mentioning(out: Path) -> list[int]:
    """Live processes whose command line names the run directory (whatever the runner started)."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes()
        except OSError:
            continue
        if str(out).encode() in cmdline and alive(int(entry.name)):
            found.append(int(entry.name))
    return found


def left_after(pids: list[int], out: Path, within_s: float, runner_pid: int | None = None) -> list[int]:
    """The run's processes (but its runner) still alive after ``within_s`` (sooner if none is)."""
    deadline = time.monotonic() + within_s
    while True:
        left = sorted(({p for p in pids if alive(p)} | set(mentioning(out))) - {runner_pid})
        if not left or time.monotonic() > deadline:
            return left
        time.sleep(0.05)


@pytest.fixture
def cleanup() -> Any:
    """Whatever a failed test leaves running is killed (by pid, not by name)."""
    started: list[subprocess.Popen[bytes]] = []
    dirs: list[Path] = []
    yield started, dirs
    for proc in started:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    for out in dirs:
        for pid in mentioning(out):
            os.kill(pid, signal.SIGKILL)


@pytest.mark.wall_clock
def test_sigkill_of_the_runner_leaves_no_process_and_the_next_plot_says_killed(tmp_path: Path, cleanup: Any) -> None:
    out = tmp_path / "run"
    proc, pids = started(tmp_path, out, cleanup)
    assert result(out)["ended"] == "running" and result(out)["runner"]["pid"] == proc.pid
    proc.send_signal(signal.SIGKILL)
    proc.wait(10)
    assert left_after(pids, out, GONE_WITHIN_S) == []
    # The stub stopped in order (on its parent-death SIGTERM or its closed pipe): its record reads back.
    assert "stopped: " in (out / "stub.log").read_text()
    assert results.read_trajectory_csv(out / "truth.csv").steps > 0
    plot = subprocess.run([SWARM, "plot", str(out)], capture_output=True, text=True, timeout=60, check=False)
    assert plot.returncode != 0 and "killed" in plot.stderr, plot.stderr
    assert result(out)["ended"] == "killed"
    assert lifecycle.reconcile(out) is None  # said once, and result.json says it from now on


@pytest.mark.wall_clock
@pytest.mark.parametrize(
    ("signals", "code"),
    [((signal.SIGTERM,), 1), ((signal.SIGINT,) * 2, 1), ((signal.SIGINT,) * 3, 130)],
    ids=["sigterm", "two-ctrl-c", "three-ctrl-c"],
)
def test_an_interrupted_run_says_so_and_leaves_no_process(
    tmp_path: Path, cleanup: Any, signals: tuple[signal.Signals, ...], code: int
) -> None:
    out = tmp_path / "run"
    # Three: the runner must be busy when the third comes, so it has a flight to judge and draw.
    proc = start_run(two_uavs(tmp_path), out, figure=len(signals) == 3)
    cleanup[0].append(proc)
    cleanup[1].append(out)
    pids = wait_for_children(proc, out)
    if len(signals) == 3:
        wait_for_flight(proc, out)
    if len(signals) > 1:
        # A controller that does not answer its SIGTERM: an orderly stop would wait the whole grace for
        # it, so a run stopped sooner shows that the second interrupt killed at once.
        os.kill(result(out)["processes"]["controller-2"], signal.SIGSTOP)
    sent = time.monotonic()
    for k, sig in enumerate(signals):
        proc.send_signal(sig)
        time.sleep(0.3 if k == 0 else 0.02)  # the first: the runner is stopping in order by the second
    assert proc.wait(30) == code
    took_s = time.monotonic() - sent
    assert result(out)["ended"] == "interrupted"
    assert left_after(pids, out, 1.0) == []
    if len(signals) > 1:
        assert took_s < runner.CONTROLLER_GRACE_S - 1.0
    assert not (out / ".space-reserve").exists()


def test_interrupts_count_up_to_kill_and_exit() -> None:
    calls: list[str] = []
    interrupts = lifecycle.Interrupts()
    interrupts.kill, interrupts.exit = (lambda: calls.append("kill")), (lambda: calls.append("exit"))
    assert not interrupts.requested
    interrupts.handle(signal.SIGTERM, None)
    assert interrupts.requested and calls == []
    interrupts.handle(signal.SIGINT, None)
    assert calls == ["kill"]
    interrupts.handle(signal.SIGINT, None)
    assert calls == ["kill", "kill", "exit"]


@pytest.mark.wall_clock
def test_a_stalled_runner_is_left_by_its_children_after_the_watchdog(tmp_path: Path, cleanup: Any) -> None:
    out = tmp_path / "run"
    proc, pids = started(tmp_path, out, cleanup)
    proc.send_signal(signal.SIGSTOP)  # alive, its pipes open, but silent
    try:
        stopped = time.monotonic()
        assert left_after(pids, out, lifecycle.WATCHDOG_S + 4.0, runner_pid=proc.pid) == []
        assert time.monotonic() - stopped > lifecycle.WATCHDOG_S - lifecycle.HEARTBEAT_S - 0.5
        assert "watchdog: no word from the runner" in (out / "stub.log").read_text()
    finally:
        proc.kill()
        proc.send_signal(signal.SIGCONT)
        proc.wait(10)


def test_a_full_disk_ends_the_run_disk_full_keeping_what_was_written(tmp_path: Path) -> None:
    if shutil.which("unshare") is None:
        pytest.skip("no unshare(1) to mount a small tmpfs without privileges")
    disk, kept = tmp_path / "disk", tmp_path / "kept"
    disk.mkdir()
    probe = subprocess.run(
        ["unshare", "-rm", "mount", "-t", "tmpfs", "-o", "size=200k", "tmpfs", str(disk)],
        capture_output=True,
        text=True,
        check=False,
    )
    if probe.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here (unshare -rm mount: {probe.stderr.strip()})")
    mission = two_uavs(tmp_path)
    out = disk / "run"
    # In a mount namespace of its own the tmpfs lives as long as the shell: copy the run out before it ends.
    script = (
        f'mount -t tmpfs -o size=200k tmpfs "{disk}" && '
        f'"{SWARM}" run "{mission}" --out "{out}" --no-recording --no-figure --timeout 60; '
        f'echo "exit $?"; cp -a "{out}" "{kept}"'
    )
    proc = subprocess.run(["unshare", "-rm", "sh", "-c", script], capture_output=True, text=True, timeout=90)
    assert "exit 1" in proc.stdout, proc.stdout[-2000:] + proc.stderr[-2000:]
    res = result(kept)
    assert res["ended"] == "disk_full", res
    assert "disk_full" in res and res["not_written"]
    assert not (kept / ".space-reserve").exists()
    # What was written is kept, and reads back though the last row may be half written.
    truth = results.read_trajectory_csv(kept / "truth.csv")
    assert truth.steps > 0 and truth.n == 2
    assert mentioning(out) == []


def test_half_written_last_rows_are_left_out(tmp_path: Path) -> None:
    path = tmp_path / "truth.csv"
    whole = results.TRAJECTORY_HEADER + "\n"
    for step in range(3):
        whole += "".join(f"{step},{step * 0.5:.3f},{u},{step:.6f},{u:.6f},0.000000,0.500000\n" for u in (1, 2))
    for cut, steps in ((len(whole), 3), (len(whole) - 10, 2), (len(whole) - 44, 2), (len(whole) - 90, 2)):
        path.write_text(whole[:cut])
        traj = results.read_trajectory_csv(path)
        assert traj.steps == steps and traj.n == 2 and bool((traj.x_m == traj.x_m).all()), cut
    path.write_text(results.TRAJECTORY_HEADER + "\n0,0.0")
    assert results.read_trajectory_csv(path).steps == 0


def _catches_sigterm(pid: int) -> bool:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("SigCgt:"):
            return bool(int(line.split()[1], 16) >> (signal.SIGTERM - 1) & 1)
    return False


def test_swarm_sim_writes_its_results_on_sigterm(tmp_path: Path) -> None:
    mission, out = two_uavs(tmp_path, duration_s=3000.0), tmp_path / "sim"
    proc = subprocess.Popen(
        [SWARM, "sim", str(mission), "--out", str(out), "--no-recording", "--no-figure"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    try:
        deadline = time.monotonic() + 30
        while not _catches_sigterm(proc.pid):  # its handler is in: the flight is about to start
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.02)
        time.sleep(0.5)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(60) == 1
    finally:
        if proc.poll() is None:
            proc.kill()
    res = result(out)
    assert str(res["ended"]).startswith("interrupted"), res["ended"]
    assert 0 < results.read_trajectory_csv(out / "trajectory.csv").steps < 6000


def test_two_stubs_started_at_once_write_to_two_directories(tmp_path: Path) -> None:
    mission = two_uavs(tmp_path, duration_s=10.0)
    stub = str(Path(sys.executable).with_name("autopilot-stub"))
    argv = [stub, str(mission), "--base-port", "0", "--lockstep", "--speedup", "50", "--max-time", "0.5"]
    procs = [subprocess.Popen(argv, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE) for _ in range(2)]
    for p in procs:
        _, err = p.communicate(timeout=60)
        assert p.returncode == 0, err
    made = sorted((tmp_path / "runs").iterdir())
    assert len(made) == 2 and all(results.read_trajectory_csv(d / "truth.csv").steps > 0 for d in made)

"""Chaos probes of the input edge, as a careless or hostile user would try them, against real processes:
devices and FIFOs as missions, a mission whose x range is enormous, borders that are not finite where the
swarm flies, numbers of 1991 digits, bad flags, taken ports, and --out aimed at what it must not overwrite.

Every input error ends the same way: exit 2, one line on stderr naming the file, key or flag, no traceback.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import pytest
import yaml

from swarm import cli
from swarm.io import rundir
from swarm.net import keys
from tests.conftest import MISSIONS

SWARM = str(Path(sys.executable).with_name("swarm"))
REGULAR = MISSIONS / "regular.yaml"
MAX_MB = 100.0


@dataclass(frozen=True)
class Probe:
    code: int
    stdout: str
    stderr: str
    elapsed_s: float
    max_rss_mb: float


# Linux counts the memory of the image a process was forked from (pytest's, hundreds of MB once the suite has
# imported numpy, Rerun and the engine) in its peak: the measured process is started by a small launcher, and
# the launcher reports its peak (wait4) in a file.
LAUNCHER = """
import os, subprocess, sys
proc = subprocess.Popen(sys.argv[2:])
_, status, usage = os.wait4(proc.pid, 0)
with open(sys.argv[1], "w") as f:
    f.write(str(usage.ru_maxrss))
sys.exit(os.waitstatus_to_exitcode(status))
"""


def measure(argv: list[str], cwd: Path | None = None, timeout_s: float = 30.0) -> Probe:
    """Run ``argv`` and measure it: wall time, and the peak memory of that one process (wait4)."""
    with (
        tempfile.TemporaryFile("w+") as out,
        tempfile.TemporaryFile("w+") as err,
        tempfile.NamedTemporaryFile("r") as peak,
    ):
        start = time.monotonic()
        launch = [sys.executable, "-S", "-c", LAUNCHER, peak.name, *argv]
        proc = subprocess.Popen(
            launch, stdout=out, stderr=err, stdin=subprocess.DEVNULL, cwd=cwd, start_new_session=True
        )
        while True:
            pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
            if pid:
                break
            if time.monotonic() - start > timeout_s:
                os.killpg(proc.pid, signal.SIGKILL)  # the launcher and what it started
                pid, status, usage = os.wait4(proc.pid, 0)
                break
            time.sleep(0.01)
        elapsed = time.monotonic() - start
        proc.returncode = os.waitstatus_to_exitcode(status)  # reaped here, not by Popen
        out.seek(0)
        err.seek(0)
        # ru_maxrss is in kB on Linux
        text = Path(peak.name).read_text().strip()
        peak_kb = float(text) if text else float(usage.ru_maxrss)  # a launcher killed at the timeout: its own
        return Probe(proc.returncode, out.read(), err.read(), elapsed, peak_kb / 1024)


def probe(*args: str, cwd: Path | None = None, timeout_s: float = 30.0) -> Probe:
    """`swarm ARGS`, measured."""
    return measure([SWARM, *args], cwd, timeout_s)


def assert_input_error(p: Probe, *names: str) -> None:
    """Exit 2, one line on stderr that names each of ``names``, no traceback."""
    assert p.code == cli.EXIT_BAD_INPUT, (p.code, p.stderr)
    assert "Traceback" not in p.stderr, p.stderr
    assert p.stderr.startswith("error: ") and p.stderr.count("\n") == 1, p.stderr
    for name in names:
        assert name in p.stderr, (name, p.stderr)


def mission_with(tmp_path: Path, name: str, **changes: object) -> Path:
    data = yaml.safe_load(REGULAR.read_text())
    for key, value in changes.items():
        section, _, sub = key.partition("__")
        if sub:
            data.setdefault(section, {})[sub] = value
        else:
            data[section] = value
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.wall_clock
@pytest.mark.parametrize("command", ["check", "sim", "run"])
def test_a_device_and_a_fifo_are_refused_within_2_s_and_100_mb(command: str, tmp_path: Path) -> None:
    fifo = tmp_path / "mission.fifo"
    os.mkfifo(fifo)
    out = ("--out", str(tmp_path / "out")) if command != "check" else ()
    for target, why in (("/dev/zero", "a character device"), (str(fifo), "a FIFO or pipe nobody writes to")):
        p = probe(command, target, *out, timeout_s=10)
        assert_input_error(p, target, why)
        assert p.elapsed_s < 2.0, (target, p.elapsed_s)
        assert p.max_rss_mb < MAX_MB, (target, p.max_rss_mb)
    assert not (tmp_path / "out").exists()


@pytest.mark.wall_clock
def test_plot_of_a_run_whose_result_is_a_device_or_a_fifo_is_refused(tmp_path: Path) -> None:
    """`swarm plot` and `swarm view` read the result.json of a run directory someone hands them."""
    dev, fifo = tmp_path / "dev", tmp_path / "fifo"
    dev.mkdir()
    (dev / "result.json").symlink_to("/dev/zero")
    fifo.mkdir()
    os.mkfifo(fifo / "result.json")
    for run_dir, why in ((dev, "a character device"), (fifo, "a FIFO or pipe nobody writes to")):
        p = probe("plot", str(run_dir), timeout_s=10)
        assert_input_error(p, str(run_dir), "result.json", why)
        assert p.elapsed_s < 2.0 and p.max_rss_mb < MAX_MB, (p.elapsed_s, p.max_rss_mb)


@pytest.mark.wall_clock
def test_a_key_file_that_is_a_device_is_refused(tmp_path: Path) -> None:
    p = probe("keys", "setup", "--vehicle", "udpout:127.0.0.1:9", "--key-file", "/dev/zero", "--timeout", "1")
    assert_input_error(p, "/dev/zero", "a character device", "signing key file")
    assert p.elapsed_s < 2.0


@pytest.mark.wall_clock
def test_check_of_a_600000_s_mission_stays_small(tmp_path: Path) -> None:
    """720 km of valley: its widths were sampled every 1 cm at once (4 GB); now in chunks, at most 2 million."""
    path = mission_with(tmp_path, "long", duration_s=600000)
    p = probe("check", str(path), timeout_s=60)
    assert p.code == cli.EXIT_OK, p.stderr
    assert "over x in [-5, 720000]" in p.stdout
    assert "narrowest W_n = 4.14" in p.stdout and "widest W_1 = 56.98" in p.stdout
    assert p.max_rss_mb < MAX_MB, p.max_rss_mb
    assert p.elapsed_s < 10.0, p.elapsed_s


@pytest.mark.parametrize(
    ("upper", "value"),
    [("1e308*1e308", "y = inf"), ("sqrt(-1-x*x)", "y = nan"), ("15*cos(0.04*x) + 12 + sqrt(100 - x)", "y = nan")],
)
def test_a_border_not_finite_where_the_swarm_flies_is_invalid(tmp_path: Path, upper: str, value: str) -> None:
    path = mission_with(tmp_path, "bad", valley__upper=upper)
    p = probe("check", str(path))
    assert_input_error(p, str(path), "valley.upper", value, "at x = ")
    if "100 - x" in upper:  # the first x where it fails, not the range's start
        x = float(p.stderr.rsplit("at x = ", 1)[1])
        assert 100.0 < x <= 100.5, p.stderr


def test_sim_refuses_a_non_finite_border_before_flying(tmp_path: Path) -> None:
    path = mission_with(tmp_path, "bad", valley__lower="sqrt(-1-x*x)")
    p = probe("sim", str(path), "--out", str(tmp_path / "out"))
    assert_input_error(p, "valley.lower", "at x = ")
    assert not (tmp_path / "out").exists()


def test_a_constant_of_1991_digits_is_an_input_error(tmp_path: Path) -> None:
    path = mission_with(tmp_path, "digits", valley__upper="1" * 1991)
    p = probe("check", str(path))
    assert_input_error(p, str(path), "valley.upper", "1991 digits")


@pytest.mark.parametrize(
    ("old", "new", "names"),
    [
        ("duration_s: 250", "duration_s: 1" + "0" * 400, ("duration_s", "about 401 digits")),
        ("duration_s: 250", "duration_s: 1" + "0" * 5000, ("not valid YAML", "5001 digits")),
        ("coverage_from_x: 0", "coverage_from_x: 0\nwhen: 2026-13-45", ("not valid YAML", "month")),
        ('  lower: "12.5', '  x_range: [-1.0e+308, 1.0e+308]\n  lower: "12.5', ("valley.x_range", "finite")),
    ],
)
def test_numbers_too_large_for_a_float_are_input_errors(
    tmp_path: Path, old: str, new: str, names: tuple[str, ...]
) -> None:
    path = tmp_path / "big.yaml"
    text = REGULAR.read_text()
    assert old in text
    path.write_text(text.replace(old, new))
    p = probe("check", str(path))
    assert_input_error(p, str(path), *names)


@pytest.mark.parametrize(
    ("args", "flag"),
    [(("--timeout", "-1"), "--timeout"), (("--speedup", "-3"), "--speedup")],
)
def test_run_refuses_a_flag_out_of_range(tmp_path: Path, args: tuple[str, ...], flag: str) -> None:
    p = probe("run", str(REGULAR), "--out", str(tmp_path / "out"), *args)
    assert_input_error(p, flag)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "argv",
    [
        ["run", "M", "--timeout", "nan"],
        ["run", "M", "--speedup", "0"],
        ["run", "M", "--min-coverage", "1.5"],
        ["run", "M", "--wind", "-1"],
        ["run", "M", "--fault-seed", "-2"],
        ["run", "M", "--peer-loss", "2"],
        ["run", "M", "--mavlink-delay", "-0.1"],
        ["run", "M", "--peer-jitter", "inf"],
        ["controller", "M", "--uav", "0"],
        ["controller", "M", "--uav", "1", "--speedup", "-1"],
        ["controller", "M", "--uav", "1", "--baud", "0"],
        ["controller", "M", "--uav", "1", "--start-step", "-1"],
        ["controller", "M", "--uav", "1", "--peer-max-age", "0"],
        ["controller", "M", "--uav", "1", "--watchdog", "-5"],
        ["keys", "setup", "--timeout", "-5"],
        ["keys", "off", "--baud", "-9600"],
    ],
)
def test_every_numeric_flag_is_checked(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    """The parser alone, in process (each a real process would cost a start-up for one line)."""
    with pytest.raises(SystemExit) as stop:
        cli.build_parser().parse_args(argv)
    assert stop.value.code == cli.EXIT_BAD_INPUT
    err = capsys.readouterr().err
    flag = next(a for a in reversed(argv) if a.startswith("--"))
    assert err.startswith("error: ") and err.count("\n") == 1 and f"argument {flag}" in err, err


def _read_only_dir(tmp_path: Path) -> Path:
    """A directory this process cannot write in: a chmod 500 one, or (root ignores modes) sysfs."""
    if os.geteuid() == 0:
        return Path("/sys")
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    return ro


@pytest.mark.parametrize("command", ["sim", "run"])
def test_out_a_file_or_a_read_only_directory_is_an_input_error(command: str, tmp_path: Path) -> None:
    a_file = tmp_path / "a-file"
    a_file.write_text("mine\n")
    p = probe(command, str(REGULAR), "--out", str(a_file))
    assert_input_error(p, "--out", str(a_file), "not a directory")
    assert a_file.read_text() == "mine\n"
    target = _read_only_dir(tmp_path) / "run"
    p = probe(command, str(REGULAR), "--out", str(target))
    assert_input_error(p, "--out", str(target))


def test_a_taken_peer_port_is_an_input_error(tmp_path: Path) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        port = taken.getsockname()[1]
        peers = [f"127.0.0.1:{port if k == 2 else 1}" for k in range(6)]
        path = mission_with(tmp_path, "peers", network__peers=peers)
        key = keys.write_new_key(tmp_path / "peer.key", os.urandom(32))
        p = probe("controller", str(path), "--uav", "3", "--mavlink", "udpout:127.0.0.1:9", "--peer-key-file", str(key))
    assert_input_error(p, str(path), "network.peers[2]", f"127.0.0.1:{port}")


@pytest.mark.parametrize(
    ("args", "names"),
    [
        (("--mavlink", "udpin:127.0.0.1:xx"), ("--mavlink", "udpin:HOST:PORT")),
        (("--mavlink", "udpout:127.0.0.1:9", "--tlog", "/nonexistent/u.tlog"), ("--tlog", "/nonexistent/u.tlog")),
        (("--mavlink", "udpout:127.0.0.1:9", "--trace", "/nonexistent/t.jsonl"), ("--trace", "/nonexistent/t.jsonl")),
    ],
)
def test_a_controller_with_a_bad_url_or_output_file_says_which(
    tmp_path: Path, args: tuple[str, ...], names: tuple[str, ...]
) -> None:
    key = keys.write_new_key(tmp_path / "peer.key", os.urandom(32))
    p = probe("controller", str(REGULAR), "--uav", "1", "--peer-key-file", str(key), *args)
    assert_input_error(p, *names)


def _short(tmp_path: Path) -> Path:
    """The regular mission cut to 20 s: these tests are about directories, not the flight."""
    return mission_with(tmp_path, "regular", duration_s=20)


def _sim(tmp_path: Path, *args: str) -> Probe:
    return probe("sim", str(_short(tmp_path)), "--no-figure", "--no-recording", *args, cwd=tmp_path)


def test_out_an_existing_run_directory_refuses_unless_force(tmp_path: Path) -> None:
    out = tmp_path / "run"
    first = _sim(tmp_path, "--out", str(out))
    assert first.code == cli.EXIT_OK, first.stderr
    before = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    assert "result.json" in before and "trajectory.csv" in before
    for command in ("sim", "run"):
        p = probe(command, str(REGULAR), "--out", str(out), cwd=tmp_path)
        assert_input_error(p, "--out", str(out), "--force")
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == before  # nothing touched, nothing mixed
    (out / "stale.log").write_text("from the first run\n")
    forced = _sim(tmp_path, "--out", str(out), "--force")
    assert forced.code == cli.EXIT_OK, forced.stderr
    assert not (out / "stale.log").exists()
    assert json.loads((out / "result.json").read_text())["ended"] == "completed"


def test_force_never_empties_a_directory_that_is_not_a_run(tmp_path: Path) -> None:
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("years of work\n")
    for command in ("sim", "run"):
        p = probe(command, str(REGULAR), "--out", str(mine), "--force", cwd=tmp_path)
        assert_input_error(p, "--out", str(mine), "not a run directory")
    assert [p.name for p in mine.iterdir()] == ["thesis.tex"]


def test_force_refuses_a_run_directory_holding_the_mission_it_flies(tmp_path: Path) -> None:
    out = tmp_path / "run"
    out.mkdir()
    (out / rundir.MARKER).write_text("")
    (out / "mission.yaml").write_text(REGULAR.read_text())
    p = probe("sim", str(out / "mission.yaml"), "--out", str(out), "--force", cwd=tmp_path)
    assert_input_error(p, "--out", "mission.yaml")
    assert (out / "mission.yaml").is_file()


def test_two_runs_started_together_get_two_directories(tmp_path: Path) -> None:
    argv = [SWARM, "sim", str(_short(tmp_path)), "--no-figure", "--no-recording"]
    procs = [subprocess.Popen(argv, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE) for _ in "ab"]
    for proc in procs:
        _, err = proc.communicate(timeout=60)
        assert proc.returncode == cli.EXIT_OK, err
    dirs = sorted((tmp_path / "runs").iterdir())
    assert len(dirs) == 2 and all(d.name.startswith("regular-") for d in dirs)
    for d in dirs:
        assert json.loads((d / "result.json").read_text())["ended"] == "completed"


def test_the_memory_figure_is_that_of_the_one_process() -> None:
    """The bounds above mean something: a process that touches 200 MB is measured at 200 MB."""
    touch = "b = bytearray(200 * 2**20)\nb[::4096] = b'x' * len(b[::4096])"
    assert measure([sys.executable, "-c", touch]).max_rss_mb > 190


@pytest.mark.parametrize("flag", ["--max-time", "--watchdog"])
def test_the_stub_refuses_a_time_that_is_not_positive(flag: str) -> None:
    p = measure([sys.executable, "-m", "autopilot_stub", str(REGULAR), flag, "-1", "--no-truth"], timeout_s=20)
    assert_input_error(p, flag)

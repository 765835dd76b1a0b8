"""`swarm run`: start, supervise and stop the autopilot stub and one controller process per UAV, then
judge the flight on ground truth and write its results.

Without a ``vehicles:`` list the runner starts ``autopilot-stub`` (lockstep by default) and N
controllers on free loopback ports; with one it starts only the controllers, pointed at those MAVLink
URLs, on the wall clock, and judges the flight on the vehicles' own telemetry (their .tlog files).

The run directory holds, as the run goes: ``result.json`` (written at the start with ``ended:
"running"`` and rewritten at the end, so a crash still says so), ``truth.csv`` (the stub's record),
``uav-<i>.tlog``, ``controller-<i>.log`` (stderr) and ``controller-<i>.jsonl`` (its events),
``stub.log``; at the end ``trajectory.csv`` (the flight from the law's start), ``figure.png`` and
``flight.rrd``.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import selectors
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any, TextIO

import numpy as np
import numpy.typing as npt

from swarm.core import metrics, safety
from swarm.core.metrics import Trajectory
from swarm.core.plan import LawStart
from swarm.io import lifecycle, results
from swarm.mission.loader import Mission
from swarm.net.faults import LinkFaults
from swarm.node import events
from swarm.run import sim

if TYPE_CHECKING:
    # Imported where a relay is made: it brings pymavlink (a fifth of the runner's start-up), which a run
    # without MAVLink faults or a link cut does not use (the controllers speak MAVLink, not the runner).
    from swarm.mavlink.relay import Relay

STUB_START_TIMEOUT_S = 30.0
# Nobody in by default: the keys a run makes for itself, and how to join it (a ground station, a test).
PEER_KEY_NAME = "peer.key"
SIGNING_KEY_NAME = "signing.key"
JOIN_NAME = "join.json"
CONTROLLER_GRACE_S = 5.0


@dataclass
class RunOptions:
    lockstep: bool = True
    speedup: float = 1.0
    live: bool = False
    min_coverage: float = 0.999
    figure: bool = True
    recording: bool = True
    timeout_s: float | None = None  # wall-clock limit for the whole flight
    trace: bool = False  # every controller writes controller-N.trace.jsonl (its decisions, step by step)
    python: str = sys.executable
    controller_args: tuple[str, ...] = ()  # passed to every controller (fault injection flags)
    stub_args: tuple[str, ...] = ()  # passed to the autopilot stub (wind)
    kill: tuple[int, float] | None = None  # fault injection: SIGKILL this UAV's controller at this law time
    link_cut: tuple[int, float, float] | None = None  # fault injection: (UAV, law time, seconds) its MAVLink is cut
    mavlink_faults: LinkFaults | None = None  # fault injection on the MAVLink links, in a relay (swarm.mavlink.relay)
    mavlink_fault_uavs: tuple[int, ...] = ()  # whose links; empty: every UAV's
    fault_seed: int = 0
    signing_key: bytes | None = None  # a signed run: the MAVLink relays sign their own frames with it
    # The swarm's peer key if one was given (a flag, the mission's secrets file); None: a fresh one for the run.
    peer_key: bytes | None = None


def free_udp_ports(count: int, host: str = "127.0.0.1", contiguous: bool = False) -> list[int]:
    """Ports nobody listens on now (UDP and TCP), optionally a run of consecutive ones.

    A run of consecutive ones is drawn below the kernel's ephemeral range: between this check and the bind
    of the process it is for (the stub's, seconds later under load) a socket bound to port 0 anywhere on the
    machine (a pymavlink client, another run's peers, a test running beside this one) could take a port of
    it there, never here."""
    rng = np.random.default_rng()
    low = _ephemeral_low()
    lo, hi = (10000, low) if low >= 11000 + count else (20000, 60000)  # a kernel giving out nearly every port
    for _ in range(200):
        if contiguous:
            base = int(rng.integers(lo, hi - count))
            cand = list(range(base, base + count))
        else:
            cand = []
            for _ in range(count):
                with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                    s.bind((host, 0))
                    cand.append(s.getsockname()[1])
        if len(set(cand)) == count and all(_port_free(host, p) for p in cand):
            return cand
    raise RuntimeError(f"no {count} free ports found on {host}")


def _ephemeral_low() -> int:
    """The first port of the kernel's ephemeral range (Linux; 32768 elsewhere, Linux's default)."""
    try:
        return int(Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return 32768


def _port_free(host: str, port: int) -> bool:
    for kind in (socket.SOCK_DGRAM, socket.SOCK_STREAM):
        with socket.socket(socket.AF_INET, kind) as s:
            try:
                s.bind((host, port))
            except OSError:
                return False
    return True


@dataclass
class Proc:
    name: str
    popen: subprocess.Popen[bytes]
    events: IO[str] | None = None  # where its JSON event lines are copied
    buffer: bytes = b""
    done: bool = False
    last: dict[str, Any] = field(default_factory=dict)


@dataclass
class Progress:
    """What the progress line shows."""

    steps: int
    flown: dict[int, int] = field(default_factory=dict)
    x: dict[int, float] = field(default_factory=dict)
    min_sep: float = math.inf
    phases: dict[int, str] = field(default_factory=dict)

    def line(self, period_s: float) -> str:
        flown = min(self.flown.values()) if self.flown else 0
        frac = flown / self.steps if self.steps else 0.0
        bar = "#" * int(30 * frac) + "-" * (30 - int(30 * frac))
        x = max(self.x.values()) if self.x else math.nan
        sep = f"{self.min_sep:.2f}" if math.isfinite(self.min_sep) else "-"
        waiting = sorted({p for p in self.phases.values() if p not in ("flying", "done")})
        extra = f"  waiting: {','.join(waiting)}" if waiting and flown == 0 else ""
        return f"[{bar}] t={flown * period_s:6.1f}s  x={x:7.1f}  min sep={sep}{extra}"


class Runner:
    def __init__(
        self,
        mission: Mission,
        mission_path: Path,
        out: Path,
        options: RunOptions,
        progress_out: TextIO = sys.stdout,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.m = mission
        self.mission_path = mission_path
        self.out = out
        self.opt = options
        self.tty = progress_out.isatty()
        self.progress_out = progress_out
        self.clock = clock
        self.procs: list[Proc] = []
        self.stub: Proc | None = None
        self.progress = Progress(mission.steps)
        self.law_start: dict[int, int] = {}
        self.law_start_wall: dict[int, float] = {}
        # Missions with a plan, as the controllers report it: each main-heading epoch's first adoption
        # (controller step, heading, proposer), when the law came on, the guard's corrections, and the
        # virtual borders each UAV knew at the end.
        self.epochs: dict[int, tuple[int, float, int]] = {}
        self.plan_law_on: dict[int, int] = {}
        self.guarded: dict[int, int] = {}
        self.virtual_borders: dict[int, list[list[list[float]]]] = {}
        # From each controller's "done" event: its timing figures and what its safety filter did.
        self.timing: dict[int, dict[str, Any]] = {}
        self.tallies: dict[int, safety.Tally] = {}
        self.failures: list[str] = []
        self.killed: set[str] = set()  # controllers killed on purpose (fault injection)
        self.relays: dict[int, Relay] = {}  # UAV -> the relay on its MAVLink link (a cut, faults)
        self.events: list[dict[str, Any]] = []
        self.interrupted = False
        self.lost: dict[int, dict[str, Any]] = {}  # UAV -> how its controller let go of it (swarm.mavlink.takeover)
        self.rejected: dict[int, dict[str, dict[str, int]]] = {}  # UAV -> its controller's refused messages
        self.signing_key = options.signing_key  # given, or made for the run (make_keys)
        self.key_files: dict[str, Path] = {}  # "peer", "signing": the keys made for this run
        self.stub_urls: list[str] = []
        self.peer_addrs: list[str] = []
        # SIGINT / SIGTERM while the run lasts (swarm.io.lifecycle): the loops below look at it.
        self.interrupts = lifecycle.Interrupts()
        self.interrupts.kill = self.kill_all
        self.heartbeat: lifecycle.Heartbeat | None = None  # started with the first child
        self.disk_full: str | None = None  # why we think the disk is full, once we do
        self._truth_pos = 0
        # step -> uav -> (t, uav, x, y, heading, speed), until every UAV of the step has arrived
        self._truth_rows: dict[int, dict[int, tuple[float, ...]]] = {}
        self.live: Any = None
        if options.live:
            from swarm.run import record

            self.live = record.Recorder(mission, None, live=True)

    # -- processes ------------------------------------------------------------------------------

    def _spawn(self, name: str, argv: list[str], log: Path, events: Path | None) -> Proc:
        env = dict(os.environ, PYTHONUNBUFFERED="1")  # each child picks its MAVLink version itself (link.connection)
        # The child dies with us (swarm.io.lifecycle): the parent-death signal, checked against our pid, and
        # its watchdog on the stdin pipe that our heartbeat thread writes to.
        env[lifecycle.RUNNER_PID_ENV] = str(os.getpid())
        argv = [*argv, "--watchdog", f"{lifecycle.WATCHDOG_S:g}"]
        with open(log, "ab") as err:
            popen = subprocess.Popen(
                argv, stdout=subprocess.PIPE, stderr=err, stdin=subprocess.PIPE, env=env, start_new_session=True
            )
        if self.heartbeat is None:
            self.heartbeat = lifecycle.Heartbeat()
        self.heartbeat.add(popen.stdin)  # type: ignore[arg-type]
        os.set_blocking(popen.stdout.fileno(), False)  # type: ignore[union-attr]
        proc = Proc(name, popen, open(events, "a", encoding="utf-8") if events else None)  # noqa: SIM115
        self.procs.append(proc)
        return proc

    def start_stub(self) -> list[str]:
        """Start the autopilot stub; return each vehicle's MAVLink URL, UAV 1 first."""
        n = self.m.n
        base = free_udp_ports(n, contiguous=True)[0]
        argv = [
            self.opt.python,
            "-m",
            "autopilot_stub",
            str(self.mission_path),
            "--base-port",
            str(base),
            "--truth",
            str(self.out / "truth.csv"),
            "--events",
            str(self.out / "stub-events.jsonl"),
            *self.opt.stub_args,
        ]
        if "signing" in self.key_files:
            argv += ["--signing-key-file", str(self.key_files["signing"])]
        # In lockstep the bring-up (EKF warm-up, arming, take-off) runs paced: 10x is fast, yet slow enough
        # that a vehicle armed on the ground does not auto-disarm before its take-off command.
        argv += ["--lockstep", "--speedup", "10"] if self.opt.lockstep else ["--speedup", f"{self.opt.speedup:g}"]
        self.stub = self._spawn("stub", argv, self.out / "stub.log", None)
        urls: dict[int, str] = {}
        deadline = self.clock() + STUB_START_TIMEOUT_S
        while len(urls) < n:
            if self.interrupts.requested:
                raise KeyboardInterrupt
            if self.clock() > deadline or self.stub.popen.poll() is not None:
                raise RuntimeError(f"the autopilot stub did not start (see {self.out / 'stub.log'})")
            for line in self._lines(self.stub, timeout=0.1):
                parts = line.split()
                # "vehicle <i> sysid <s> url <URL>"
                if len(parts) >= 6 and parts[0] == "vehicle" and parts[4] == "url":
                    urls[int(parts[1])] = parts[5]
        self.stub_urls = [urls[i] for i in range(1, n + 1)]
        return self.stub_urls

    def start_controllers(self, urls: list[str]) -> None:
        n = self.m.n
        peer_ports = free_udp_ports(n)
        addrs = [f"127.0.0.1:{p}" for p in peer_ports]
        self.peer_addrs = addrs
        for i in range(1, n + 1):
            url = urls[i - 1]
            faulted = self.opt.mavlink_faults is not None and i in (self.opt.mavlink_fault_uavs or (i,))
            if faulted or (self.opt.link_cut is not None and self.opt.link_cut[0] == i):
                from swarm.mavlink.relay import FaultyLink, Relay

                host, _, port = url.partition(":")[2].rpartition(":")
                if not url.startswith("udpout:") or not port.isdigit():
                    raise RuntimeError(f"a relay (link cut, MAVLink faults) needs a udpout: vehicle URL, got {url}")
                link = FaultyLink(
                    self.opt.mavlink_faults if faulted else None,
                    seed=self.opt.fault_seed,
                    uav=i,
                    lockstep=self.opt.lockstep and not self.m.vehicles,
                    speedup=1.0 if self.m.vehicles else self.opt.speedup,
                    signing_key=self.signing_key,
                    unix_minus_wall_s=time.time() - self.clock(),  # the runner reads the clocks, not the link
                )
                self.relays[i] = Relay((host, int(port)), link=link, clock=self.clock)
                url = self.relays[i].url
            argv = [
                self.opt.python,
                "-m",
                "swarm.cli",
                "controller",
                str(self.mission_path),
                "--uav",
                str(i),
                "--mavlink",
                url,
                "--peer-bind",
                addrs[i - 1],
                "--peers",
                ",".join(a for k, a in enumerate(addrs) if k != i - 1),
                "--tlog",
                str(self.out / f"uav-{i}.tlog"),
                *self.opt.controller_args,
            ]
            for flag, name in (("--peer-key-file", "peer"), ("--signing-key-file", "signing")):
                if name in self.key_files:
                    argv += [flag, str(self.key_files[name])]
            if self.opt.trace:
                argv += ["--trace", str(self.out / f"controller-{i}.trace.jsonl")]
            if self.m.vehicles:
                pass  # real vehicles: the wall clock, at real time
            elif self.opt.lockstep:
                argv.append("--lockstep")
            else:
                argv += ["--speedup", f"{self.opt.speedup:g}"]
            self._spawn(f"controller-{i}", argv, self.out / f"controller-{i}.log", self.out / f"controller-{i}.jsonl")

    def _lines(self, proc: Proc, timeout: float = 0.0) -> list[str]:
        out = proc.popen.stdout
        assert out is not None
        if timeout:
            sel = selectors.DefaultSelector()
            sel.register(out, selectors.EVENT_READ)
            sel.select(timeout)
            sel.close()
        try:
            chunk = out.read()
        except (BlockingIOError, ValueError):
            chunk = None
        if chunk:
            proc.buffer += chunk
        *lines, proc.buffer = proc.buffer.split(b"\n")
        return [ln.decode("utf-8", "replace") for ln in lines]

    # -- supervision ----------------------------------------------------------------------------

    def handle_event(self, proc: Proc, line: str) -> None:
        if proc.events is not None and self.disk_full is None:
            try:
                proc.events.write(line + "\n")
                proc.events.flush()
            except OSError as exc:
                if not lifecycle.is_disk_full(exc):
                    raise
                self.disk_full = f"writing {proc.name}'s events: {exc.strerror}"
        ev = events.parse(line)
        if ev is not None:
            handler = _HANDLERS.get(type(ev))
            if handler is not None:
                handler(self, proc, ev)

    def _on_phase(self, proc: Proc, ev: events.PhaseChanged) -> None:
        self.progress.phases[ev.uav] = ev.phase

    def _on_law_start(self, proc: Proc, ev: events.LawStarted) -> None:
        uav = ev.uav
        self.law_start[uav] = ev.step
        cut = self.opt.link_cut
        if cut is not None and uav == cut[0] and uav in self.relays:
            from swarm.mavlink.relay import Cut

            self.relays[uav].cut = Cut(ev.time_ms + round(cut[1] * 1000), round(cut[2] * 1000))
            self.events.append({"event": "link_cut", "uav": uav, "law_time_s": cut[1], "for_s": cut[2]})
        self.law_start_wall[uav] = ev.wall_time

    def _on_progress(self, proc: Proc, ev: events.Progress) -> None:
        uav = ev.uav
        self.progress.flown[uav] = ev.flown
        self.progress.x[uav] = ev.x
        kill = self.opt.kill
        due = kill is not None and uav == kill[0] and self.progress.flown[uav] * self.m.period_s >= kill[1]
        if due and proc.popen.poll() is None and proc.name not in self.killed:
            os.killpg(proc.popen.pid, signal.SIGKILL)
            self.killed.add(proc.name)
            self.events.append(
                {"event": "killed", "uav": uav, "law_time_s": self.progress.flown[uav] * self.m.period_s}
            )

    def _on_done(self, proc: Proc, ev: events.Done) -> None:
        uav = ev.uav
        self.progress.flown[uav] = ev.flown
        self.progress.phases[uav] = "done"
        self.guarded[uav] = ev.counts.get("guarded", 0)
        if ev.virtual_borders is not None:
            self.virtual_borders[uav] = ev.virtual_borders
        if ev.timing is not None:
            self.timing[uav] = ev.timing
        if ev.safety is not None:
            self.tallies[uav] = safety.Tally.from_dict(ev.safety)
        if ev.rejected is not None:
            self.rejected[uav] = ev.rejected

    def _on_lost(self, proc: Proc, ev: events.VehicleLost) -> None:
        if ev.uav not in self.lost:
            self.lost[ev.uav] = {"uav": ev.uav, "reason": ev.reason, **ev.details}

    def _on_main_heading(self, proc: Proc, ev: events.MainHeading) -> None:
        first, heading_rad, winner = self.epochs.get(ev.epoch, (ev.step, ev.heading_rad, ev.proposer))
        # Two proposals of one epoch: the lower proposer's is the one every UAV ends up in (HeadingEpoch.beats),
        # whichever controller's report is read first.
        if ev.proposer < winner:
            heading_rad, winner = ev.heading_rad, ev.proposer
        self.epochs[ev.epoch] = (min(first, ev.step), heading_rad, winner)

    def _on_plan_law_on(self, proc: Proc, ev: events.PlanLawOn) -> None:
        self.plan_law_on[ev.uav] = ev.step

    def _on_failed(self, proc: Proc, ev: events.Failed) -> None:
        self.failures.append(f"UAV {ev.uav}: {ev.reason}")

    def supervise(self) -> None:
        controllers = [p for p in self.procs if p.name.startswith("controller")]
        sel = selectors.DefaultSelector()
        for p in controllers:
            assert p.popen.stdout is not None
            sel.register(p.popen.stdout, selectors.EVENT_READ, p)
        for relay in self.relays.values():
            for fd in relay.filenos():
                sel.register(fd, selectors.EVENT_READ, relay)
        last_draw = 0.0
        started = self.clock()
        try:
            while not all(p.done for p in controllers):
                # A relay holding delayed datagrams (the wall clock's MAVLink faults) wakes us when one is due.
                waits = [w for r in self.relays.values() if (w := r.wait_s()) is not None]
                for key, _ in sel.select(min([0.2, *waits])):
                    if not isinstance(key.data, Proc):  # a relay's socket
                        key.data.pump()
                        continue
                    proc: Proc = key.data
                    for line in self._lines(proc):
                        self.handle_event(proc, line)
                for relay in self.relays.values():
                    relay.flush()
                for p in controllers:
                    if not p.done and p.popen.poll() is not None:
                        for line in self._lines(p):
                            self.handle_event(p, line)
                        p.done = True
                        with contextlib.suppress(KeyError, ValueError):
                            sel.unregister(p.popen.stdout)  # type: ignore[arg-type]
                        if p.popen.returncode != 0 and p.name not in self.killed:
                            self.failures.append(f"{p.name} exited with {p.popen.returncode}")
                if self.stub is not None and self.stub.popen.poll() is not None:
                    if self.stub.popen.returncode == lifecycle.EXIT_DISK_FULL:
                        self.disk_full = "the autopilot stub could not write its ground truth"
                    else:
                        self.failures.append(f"the autopilot stub exited with {self.stub.popen.returncode}")
                    break
                if self.failures or self.disk_full is not None:
                    break
                if self.interrupts.requested:
                    self.interrupted = True
                    break
                if self.opt.timeout_s is not None and self.clock() - started > self.opt.timeout_s:
                    self.failures.append(f"the flight took longer than {self.opt.timeout_s:g} s")
                    break
                now = self.clock()
                if now - last_draw > (0.2 if self.tty else 5.0):
                    self._update_separation()
                    self.draw()
                    last_draw = now
            if self.stub is not None and not self.opt.lockstep and not (self.failures or self.interrupted):
                # On the wall clock the stub records the last step's state a period after the controllers'
                # last setpoint: let it, before it is stopped (else the flight ends a step short).
                time.sleep(1.5 * self.m.period_s / self.opt.speedup)
        except KeyboardInterrupt:
            self.interrupted = True
        finally:
            sel.close()
        self._update_separation()
        self.draw(final=True)
        if self.live is not None:
            self.live.close()

    def draw(self, final: bool = False) -> None:
        text = self.progress.line(self.m.period_s)
        if self.tty:
            self.progress_out.write("\r" + text + ("\n" if final else ""))
        else:
            self.progress_out.write(text + "\n")
        self.progress_out.flush()

    def _update_separation(self) -> None:
        """Min pair distance / 2 and border clearance so far, from the new rows of the stub's truth."""
        path = self.out / "truth.csv"
        if not path.exists():
            return
        with open(path, encoding="utf-8") as f:
            f.seek(self._truth_pos)
            data = f.read()
        cut = data.rfind("\n")
        if cut < 0:
            return
        self._truth_pos += len(data[: cut + 1].encode("utf-8"))
        start = min(self.law_start.values()) if self.law_start else None
        try:
            new = results.trajectory_rows(data[: cut + 1].splitlines()).tolist()
        except ValueError:
            new = []  # a torn row (a full disk cut a write short): the progress skips it, the result does not
        for row in new:
            self._truth_rows.setdefault(int(row[0]), {})[int(row[2])] = tuple(row[1:7])
        for step in sorted(self._truth_rows):
            rows = self._truth_rows[step]
            if len(rows) < self.m.n:
                continue
            del self._truth_rows[step]
            if start is None or step < start:
                continue
            cols = np.array([rows[i] for i in sorted(rows)])
            self.progress.min_sep = min(
                self.progress.min_sep, metrics.separation_at(cols[:, 2], cols[:, 3], self.m.valley)
            )
            if self.live is not None:
                self.live.log_step(step, float(cols[0, 0]), cols[:, 2], cols[:, 3], cols[:, 4], cols[:, 5])

    def kill_all(self) -> None:
        """SIGKILL every process of the run at once (a second interrupt; safe in a signal handler)."""
        for p in self.procs:
            if p.popen.returncode is None:
                with contextlib.suppress(OSError):
                    os.killpg(p.popen.pid, signal.SIGKILL)

    def stop_all(self) -> None:
        """SIGTERM every process still running, then SIGKILL what does not stop."""
        for p in reversed(self.procs):
            if p.popen.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.popen.pid, signal.SIGTERM)
        deadline = self.clock() + CONTROLLER_GRACE_S
        for p in self.procs:
            remaining = max(0.1, deadline - self.clock())
            try:
                p.popen.wait(remaining)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.popen.pid, signal.SIGKILL)
                p.popen.wait()
            for line in self._lines(p):
                self.handle_event(p, line)
            if p.events is not None:
                with contextlib.suppress(OSError):  # a full disk: what it could not take is lost already
                    p.events.close()
        if self.heartbeat is not None:
            self.heartbeat.close()

    # -- keys -----------------------------------------------------------------------------------

    def make_keys(self) -> None:
        """Nobody in by default: a fresh peer key for every run that was given none, and where the runner starts
        the bundled stub a fresh MAVLink signing key too (a real autopilot keeps the key it stores: its key is
        given, or it flies unsigned). Both in the run directory, mode 0600, for a ground station to join with."""
        from swarm.net import keys

        if self.opt.peer_key is None:
            self.key_files["peer"] = self._new_key(PEER_KEY_NAME)
        if self.signing_key is None and not self.m.vehicles:
            self.key_files["signing"] = path = self._new_key(SIGNING_KEY_NAME)
            self.signing_key = keys.read_signing_key(path)

    def _new_key(self, name: str) -> Path:
        from swarm.net import keys

        path = self.out / name
        path.unlink(missing_ok=True)  # an earlier run's key in this directory: nothing holds it but that run
        return keys.write_new_key(path, os.urandom(32)).resolve()

    def write_join(self) -> None:
        """join.json: what a ground station (or a test) needs to join the run: each vehicle's MAVLink URL (the
        stub's, not a relay's), each controller's peer address, and the run's key files (None: not made here)."""
        info = {
            "mavlink": {str(i): u for i, u in enumerate(self.stub_urls, 1)},
            "peers": {str(i): a for i, a in enumerate(self.peer_addrs, 1)},
            "peer_key_file": self.key_files["peer"].name if "peer" in self.key_files else None,
            "signing_key_file": self.key_files["signing"].name if "signing" in self.key_files else None,
            "signed": self.signing_key is not None,
        }
        results.write_json(self.out / JOIN_NAME, info)

    # -- judging --------------------------------------------------------------------------------

    def plan_info(self, traj: Trajectory, first_step: int) -> dict[str, Any]:
        """plan.json of a planned run, from the controllers' reports (steps counted from the law's start,
        as in the trajectory); the same keys as the in-process engine's."""
        changes = []
        for epoch in sorted(self.epochs):
            if epoch <= 0:
                continue
            step, heading_rad, proposer = self.epochs[epoch]
            k = min(max(step - first_step, 0), traj.steps - 1)
            centre_x, centre_y = float(np.mean(traj.x_m[k])), float(np.mean(traj.y_m[k]))
            changes.append(
                sim.HeadingChange(epoch, k, float(traj.t_s[k]), heading_rad, centre_x, centre_y, proposer).as_dict()
            )
        # The law's start: the command of step k was the first flown by the law (sim.PlanLog's reading).
        on = [k - first_step for k in self.plan_law_on.values()]
        if self.m.plan.law_start is LawStart.AT_ONCE:
            start: int | None = 0
        else:
            start = max(0, min(on)) if on else None
        walls = self.virtual_borders.get(1) or next(iter(self.virtual_borders.values()), [])
        # Their "straight on without end" parts cut to the flight's surroundings, as swarm sim does.
        extent = sim.surroundings_m(traj, self.m)
        walls = [sim.clip_polyline(np.asarray(w, dtype=float), extent).tolist() for w in walls if len(w) >= 2]
        return {
            "main_heading_changes": changes,
            "law_start_step": start,
            "guard_corrections": sum(self.guarded.values()),
            "virtual_borders": walls,
        }

    def flight(self) -> tuple[Trajectory, int] | None:
        """The ground truth from the law's first step, at most the mission's duration: the stub's record,
        or for real vehicles their own telemetry."""
        if self.m.vehicles:
            if not self.law_start_wall:
                return None
            tlogs = [self.out / f"uav-{i}.tlog" for i in range(1, self.m.n + 1)]
            t0 = min(self.law_start_wall.values())
            return trajectory_from_tlogs(self.m, tlogs, t0), min(self.law_start.values())
        path = self.out / "truth.csv"
        if not path.exists() or path.stat().st_size == 0:
            return None
        truth = results.read_trajectory_csv(path)
        start = min(self.law_start.values()) if self.law_start else None
        if start is None or truth.steps == 0:
            return None
        first = int(np.searchsorted(np.round(truth.t_s / self.m.period_s).astype(int), start))
        if first >= truth.steps:  # stopped (a full disk, an interrupt) before the law's first step was recorded
            return None
        last = min(truth.steps, first + self.m.steps + 1)
        sl = slice(first, last)
        keep = np.all(np.isfinite(truth.x_m[sl]), axis=1)
        t = truth.t_s[sl][keep] - truth.t_s[first]
        traj = Trajectory(
            t, truth.x_m[sl][keep], truth.y_m[sl][keep], truth.heading_rad[sl][keep], truth.speed_m_s[sl][keep]
        )
        return traj, start


# What the runner does with each event a controller reports (swarm.node.events); the rest is only logged.
_HANDLERS: dict[type[events.Event], Callable[[Runner, Proc, Any], None]] = {
    events.PhaseChanged: Runner._on_phase,
    events.LawStarted: Runner._on_law_start,
    events.Progress: Runner._on_progress,
    events.Done: Runner._on_done,
    events.VehicleLost: Runner._on_lost,
    events.MainHeading: Runner._on_main_heading,
    events.PlanLawOn: Runner._on_plan_law_on,
    events.Failed: Runner._on_failed,
}


TIMING_FIGURES = ("telemetry_age_s", "latency_s", "peer_age_s")


def rejected_summary(per_uav: dict[int, dict[str, dict[str, int]]]) -> dict[str, Any]:
    """result.json's ``rejected``: the messages the controllers refused, by kind (``peer``: datagrams that did
    not decode, were not signed with the swarm's key, had a stamp outside the window, were old; ``mavlink``:
    frames that failed the signature check) and reason, over the swarm and per UAV."""
    out: dict[str, Any] = {}
    for kind in ("peer", "mavlink"):
        total: dict[str, int] = {}
        for counts in per_uav.values():
            for reason, n in counts.get(kind, {}).items():
                total[reason] = total.get(reason, 0) + n
        out[kind] = dict(sorted(total.items()))
        out[f"{kind}_total"] = sum(total.values())
    out["per_uav"] = {str(k): v for k, v in sorted(per_uav.items())}
    return out


def timing_summary(per_uav: dict[int, dict[str, Any]]) -> dict[str, Any]:
    """result.json's ``timing``: each controller's figures (its "done" event) and, over the swarm, each
    figure's mean (weighted by the steps behind it) and largest; autopilot seconds."""
    out: dict[str, Any] = {}
    for name in TIMING_FIGURES:
        stats = [t.get(name) for t in per_uav.values()]
        good = [
            st
            for st in stats
            if isinstance(st, dict)
            and isinstance(st.get("count"), int)
            and st["count"] > 0
            and isinstance(st.get("mean"), int | float)
            and isinstance(st.get("max"), int | float)
        ]
        count = sum(int(st["count"]) for st in good)
        out[name] = {
            "mean": round(sum(float(st["mean"]) * int(st["count"]) for st in good) / count, 6) if count else None,
            "max": max((float(st["max"]) for st in good), default=None),
        }
    out["per_uav"] = {str(k): v for k, v in sorted(per_uav.items())}
    return out


def _sample_at(ts: list[float], values: list[float], times: npt.NDArray[np.float64]) -> tuple[Any, Any]:
    """The newest value at or before each time: (which times have one, those values)."""
    if not ts:
        return np.zeros(times.size, dtype=bool), np.zeros(0)
    idx = np.searchsorted(np.array(ts), times, side="right") - 1
    ok = idx >= 0
    return ok, np.array(values)[idx[ok]]


def trajectory_from_tlogs(mission: Mission, tlogs: list[Path], t0_wall_s: float) -> Trajectory:
    """Each vehicle's own telemetry (GLOBAL_POSITION_INT, ATTITUDE, LOCAL_POSITION_NED in its .tlog),
    sampled every period from ``t0_wall_s``: the newest report at or before each step time."""
    from swarm.core import frames
    from swarm.mavlink import link

    steps = mission.steps + 1
    times = t0_wall_s + np.arange(steps, dtype=np.float64) * mission.period_s
    shape = (steps, mission.n)
    x, y, heading, speed = (np.full(shape, np.nan) for _ in range(4))
    for i, path in enumerate(tlogs):
        if not path.exists():
            continue
        log = link.connection(str(path))
        pos: list[tuple[float, float, float]] = []
        yaw: list[tuple[float, float]] = []
        vel: list[tuple[float, float]] = []
        while True:
            msg = log.recv_match(type=["GLOBAL_POSITION_INT", "ATTITUDE", "LOCAL_POSITION_NED"], blocking=False)
            if msg is None:
                break
            ts = float(getattr(msg, "_timestamp", math.nan))
            kind = msg.get_type()
            if kind == "GLOBAL_POSITION_INT":
                pos.append((ts, msg.lat * 1e-7, msg.lon * 1e-7))
            elif kind == "ATTITUDE":
                yaw.append((ts, float(msg.yaw)))
            else:
                vel.append((ts, math.hypot(msg.vx, msg.vy)))
        log.close()
        ok, lat = _sample_at([p[0] for p in pos], [p[1] for p in pos], times)
        _, lon = _sample_at([p[0] for p in pos], [p[2] for p in pos], times)
        n_m, e_m = frames.geodetic_to_ned(mission.site, lat, lon)
        x[ok, i], y[ok, i] = frames.ned_to_valley(mission.site, n_m, e_m)
        ok, yaw_rad = _sample_at([v[0] for v in yaw], [v[1] for v in yaw], times)
        heading[ok, i] = frames.yaw_to_heading(mission.site, yaw_rad)
        ok, v_m_s = _sample_at([v[0] for v in vel], [v[1] for v in vel], times)
        speed[ok, i] = v_m_s
    keep = np.all(np.isfinite(x) & np.isfinite(y), axis=1)
    return Trajectory((times - t0_wall_s)[keep], x[keep], y[keep], heading[keep], speed[keep])


def run(
    mission: Mission, mission_path: Path, out: Path, options: RunOptions, progress_out: TextIO = sys.stdout
) -> tuple[dict[str, Any], int]:
    """Fly a mission end to end; return its result and the exit code (0 ok, 1 fell short or failed).

    result.json says ``running`` (with who runs it: swarm.io.lifecycle.this_process) from the start and,
    whichever way this returns or raises, something else at the end: ``interrupted`` (SIGINT, SIGTERM),
    ``disk_full``, ``failed: ...``, ``completed``."""
    out.mkdir(parents=True, exist_ok=True)
    res: dict[str, Any] = {
        "engine": "mavlink",
        "mission": mission.name,
        "mission_file": str(mission_path),
        "ended": "running",
        "uavs": mission.n,
        "runner": lifecycle.this_process(),
    }
    try:
        results.write_json(out / "result.json", res)
    except OSError as exc:
        if not lifecycle.is_disk_full(exc):
            raise
        return res | {"ended": "disk_full", "disk_full": f"writing result.json: {exc.strerror}"}, 1
    reserve = lifecycle.SpaceReserve(out / RESERVE_NAME)
    runner = Runner(mission, mission_path, out, options, progress_out)

    def exit_now() -> None:  # a third interrupt: the children are killed; say so and go
        reserve.release()
        _write_result(out, res | {"ended": "interrupted"}, reserve)
        os._exit(130)

    runner.interrupts.exit = exit_now
    try:
        with runner.interrupts.installed():
            return _fly(mission, out, options, runner, res, reserve)
    except BaseException as exc:
        runner.kill_all()
        if lifecycle.is_disk_full(exc):
            res.update({"ended": "disk_full", "disk_full": str(exc)})
            _write_result(out, res, reserve)
            return res, 1
        res["ended"] = "interrupted" if isinstance(exc, KeyboardInterrupt) else f"failed: {type(exc).__name__}: {exc}"
        _write_result(out, res, reserve)
        raise
    finally:
        reserve.release()


RESERVE_NAME = ".space-reserve"  # swarm.io.lifecycle.SpaceReserve: room for the last result.json on a full disk
NOT_WRITTEN_ON_A_FULL_DISK = ("trajectory.csv", "plan.json", "figure.png", "flight.rrd")


def _write_result(out: Path, res: dict[str, Any], reserve: lifecycle.SpaceReserve) -> None:
    """result.json, also on a full disk: into the reserve's room, else the few keys that say how the run
    ended, else those over the old file in place (its blocks are ours already)."""
    path = out / "result.json"
    if res.get("ended") == "disk_full":
        reserve.release()
    try:
        results.write_json(path, res)
        return
    except OSError as exc:
        if not lifecycle.is_disk_full(exc):
            raise
    reserve.release()
    keys = ("engine", "mission", "mission_file", "ended", "uavs", "runner", "disk_full", "wall_time_s")
    small = {k: res[k] for k in keys if k in res}
    if small.get("ended") not in ("interrupted",):
        small["ended"] = "disk_full"
    try:
        results.write_json(path, small)
    except OSError as exc:
        if not lifecycle.is_disk_full(exc):
            raise
        text = json.dumps(small, indent=None) + "\n"
        with open(path, "r+", encoding="utf-8") as f:
            f.write(text)
            f.truncate()


def _disk_nearly_full(out: Path) -> bool:
    try:
        return shutil.disk_usage(out).free < 16 * 1024
    except OSError:
        return False


def _fly(
    mission: Mission,
    out: Path,
    options: RunOptions,
    runner: Runner,
    res: dict[str, Any],
    reserve: lifecycle.SpaceReserve,
) -> tuple[dict[str, Any], int]:
    start = time.perf_counter()
    try:
        runner.make_keys()
        urls = list(mission.vehicles) if mission.vehicles else runner.start_stub()
        runner.start_controllers(urls)
        runner.write_join()
        # Who the run's processes are, while it runs (for whoever must find them after a crash of ours).
        res["processes"] = {p.name: p.popen.pid for p in runner.procs}
        results.write_json(out / "result.json", res)
        runner.supervise()
    except KeyboardInterrupt:
        runner.interrupted = True
    except RuntimeError as exc:
        runner.failures.append(str(exc))
    except OSError as exc:
        if not lifecycle.is_disk_full(exc):
            raise
        runner.disk_full = str(exc)
    finally:
        runner.stop_all()
    wall = time.perf_counter() - start
    if runner.failures and runner.disk_full is None and _disk_nearly_full(out):
        # A process that died on a full disk died of it (a write to its log, its tlog).
        runner.disk_full = "the disk is full; " + "; ".join(runner.failures)
    if runner.disk_full is not None:
        ended = "disk_full"
        res["disk_full"] = runner.disk_full
    elif runner.interrupted or runner.interrupts.requested:
        ended = "interrupted"
    elif runner.failures:
        ended = "failed: " + "; ".join(runner.failures)
    elif runner.lost:
        ended = "vehicle_lost"  # the others flew on; the flight is not what was asked (exit 1)
    else:
        ended = "completed"
    res.update({"ended": ended, "wall_time_s": wall, "lockstep": options.lockstep and not mission.vehicles})
    for uav, relay in sorted(runner.relays.items()):
        runner.events.append({"event": "relay", "uav": uav, "counts": relay.summary()})
        relay.close()
    if runner.events:
        res["injected"] = runner.events
    got = runner.flight()
    if got is not None and got[0].steps >= 2:
        traj, first_step = got
        plan_info = runner.plan_info(traj, first_step) if not mission.plan.plain else {}
        plan_start = plan_info.get("law_start_step") if mission.plan.law_start is not LawStart.AT_ONCE else None
        # Coverage ends where the UAVs still under control got to, not where a lost one stopped.
        controlled = [i - 1 for i in range(1, mission.n + 1) if i not in runner.lost]
        res |= metrics.evaluate(traj, mission.task, law_start_step=plan_start, window_uavs=controlled)
        res["engine"] = "mavlink"
        # The autopilots' step (time_boot_ms / T) at which the controllers began to fly: the trajectory's
        # step 0. (``law_start_step``, as in swarm sim, is a late plan law start in trajectory steps.)
        res["first_autopilot_step"] = first_step
        if plan_info:
            res["main_heading_changes"] = len(plan_info["main_heading_changes"])
            res["guard_corrections"] = plan_info["guard_corrections"]
        if traj.steps - 1 < mission.steps and ended == "completed":
            ended = res["ended"] = f"short: {traj.steps - 1} of {mission.steps} steps in the ground truth"
        if ended == "disk_full":
            # The disk has no room: result.json (into the reserve's) and the stub's truth.csv, which
            # holds the whole flight, are what is kept.
            res["not_written"] = list(NOT_WRITTEN_ON_A_FULL_DISK)
        else:
            if plan_info:
                results.write_json(out / "plan.json", plan_info)
            results.write_atomic(out / "trajectory.csv", results.trajectory_csv(traj))
            if options.figure:
                from swarm.run import figure

                figure.draw_run(traj, mission, res, plan_info, out / "figure.png")
            if options.recording:
                from swarm.run import record

                record.record_trajectory(mission, traj, out / "flight.rrd", first_step=first_step, plan_info=plan_info)
    res["lost_vehicles"] = [runner.lost[u] for u in sorted(runner.lost)]
    res["rejected"] = rejected_summary(runner.rejected)
    res["timing"] = timing_summary(runner.timing)
    res["safety"] = safety.summary(runner.tallies, mission.safety.filter)
    _write_result(out, res, reserve)
    ok = ended == "completed" and res.get("collisions", 1) == 0 and res.get("coverage", 0.0) >= options.min_coverage
    return res, 0 if ok else 1

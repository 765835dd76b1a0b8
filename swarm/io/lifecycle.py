"""Process lifecycle: a child of `swarm run` dies with it, and a run's result.json tells a dead runner from
a live one.

Three mechanisms, so that no stub or controller outlives the runner however it dies:

- **parent-death signal** (Linux): a child asks the kernel for SIGTERM when its parent dies
  (:func:`die_with_parent`); its SIGTERM handler then stops it in order.
- **watchdog** (:class:`Watchdog`): the runner keeps a pipe to each child's stdin and writes a byte to it
  every :data:`HEARTBEAT_S` (:class:`Heartbeat`); a child started with ``--watchdog S`` stops when that
  pipe reaches end of file (the runner is gone, whatever killed it) or stays silent for S seconds (the
  runner hangs). A child started by hand has no ``--watchdog`` and never stops on its own.
- **interrupts** (:class:`Interrupts`): the runner's first SIGINT or SIGTERM asks for an orderly stop,
  the second kills the children at once, the third exits at once.

result.json of a running run names its runner (:func:`this_process`: host, pid, start time); a reader
that finds it ``running`` with that runner gone calls the run ``killed`` (:func:`reconcile`).
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import json
import os
import select
import signal
import socket
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

from swarm.io import readfile

HEARTBEAT_S = 1.0  # how often the runner writes to each child's stdin
WATCHDOG_S = 5.0  # the silence after which a child of the runner stops
RUNNER_PID_ENV = "SWARM_RUNNER_PID"  # the runner's pid, so a child can tell it died before prctl
EXIT_DISK_FULL = 4  # the stub's exit status when the disk filled under its ground truth
_PR_SET_PDEATHSIG = 1
DISK_FULL_ERRNOS = (errno.ENOSPC, errno.EDQUOT)


def is_disk_full(exc: BaseException) -> bool:
    return isinstance(exc, OSError) and exc.errno in DISK_FULL_ERRNOS


# -- in a child ---------------------------------------------------------------------------------


def die_with_parent(expected_parent_pid: int | None = None) -> bool:
    """Ask for SIGTERM when our parent dies (Linux; elsewhere a no-op, False). If the parent died
    before we asked (we were reparented already), SIGTERM ourselves now."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0) != 0:
            return False
    except (OSError, AttributeError):
        return False
    if expected_parent_pid is None:
        env = os.environ.get(RUNNER_PID_ENV, "")
        expected_parent_pid = int(env) if env.isdigit() else None
    if expected_parent_pid is not None and os.getppid() != expected_parent_pid:
        os.kill(os.getpid(), signal.SIGTERM)
    return True


class Silence:
    """How long since the runner last spoke (pure: the caller gives the clock)."""

    def __init__(self, timeout_s: float, now_s: float) -> None:
        self.timeout_s = timeout_s
        self.last_s = now_s

    def heard(self, now_s: float) -> None:
        self.last_s = now_s

    def expired(self, now_s: float) -> bool:
        return now_s - self.last_s > self.timeout_s


class Watchdog:
    """A thread that reads the runner's heartbeat on ``fd`` (stdin) and calls ``on_trip(reason)`` once,
    at end of file or after ``timeout_s`` of silence. ``on_trip`` runs on that thread: it must only ask
    the main loop to stop (set a flag, Stub.request_stop)."""

    def __init__(
        self,
        timeout_s: float,
        on_trip: Callable[[str], None],
        fd: int = 0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.timeout_s = timeout_s
        self.on_trip = on_trip
        self.fd = fd
        self.clock = clock
        self.reason: str | None = None
        self._thread = threading.Thread(target=self._run, name="watchdog", daemon=True)

    def start(self) -> Watchdog:
        self._thread.start()
        return self

    @property
    def tripped(self) -> bool:
        return self.reason is not None

    def _run(self) -> None:
        silence = Silence(self.timeout_s, self.clock())
        while True:
            try:
                ready, _, _ = select.select([self.fd], [], [], min(0.5, self.timeout_s))
                data = os.read(self.fd, 4096) if ready else None
            except OSError as exc:
                self._trip(f"watchdog: the runner's pipe failed ({exc})")
                return
            now = self.clock()
            if data == b"":
                self._trip("watchdog: the runner is gone (its pipe closed)")
                return
            if data:
                silence.heard(now)
            elif silence.expired(now):
                self._trip(f"watchdog: no word from the runner in {self.timeout_s:g} s")
                return

    def _trip(self, reason: str) -> None:
        self.reason = reason
        self.on_trip(reason)


def start_watchdog(timeout_s: float | None, on_trip: Callable[[str], None]) -> Watchdog | None:
    """What a child does with its ``--watchdog S``: nothing without it; else the parent-death signal
    and the watchdog on stdin."""
    if timeout_s is None:
        return None
    die_with_parent()
    return Watchdog(timeout_s, on_trip).start()


# -- in the runner ------------------------------------------------------------------------------


class Heartbeat:
    """A thread of the runner that writes a byte to each child's stdin every ``period_s``. A thread, not
    the supervision loop, so that the runner's slow moments (the stub's start, stopping, judging) are
    not silences; when the runner dies the pipes close and the children see end of file at once."""

    def __init__(self, period_s: float = HEARTBEAT_S) -> None:
        self.period_s = period_s
        self._pipes: list[IO[bytes]] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="heartbeat", daemon=True)
        self._thread.start()

    def add(self, pipe: IO[bytes]) -> None:
        os.set_blocking(pipe.fileno(), False)  # a child that does not read must not block us
        with self._lock:
            self._pipes.append(pipe)

    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            with self._lock:
                pipes = list(self._pipes)
            for pipe in pipes:
                with contextlib.suppress(OSError, ValueError):
                    pipe.write(b".")
                    pipe.flush()

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
        with self._lock:
            for pipe in self._pipes:
                with contextlib.suppress(OSError, ValueError):
                    pipe.close()
            self._pipes.clear()


class Interrupts:
    """The runner's SIGINT and SIGTERM: the first sets :attr:`requested` (the loops stop in order), the
    second calls ``kill`` (children killed at once), the third calls ``exit`` (which must not return)."""

    def __init__(self) -> None:
        self.count = 0
        self.kill: Callable[[], None] = lambda: None
        self.exit: Callable[[], None] = lambda: os._exit(130)
        self._previous: dict[int, Any] = {}

    @property
    def requested(self) -> bool:
        return self.count > 0

    def handle(self, signum: int, frame: object) -> None:
        self.count += 1
        if self.count == 2:
            # os.write, not print: the main thread may be inside a print to stderr right now.
            with contextlib.suppress(OSError):
                os.write(2, b"\nsecond interrupt: killing the run's processes (a third exits at once)\n")
            self.kill()
        elif self.count >= 3:
            self.kill()
            self.exit()

    @contextlib.contextmanager
    def installed(self) -> Iterator[Interrupts]:
        """Handle SIGINT and SIGTERM while inside (only the main thread can; elsewhere: not handled)."""
        if threading.current_thread() is not threading.main_thread():
            yield self
            return
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._previous[sig] = signal.signal(sig, self.handle)
        try:
            yield self
        finally:
            for signum, prev in self._previous.items():
                signal.signal(signum, prev)
            self._previous.clear()


def _raise_interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


@contextlib.contextmanager
def sigterm_as_sigint() -> Iterator[None]:
    """SIGTERM raises KeyboardInterrupt while inside, as Ctrl-C does (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


@contextlib.contextmanager
def signals_held() -> Iterator[None]:
    """SIGINT and SIGTERM wait while inside (a few files being written must all be written); one that
    came meanwhile is delivered on the way out."""
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


class SpaceReserve:
    """A file of ``size`` bytes held in the run directory, given back when the disk fills so that the
    final result.json still fits."""

    def __init__(self, path: Path, size: int = 64 * 1024) -> None:
        self.path = path
        try:
            with open(path, "wb") as f:
                f.write(b"\0" * size)  # written, not sparse: the blocks are really ours
        except OSError:
            path.unlink(missing_ok=True)

    def release(self) -> None:
        self.path.unlink(missing_ok=True)


# -- who runs a run -----------------------------------------------------------------------------


def _stat_fields(pid: int) -> list[str] | None:
    """/proc/PID/stat from field 3 (state) on, or None if there is no such process."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text(encoding="ascii", errors="replace")
    except OSError:
        return None
    return text[text.rfind(")") + 2 :].split()  # the command name may hold spaces and parentheses


def _boot_id() -> str | None:
    try:
        return Path("/proc/sys/kernel/random/boot_id").read_text(encoding="ascii").strip()
    except OSError:
        return None


def this_process() -> dict[str, Any]:
    """result.json's ``runner``: enough to tell later whether this very process still runs."""
    fields = _stat_fields(os.getpid())
    return {
        "host": socket.gethostname(),
        "pid": os.getpid(),
        "start_ticks": int(fields[19]) if fields else None,  # field 22, starttime, clock ticks since boot
        "boot_id": _boot_id(),
        "started_unix_s": round(time.time(), 3),
    }


def runner_alive(info: dict[str, Any]) -> bool | None:
    """Whether the process ``info`` (:func:`this_process`) still runs: None if it ran on another host."""
    if info.get("host") != socket.gethostname():
        return None
    boot = info.get("boot_id")
    if boot is not None and _boot_id() is not None and boot != _boot_id():
        return False
    pid = info.get("pid")
    if not isinstance(pid, int) or pid <= 0:
        return None
    fields = _stat_fields(pid)
    if fields is None:
        if not Path("/proc").is_dir():  # no procfs: ask the kernel whether the pid exists
            try:
                os.kill(pid, 0)
            except ProcessLookupError:
                return False
            except PermissionError:
                return True
            return True
        return False
    if fields[0] in ("Z", "X"):  # dead, waiting for its parent to reap it
        return False
    start = info.get("start_ticks")
    return not (isinstance(start, int) and int(fields[19]) != start)  # a new process with the old pid


def reconcile(run_dir: Path) -> str | None:
    """If ``run_dir``'s result.json says ``running``: a line saying what has become of the run; and if
    its runner is gone, result.json now says ``killed``. None when the run ended by itself."""
    path = run_dir / "result.json"
    try:
        # Bounded (swarm.io.readfile): a result.json that is a device or a FIFO must not be read without end.
        res = json.loads(readfile.read_text(path, 256 * 1024 * 1024))
    except (OSError, ValueError):
        return None
    if not isinstance(res, dict) or res.get("ended") != "running":
        return None
    info = res.get("runner")
    if not isinstance(info, dict):
        return f"{run_dir}: result.json says running, and names no runner to check"
    alive = runner_alive(info)
    where = f"pid {info.get('pid')} on {info.get('host')}"
    if alive is None:
        return f"{run_dir}: running on {info.get('host')} (pid {info.get('pid')}); cannot tell from here"
    if alive:
        return f"{run_dir}: still running ({where})"
    res["ended"] = "killed"
    from swarm.io import results  # here: results imports metrics, which this module's users may not need

    with contextlib.suppress(OSError):
        results.write_json(path, res)
    return f"{run_dir}: killed: its runner ({where}) died without ending the run"

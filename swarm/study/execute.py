"""`swarm sweep`: every run of a study, on a local process pool, into one output directory.

The directory: ``study.json`` (what the study expands to: its cells, seeds, jitter and a digest of the mission,
which ``--resume`` compares), ``study.yaml`` and ``mission.yaml`` (copies), ``runs/cell-NNNN/seed-S/`` (each run's
mission.yaml and result.json, the result written last and atomically: a run is done when its result.json
is), then the tables and the plots, written from the result files once the runs are done.
"""

from __future__ import annotations

import concurrent.futures as cf
import hashlib
import json
import multiprocessing
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

import yaml

from swarm.io import lifecycle, readfile, results
from swarm.io.rundir import RunDirError
from swarm.run import sim
from swarm.study import expand, table
from swarm.study.loader import Engine, RunOptions, Study, listed_uavs, run_options

PLAN_FILE = "study.json"
RUNS_DIR = "runs"
RESULT_BYTES = 64 * 1024 * 1024
PROGRESS_EVERY_S = 5.0  # a progress line this often when the output is not a terminal


@dataclass(frozen=True)
class Job:
    """What a worker needs for one run (plain values: it crosses to another process)."""

    run_id: str
    data: dict[str, Any]  # the mission tree the run flies
    mission_file: str  # the base mission's path: a `secrets:` in it is relative to it
    out: str  # the run's directory


def plan(study: Study) -> dict[str, Any]:
    """What the study expands to, as ``study.json`` holds it: the same study, the same plan."""
    return {
        "type": "valley-sweep-study-plan",
        "name": study.name,
        "engine": study.engine.value,
        "mission_sha256": hashlib.sha256(study.mission_text.encode()).hexdigest(),
        "seeds": list(study.seeds),
        "jitter_m": study.jitter_m,
        "jitter_rad": study.jitter_rad,
        "varied": list(study.design.varied),
        "figures": list(study.figures),
        "cells": [
            {"id": c.id, "values": dict(c.values), "overrides": [[k, v] for k, v in c.overrides]} for c in study.cells
        ],
    }


def _same(a: Any, b: Any) -> bool:
    return json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


def prepare(study: Study, out: Path, resume: bool) -> None:
    """The output directory, new or empty, or (``--resume``) one this same study wrote."""
    mine = plan(study)
    plan_file = out / PLAN_FILE
    if out.exists() and not out.is_dir():
        raise RunDirError(f"--out {out}: not a directory")
    if out.is_dir() and any(out.iterdir()):
        if not resume:
            raise RunDirError(f"--out {out}: not empty (--resume goes on with the study it holds)")
        try:
            theirs = json.loads(readfile.read_text(plan_file, RESULT_BYTES))
        except (OSError, ValueError, readfile.ReadError):
            raise RunDirError(f"--out {out}: no readable {PLAN_FILE}: not a study's directory") from None
        if not _same(theirs, mine):
            differs = sorted(k for k in set(mine) | set(theirs) if not _same(mine.get(k), theirs.get(k)))
            raise RunDirError(f"--out {out}: holds another study (differs in {', '.join(differs)}); use a new --out")
        return
    out.mkdir(parents=True, exist_ok=True)
    results.write_atomic(out / "study.yaml", readfile.read_text(study.path, 8 * 1024 * 1024))
    results.write_atomic(out / "mission.yaml", study.mission_text)
    results.write_json(plan_file, mine)


def done_result(run_dir: Path) -> dict[str, Any] | None:
    """A run's result.json if it is there and whole (it is written atomically, so whole if there)."""
    try:
        data = json.loads(readfile.read_text(run_dir / "result.json", RESULT_BYTES))
    except (OSError, ValueError, readfile.ReadError):
        return None
    return data if isinstance(data, dict) else None


def _copy_data(data: Mapping[str, Any], mission_file: str) -> dict[str, Any]:
    """The run's mission as it is written beside its result: a `secrets:` path made absolute, so the copy names
    the same file from where it is."""
    out = dict(data)
    if isinstance(out.get("secrets"), str):
        out["secrets"] = str((Path(mission_file).parent / out["secrets"]).resolve())
    return out


def fly_sim(job: Job) -> tuple[str, str]:
    """One run in the in-process engine, as `swarm sim` flies it (swarm.run.sim.outcome): its mission.yaml, then
    its result.json. A run that fails is written as ``ended: failed: ...``, so that --resume does not fly it
    again and again. Returns (run id, how it ended)."""
    from swarm.mission import loader

    out = Path(job.out)
    text = yaml.safe_dump(_copy_data(job.data, job.mission_file), sort_keys=False)
    results.write_atomic(out / "mission.yaml", text)
    try:
        m = loader.from_dict(job.data, job.mission_file)
        flight = sim.run(m)
        if flight.ended.startswith("interrupted"):  # Ctrl-C in a sweep on one process: not a result
            raise KeyboardInterrupt
        res, _ = sim.outcome(flight, m, str(out / "mission.yaml"))
    except Exception as exc:  # a run that cannot fly is a row of the table, not the end of the study
        res = {"engine": "sim", "ended": f"failed: {type(exc).__name__}: {exc}"}
    results.write_json(out / "result.json", res)
    return job.run_id, str(res["ended"])


BUSY_LOOP = "import sys, time\nend = time.monotonic() + float(sys.argv[1])\nwhile time.monotonic() < end:\n    pass\n"


@contextmanager
def busy_cores(count: int, limit_s: float) -> Iterator[None]:
    """``count`` processes spinning a core each while the block runs (``run.busy_cores``: a companion computer
    busy with other work); each ends itself after ``limit_s`` should this process die first, and is killed when
    the block ends, however it ends."""
    procs: list[subprocess.Popen[bytes]] = []
    try:
        for _ in range(count):
            procs.append(subprocess.Popen([sys.executable, "-c", BUSY_LOOP, f"{limit_s:.0f}"]))
        yield
    finally:
        for p in procs:
            p.kill()
        for p in procs:
            p.wait(timeout=10)


def run_timeout_s(duration_s: float, opts: RunOptions) -> float:
    """A bound on one `swarm run` flight's wall time, unless the study gives one: the flight at its speed-up
    three times over plus the bring-up; lockstep runs as fast as the machine, and a loaded one is slow."""
    if opts.timeout_s is not None:
        return opts.timeout_s
    if opts.speedup is None:
        return 600.0 + 2.0 * duration_s
    return 120.0 + 3.0 * duration_s / opts.speedup


def fly_run(job: Job, opts: RunOptions) -> tuple[str, str]:
    """One run as `swarm run` flies it (swarm.run.runner: the stub and a controller per UAV over MAVLink), into
    the run's ``flight/``; its result.json is copied up once the flight is over, so that a flight cut short
    (the sweep killed) is flown again by --resume. An interrupted flight is not a result: KeyboardInterrupt."""
    from swarm.mission import loader
    from swarm.net import keys
    from swarm.run import runner

    out = Path(job.out)
    mission_file = out / "mission.yaml"
    results.write_atomic(mission_file, yaml.safe_dump(_copy_data(job.data, job.mission_file), sort_keys=False))
    flight = out / "flight"
    if flight.exists():
        shutil.rmtree(flight)  # a flight the last sweep did not finish
    try:
        m = loader.load(mission_file)
        given = keys.resolve(None, None, m.secrets_file)
        options = runner.RunOptions(
            lockstep=opts.speedup is None,
            speedup=opts.speedup or 1.0,
            figure=False,
            recording=False,
            timeout_s=run_timeout_s(m.duration_s, opts),
            kill=opts.kill_controller,
            link_cut=opts.cut_link,
            mavlink_faults=m.mavlink_faults,
            mavlink_fault_uavs=m.mavlink_fault_uavs,
            fault_seed=m.fault_seed,
            signing_key=given.signing_key,
            peer_key=given.peer_key,
        )
        with busy_cores(opts.busy_cores, options.timeout_s or 600.0), open(os.devnull, "w") as quiet:
            res, _ = runner.run(m, mission_file, flight, options, progress_out=quiet)
    except KeyboardInterrupt:
        raise
    except Exception as exc:  # a run that cannot fly is a row of the table, not the end of the study
        res = {"engine": "mavlink", "ended": f"failed: {type(exc).__name__}: {exc}"}
    if str(res.get("ended")).startswith("interrupted"):
        raise KeyboardInterrupt
    results.write_json(out / "result.json", res)
    return job.run_id, str(res["ended"])


def _worker_start(sweep_pid: int) -> None:
    # Ctrl-C reaches the whole process group: the sweep stops the pool, and a worker finishes the run it flies
    # (an interrupted run written as a result would count as done). SIGTERM (the sweep killed) ends it at once,
    # whatever handler it inherited; a run it leaves has no result.json, so --resume flies it again.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    lifecycle.die_with_parent(sweep_pid)


@dataclass
class Progress:
    """Cells done, runs per second, time left: one line, redrawn."""

    runs: int
    cells: int
    per_cell: int
    already: int
    start_s: float
    done: int = 0
    cell_done: int = 0

    def line(self, now_s: float) -> str:
        total = self.already + self.done
        frac = total / self.runs if self.runs else 1.0
        bar = "#" * int(30 * frac) + "-" * (30 - int(30 * frac))
        rate = self.done / (now_s - self.start_s) if now_s > self.start_s and self.done else 0.0
        left = (self.runs - total) / rate if rate > 0 else float("nan")
        left_text = "-" if left != left else f"{int(left) // 60}:{int(left) % 60:02d}"
        cells = f"{self.cell_done}/{self.cells} cells"
        return f"[{bar}] {total}/{self.runs} runs  {cells}  {rate:.2f} runs/s  left {left_text}"


def jobs(study: Study, out: Path) -> Iterator[tuple[expand.RunSpec, Job]]:
    """Every run still to fly (no whole result.json yet), in the study's order."""
    listed = listed_uavs(str(study.mission_path))
    for run in study.runs:
        run_dir = out / RUNS_DIR / run.id
        if done_result(run_dir) is not None:
            continue
        data = expand.mission_data(study.base, run, study.jitter_m, study.jitter_rad, listed)
        yield run, Job(run.id, data, str(study.mission_path), str(run_dir))


@dataclass(frozen=True)
class Outcome:
    flown: int  # runs flown now
    already: int  # runs found done (--resume)
    total: int
    interrupted: bool
    rows: list[table.Row]


def sweep(
    study: Study,
    out: Path,
    *,
    workers: int,
    resume: bool = False,
    cluster: str | None = None,
    progress_out: TextIO = sys.stdout,
    clock: Callable[[], float] = time.monotonic,
) -> Outcome:
    """Fly every run of the study still missing in ``out`` on ``workers`` processes (or on the Dask cluster whose
    scheduler is at ``cluster``), then write the tables and the plots from every run's result.json."""
    if cluster is not None and study.engine is not Engine.SIM:
        raise ClusterError("--cluster: engine: run flies on this machine, one flight at a time (the wall clock)")
    client = _connect(cluster) if cluster is not None else None
    prepare(study, out, resume)
    todo = list(jobs(study, out))
    total = len(study.runs)
    per_cell = len(study.seeds)
    progress = Progress(total, len(study.cells), per_cell, total - len(todo), clock())
    left_in_cell = {c.id: per_cell for c in study.cells}
    missing = {r.id for r, _ in todo}
    for run in study.runs:
        if run.id not in missing:
            left_in_cell[run.cell.id] -= 1
    progress.cell_done = sum(v == 0 for v in left_in_cell.values())
    tty = progress_out.isatty()
    shown = [clock() - PROGRESS_EVERY_S]
    last = [""]

    def show(final: bool = False) -> None:
        now = clock()
        if not (tty or final or now - shown[0] >= PROGRESS_EVERY_S):
            return
        text = progress.line(now)
        if final and not tty and text == last[0]:
            return
        shown[0], last[0] = now, text
        progress_out.write(("\r" + text + ("\n" if final else "")) if tty else text + "\n")
        progress_out.flush()

    def finished(run_id: str) -> None:
        cell = run_id.split("/")[0]
        left_in_cell[cell] -= 1
        progress.done += 1
        progress.cell_done += left_in_cell[cell] == 0
        show()

    interrupted = False
    try:
        if study.engine is Engine.RUN:
            # One flight at a time: each is n + 1 processes already, and flights on the wall clock beside each
            # other would distort each other's timing.
            for run, job in todo:
                opts = run_options(study.path, run.cell.id, run.cell.run_overrides)
                finished(fly_run(job, opts)[0])
        elif client is not None:
            _on_cluster(client, todo, finished)
        elif workers <= 1 or len(todo) <= 1:
            for _, job in todo:
                finished(fly_sim(job)[0])
        else:
            _pool(todo, workers, finished)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        if client is not None:
            client.close()
    show(final=True)
    rows = collect(study, out)
    table.write_tables(out, rows, study.design.varied, study.figures)
    if rows and not interrupted:
        from swarm.study import plots

        plots.draw_all(out / "plots", rows, study.design.varied, study.figures)
    return Outcome(len(todo) if not interrupted else progress.done, total - len(todo), total, interrupted, rows)


def _pool(todo: Sequence[tuple[expand.RunSpec, Job]], workers: int, finished: Callable[[str], None]) -> None:
    # fork: the workers are this process's own children, so each dies with it (a forkserver outlives a sweep
    # killed with SIGKILL, and its workers with it), and they start with the engine imported. The pool forks them
    # all at its first submit, before it starts a thread of its own; this process has no other threads.
    ctx = multiprocessing.get_context("fork")
    pool = cf.ProcessPoolExecutor(
        max_workers=workers, mp_context=ctx, initializer=_worker_start, initargs=(os.getpid(),)
    )
    try:
        pending = {pool.submit(fly_sim, job) for _, job in todo}
        for fut in cf.as_completed(pending):
            finished(fut.result()[0])
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


class ClusterError(ValueError):
    """A cluster that cannot be used: not installed, not reachable, or not for this study."""


def _connect(address: str) -> Any:
    """A Dask client of the scheduler at ``address`` (tcp://HOST:PORT), with at least one worker."""
    try:
        from distributed import Client
    except ImportError:
        raise ClusterError("--cluster needs Dask distributed: pip install 'valley-swarm[cluster]'") from None
    try:
        client = Client(address, timeout="20s")  # type: ignore[no-untyped-call]  # distributed's, untyped
        client.wait_for_workers(1, timeout=60)
    except (OSError, TimeoutError) as exc:
        raise ClusterError(f"--cluster {address}: no scheduler with a worker there ({exc})") from None
    return client


def _on_cluster(client: Any, todo: Sequence[tuple[expand.RunSpec, Job]], finished: Callable[[str], None]) -> None:
    """Each run a task of the cluster, flown by ``fly_sim`` as on the pool: the workers write each run's files into
    the study's directory themselves, so it must be one path on every worker's machine (a shared file system). A
    task is pure=False: a run flown again after a resume is flown, not taken from a cache."""
    from distributed import as_completed

    futures = [client.submit(fly_sim, job, key=f"valley-sweep-{job.out}", pure=False) for _, job in todo]
    try:
        for fut in as_completed(futures):  # type: ignore[no-untyped-call]
            finished(fut.result()[0])
    finally:
        client.cancel(futures)


def collect(study: Study, out: Path) -> list[table.Row]:
    """The table's rows, from the result.json of every run that is done, in the study's order."""
    rows = []
    for run in study.runs:
        res = done_result(out / RUNS_DIR / run.id)
        if res is not None:
            rows.append(table.run_row(run, res))
    return rows


def default_workers() -> int:
    """Every core this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)

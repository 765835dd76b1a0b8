"""Runs per second of `swarm sweep` on the regular mission in the in-process engine, metrics included.

    python tools/bench_sweep.py [--runs 1000] [--workers 1,2] [--cluster ADDRESS] [--keep DIR]

A study of ``--runs`` seeds of the regular mission with a 0.5 m start jitter (so that no two runs are alike) is
swept once per worker count into a fresh directory, as `swarm sweep` does it (the pool, each run's mission.yaml
and result.json, the tables and the plots). Printed per worker count: the wall time, runs per second, and the
CPU seconds per run of the workers (which a loaded machine does not inflate as it does the wall time). With
``--cluster`` the same study is swept once more on that Dask cluster (its workers' CPU is not counted here).
Issue 13's target: 1000 runs in under 2 minutes on a 2-core machine.
"""

from __future__ import annotations

import argparse
import resource
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from swarm.study import execute  # noqa: E402
from swarm.study import loader as study  # noqa: E402

STUDY = """type: valley-sweep-study
version: 1
name: bench-sweep
mission: {mission}
engine: sim
seeds: {{from: 1, count: {runs}}}
jitter_m: 0.5
"""


def children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=1000, help="runs per sweep (default 1000)")
    p.add_argument("--workers", default="1,2", help="worker counts to time, comma-separated (default 1,2)")
    p.add_argument("--cluster", metavar="ADDRESS", help="also sweep on the Dask scheduler at ADDRESS")
    p.add_argument("--keep", help="sweep into DIR/workers-N instead of a temporary directory")
    args = p.parse_args(argv)
    counts = [int(w) for w in args.workers.split(",") if w.strip()]
    with tempfile.TemporaryDirectory(prefix="bench-sweep-") as tmp:
        base = Path(args.keep) if args.keep else Path(tmp)
        path = base / "bench.yaml"
        base.mkdir(parents=True, exist_ok=True)
        path.write_text(STUDY.format(mission=ROOT / "missions" / "regular.yaml", runs=args.runs))
        st = study.load(path)
        for workers in counts:
            out = base / f"workers-{workers}"
            cpu0, t0 = children_cpu_s(), time.perf_counter()
            self0 = time.process_time()
            with open("/dev/null", "w") as quiet:
                done = execute.sweep(st, out, workers=workers, progress_out=quiet)
            wall = time.perf_counter() - t0
            # A pool's workers are children; with one worker the runs fly in this process.
            cpu = children_cpu_s() - cpu0 + (time.process_time() - self0)
            print(
                f"workers {workers}: {done.flown} runs in {wall:.1f} s = {done.flown / wall:.2f} runs/s;"
                f" {cpu / max(done.flown, 1):.3f} CPU s per run (tables and plots included)"
            )
        if args.cluster:
            t0 = time.perf_counter()
            with open("/dev/null", "w") as quiet:
                done = execute.sweep(st, base / "cluster", workers=1, cluster=args.cluster, progress_out=quiet)
            wall = time.perf_counter() - t0
            print(f"cluster {args.cluster}: {done.flown} runs in {wall:.1f} s = {done.flown / wall:.2f} runs/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())

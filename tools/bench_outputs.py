"""Whole-process time of `swarm sim` with its outputs (figure.png, flight.rrd) and without, beside the
machine's speed by `tools/bench_sim.py`'s n = 6 figure.

    python tools/bench_outputs.py [--mission missions/regular.yaml] [--repeats 7]

Each repetition runs `swarm sim MISSION --out DIR` as a new process (start-up, imports, the flight, the
metrics, the files) and, in turn, the same with `--no-figure --no-recording`; the two alternate, so that a
burst of other work on the machine falls on both. It prints the min and median wall time of each, the
machine's n = 6 time per step before and after (each the best of three means over 2,000 steps, as
bench_sim), the load average before and after, and each time scaled to the reference machine of issue 14
(one where bench_sim reads 0.2 ms per step at n = 6): time x 0.2 / (the mean of the two ms per step here).
Targets there: 1.5 s with outputs, 0.8 s without. Beside them, the process's CPU time (user + system), which
other work on the machine changes far less than the wall time.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_sim import time_per_step, widened

ROOT = Path(__file__).resolve().parent.parent
REFERENCE_MS_PER_STEP = 0.2  # bench_sim at n = 6 on issue 14's reference machine
TARGETS_S = {"with outputs": 1.5, "without outputs": 0.8}


def swarm_command() -> list[str]:
    exe = Path(sys.executable).with_name("swarm")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "swarm.cli"]


def one_run(mission: Path, out: Path, outputs: bool) -> tuple[float, float]:
    """Wall time and CPU time (user + system) of one `swarm sim` process."""
    if out.exists():
        shutil.rmtree(out)
    argv = [*swarm_command(), "sim", str(mission), "--out", str(out)]
    if not outputs:
        argv += ["--no-figure", "--no-recording"]
    cpu = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    proc = subprocess.run(argv, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise SystemExit(f"swarm sim failed ({proc.returncode}):\n{proc.stderr[-2000:]}")
    return wall, (after.ru_utime - cpu.ru_utime) + (after.ru_stime - cpu.ru_stime)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mission", type=Path, default=ROOT / "missions" / "regular.yaml")
    ap.add_argument("--repeats", type=int, default=7, help="runs of each kind (default 7)")
    args = ap.parse_args()
    load_before = os.getloadavg()
    speed = [time_per_step(widened(6), 2000) * 1e3]
    times: dict[str, list[float]] = {"with outputs": [], "without outputs": []}
    cpu: dict[str, list[float]] = {"with outputs": [], "without outputs": []}
    with tempfile.TemporaryDirectory(prefix="bench-outputs-") as tmp:
        one_run(args.mission, Path(tmp) / "warm", outputs=True)  # page cache, .pyc files, the font cache
        for k in range(args.repeats):
            for label, outputs in (("with outputs", True), ("without outputs", False)):
                wall, used = one_run(args.mission, Path(tmp) / f"run-{k}-{outputs}", outputs)
                times[label].append(wall)
                cpu[label].append(used)
    speed.append(time_per_step(widened(6), 2000) * 1e3)
    load_after = os.getloadavg()
    per_step_ms = statistics.mean(speed)
    scale = REFERENCE_MS_PER_STEP / per_step_ms
    print(f"machine: {os.cpu_count()} cores, load average {load_before[0]:.2f} before, {load_after[0]:.2f} after")
    print(
        f"bench_sim n = 6: {speed[0]:.3f} ms per step before, {speed[1]:.3f} after (reference machine:"
        f" {REFERENCE_MS_PER_STEP}; scale {scale:.3f} from their mean)"
    )
    print(f"swarm sim {args.mission.name}, whole process, {args.repeats} runs each:")
    print(
        f"  {'':16} {'min s':>7} {'median s':>9} {'max s':>7}   {'on the reference (min, median)':>31}   target"
        f"   {'CPU s (min, median)':>20}"
    )
    for label, values in times.items():
        lo, med, hi = min(values), statistics.median(values), max(values)
        print(
            f"  {label:16} {lo:>7.2f} {med:>9.2f} {hi:>7.2f}   {lo * scale:>14.2f} s {med * scale:>9.2f} s"
            f"     {TARGETS_S[label]:.1f} s   {min(cpu[label]):>10.2f} {statistics.median(cpu[label]):>9.2f}"
        )


if __name__ == "__main__":
    main()

"""End-to-end speed of `swarm run`: real processes, real sockets, the autopilot stub.

    python tools/bench_e2e.py [--sizes 25,50,100] [--duration 30] [--skip-realtime]

1. The regular mission in lockstep: wall time (start-up included) and real-time factor.
2. Real time (stub at 1x, T = 0.5 s): for each swarm size, the fraction of late setpoints (answered more
   than T/10 after the position report they answer reached the controller) and the mean delay from report
   to answer; the largest swarm under 1 % is reported. All the controllers share this machine's cores and
   all the reports of a step come at once, so a large swarm queues for the CPU: on real vehicles each
   controller has a companion computer of its own.
Targets on a 2-core machine: the regular mission in under 10 s (aiming for 5 s), >= 100 UAVs in real time.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_sim import REGULAR, widened_spec

from swarm.mission import loader as mission
from swarm.run import runner


def late_fraction(out: Path, n: int) -> tuple[float, int, float]:
    """(late fraction, ticks, mean answer delay in ms)."""
    late = ticks = delay_us = 0
    for i in range(1, n + 1):
        path = out / f"controller-{i}.jsonl"
        if not path.exists():
            continue
        for line in path.read_text().splitlines():
            ev = json.loads(line)
            if ev.get("event") == "done":
                late += int(ev["counts"].get("late_ticks", 0))
                ticks += int(ev["counts"].get("ticks", 0))
                delay_us += int(ev["counts"].get("answer_delay_us", 0))
    return (late / ticks if ticks else float("nan")), ticks, (delay_us / ticks / 1000 if ticks else float("nan"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", default="25,50,100", help="swarm sizes for the real-time test")
    ap.add_argument("--duration", type=float, default=30.0, help="simulated seconds of each real-time flight")
    ap.add_argument("--skip-realtime", action="store_true")
    args = ap.parse_args()
    quiet = open("/dev/null", "w")  # noqa: SIM115

    with tempfile.TemporaryDirectory() as tmp:
        m = mission.load(REGULAR)
        start = time.perf_counter()
        res, code = runner.run(
            m, REGULAR, Path(tmp) / "regular", runner.RunOptions(figure=False, recording=False), progress_out=quiet
        )
        wall = time.perf_counter() - start
        print(
            f"regular mission, lockstep: {wall:.2f} s wall for {m.duration_s:g} s simulated "
            f"(real-time factor {m.duration_s / wall:.1f}x), exit {code}, collisions {res.get('collisions')}, "
            f"min separation {res.get('min_separation', float('nan')):.3f}"
        )
        if args.skip_realtime:
            return
        best = 0
        for n in (int(s) for s in args.sizes.split(",")):
            d = widened_spec(n)
            d["duration_s"] = args.duration
            path = Path(tmp) / f"widened-{n}.yaml"
            path.write_text(yaml.safe_dump(d))
            mm = mission.load(path)
            out = Path(tmp) / f"rt-{n}"
            start = time.perf_counter()
            res, code = runner.run(
                mm,
                path,
                out,
                runner.RunOptions(lockstep=False, speedup=1.0, figure=False, recording=False, min_coverage=0.0),
                progress_out=quiet,
            )
            frac, ticks, delay_ms = late_fraction(out, n)
            ok = frac < 0.01
            best = max(best, n) if ok else best
            print(
                f"real time, {n:4d} UAVs: {100 * frac:6.2f} % late of {ticks} ticks, mean delay {delay_ms:.1f} ms, "
                f"{time.perf_counter() - start:.1f} s wall, ended {res['ended']!r}"
            )
        print(f"largest swarm held in real time with < 1 % late setpoints: {best} UAVs")


if __name__ == "__main__":
    main()

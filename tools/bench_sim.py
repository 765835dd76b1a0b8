"""Time per step of the in-process engine for growing swarms, and the regular mission's wall time.

    python tools/bench_sim.py [--steps-scale 1.0]

Each size is timed with the safety filter on (the default) and off (``safety: {filter: off}``, the engine as
it was before the filter), and the ratio printed: the filter's cost.

The valley is the regular one widened with n so that n UAVs can line up across its entrance; they
start in the zig-zag of the regular mission. Targets on a 2-core machine: n = 6 under 0.2 ms per
step, n = 1000 under 5 ms per step.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import math
import time
from pathlib import Path
from typing import Any

import yaml

from swarm.core import safety
from swarm.mission import loader as mission
from swarm.run import sim

ROOT = Path(__file__).resolve().parent.parent
REGULAR = ROOT / "missions" / "regular.yaml"


def widened_spec(n: int) -> dict[str, Any]:
    """The regular mission's YAML, with the valley widened for n UAVs lined up at its entrance."""
    base = yaml.safe_load(REGULAR.read_text())
    d: dict[str, Any] = copy.deepcopy(base)
    spacing = float(base["law"]["spacing"])
    extra = max(0.0, (n - 6) * spacing / math.sqrt(2.0) / 2.0)
    d["name"] = f"widened-{n}"
    d["valley"]["upper"] = f"15*cos(0.04*x) + {12 + extra}"
    d["valley"]["lower"] = f"12.5*sin(0.03*x + 1.5) - {17.5 + extra}"
    top, bottom = 23.5 + extra, -1.5 - extra
    d["uavs"] = [
        {
            "x": 0.0 if i % 2 == 0 else -5.0,
            "y": top - (top - bottom) * i / (n - 1),
            "heading_rad": 0.0,
            "speed": 0.5,
        }
        for i in range(n)
    ]
    return d


def widened(n: int) -> mission.Mission:
    return mission.from_dict(widened_spec(n), f"<widened {n}>")


def time_per_step(m: mission.Mission, steps: int, repeats: int = 3) -> float:
    best = math.inf
    for _ in range(repeats):
        run = sim.run(m, steps=steps)
        best = min(best, run.wall_time_s / steps)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps-scale", type=float, default=1.0, help="scale the number of timed steps")
    args = ap.parse_args()
    print(f"{'UAVs':>6} {'steps':>6} {'ms/step':>9} {'us/UAV/step':>12} {'filter off':>11} {'ratio':>6}")
    for n, steps in ((6, 2000), (50, 1000), (200, 400), (1000, 100)):
        k = max(10, int(steps * args.steps_scale))
        m = widened(n)
        per = time_per_step(m, k)
        off = time_per_step(dataclasses.replace(m, safety=safety.SafetyConfig(filter=False)), k)
        print(f"{n:>6} {k:>6} {per * 1e3:>9.3f} {per * 1e6 / n:>12.1f} {off * 1e3:>11.3f} {per / off:>6.2f}")
    m = mission.load(REGULAR)
    start = time.perf_counter()
    run = sim.run(m)
    total = time.perf_counter() - start
    print(f"regular mission: {m.steps} steps, loop {run.wall_time_s:.3f} s, {total:.3f} s with set-up")


if __name__ == "__main__":
    main()

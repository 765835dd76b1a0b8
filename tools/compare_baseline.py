"""The paper's law against the fixed-formation baseline, on the regular valley.

    python tools/compare_baseline.py

Flies missions/regular.yaml (the law, section 5.1) and missions/baseline_regular.yaml (six UAVs in fixed
parallel lanes across the entrance, straight along +x: the straight-corridor methods the paper cites) in
the in-process engine, and prints for both, over the same stretch x in [0, X] (X: the smaller of the two
flights' smallest final x): collision episodes (and how many UAV-steps were spent outside the valley),
the coverage of the valley, and the time to cover it (until every UAV has passed X).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from swarm.core import metrics
from swarm.mission import loader as mission
from swarm.run import sim

ROOT = Path(__file__).resolve().parent.parent
MISSIONS = ROOT / "missions"


def fly(name: str) -> tuple[mission.Mission, metrics.Trajectory]:
    m = mission.load(MISSIONS / f"{name}.yaml")
    return m, sim.run(m).trajectory


def main() -> None:
    flights = {name: fly(name) for name in ("regular", "baseline_regular")}
    x_to = min(metrics.final_x(traj)[0] for _, traj in flights.values())
    print(f"the regular valley, x in [0, {x_to:.1f}]")
    print(f"{'':28}{'the law (regular)':>20}{'baseline (lanes)':>20}")
    rows: dict[str, list[str]] = {k: [] for k in ("collisions", "outside", "min_sep", "coverage", "uncovered", "time")}
    for m, traj in flights.values():
        rep = metrics.safety(traj, m.valley, m.safety_radius_m, m.sensing_radius_m)
        _, _, inside = metrics.border_clearance(traj, m.valley)
        cov = metrics.coverage(traj, m.valley, m.coverage_radius_m, 0.0, x_to)
        t = metrics.time_to_pass(traj, x_to)
        rows["collisions"].append(str(len(rep.episodes)))
        rows["outside"].append(f"{int(np.count_nonzero(~inside))} UAV-steps")
        rows["min_sep"].append(f"{rep.min_separation_m:.3f} m")
        rows["coverage"].append(f"{100 * cov.fraction:.2f} %")
        rows["uncovered"].append(f"{sum(b - a for a, b in cov.uncovered_m):.1f} m of x")
        rows["time"].append("-" if t is None else f"{t:.1f} s")
    labels = {
        "collisions": "collision episodes",
        "outside": "outside the valley",
        "min_sep": "min separation",
        "coverage": "coverage",
        "uncovered": "x with a gap",
        "time": "time to cover",
    }
    for key, label in labels.items():
        print(f"{label:28}{rows[key][0]:>20}{rows[key][1]:>20}")


if __name__ == "__main__":
    main()

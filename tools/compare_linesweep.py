"""The line-sweep comparison of the paper (section 5.3, Figure 12), beside the paper's figures.

    python tools/compare_linesweep.py

Flies missions/linesweep_q14.yaml and linesweep_q20.yaml in the in-process engine and prints, for each:
collisions after the law switched on, where the final deployment is reached (the largest x of any UAV
at the first step from which no UAV's offset across the line moves by more than 0.1 m any more), the
coverage of the sweep range after it, and the coverage overlap ratio after it (the sum over UAVs of the
area each one's R_a disk swept, over the area they swept together, less one).

The paper's figures: final deployment reached with all x_i < 10 for q = 14 and with x_i in (10, 15) for
q = 20; the compared algorithm of its reference [20] deploys 6 robots 2 apart (sweep range 14, reached
at x in 10..15) and would need 9 robots for a sweep range of 20. Its overlap is computed here from that
layout: robots 2 apart with R_a = 2 sweep bands 4 wide, each covering 2 m of its neighbours'.
"""

from __future__ import annotations

from pathlib import Path

from swarm.core import metrics
from swarm.mission import loader as mission
from swarm.run import sim

ROOT = Path(__file__).resolve().parent.parent
MISSIONS = ROOT / "missions"

# The paper's text, section 5.3.
PAPER = {14.0: "x < 10", 20.0: "10 < x < 15"}


def lattice_overlap(robots: int, spacing_m: float, radius_m: float, sweep_m: float) -> float:
    """Overlap ratio of robots in a straight line across a sweep range, ``spacing_m`` apart, each sweeping
    a band 2 R_a wide, centred in the range: sum of the bands (within the range) / the range - 1."""
    span = (robots - 1) * spacing_m
    lo, hi = -0.5 * sweep_m, 0.5 * sweep_m
    total = 0.0
    for k in range(robots):
        c = -0.5 * span + k * spacing_m
        total += max(0.0, min(hi, c + radius_m) - max(lo, c - radius_m))
    covered = min(hi, 0.5 * span + radius_m) - max(lo, -0.5 * span - radius_m)
    return total / covered - 1.0


def compare(path: Path) -> dict[str, object]:
    m = mission.load(path)
    run = sim.run(m)
    start = run.plan_log.law_start_step if run.plan_log is not None else None
    res = metrics.evaluate(run.trajectory, m.task, law_start_step=start)
    assert m.plan.virtual is not None
    res["q"] = m.plan.virtual.offset_m
    return res


def main() -> None:
    print(f"{'':24}{'q = 14':>22}{'q = 20':>22}")
    rows = {q: compare(MISSIONS / f"linesweep_q{q:g}.yaml") for q in (14.0, 20.0)}

    def line(label: str, fmt: str, key: str) -> None:
        cells = []
        for q in (14.0, 20.0):
            v = rows[q].get(key)
            cells.append("-" if v is None else format(v, fmt))
        print(f"{label:24}{cells[0]:>22}{cells[1]:>22}")

    line("law starts at step", "d", "law_start_step")
    line("collisions after it", "d", "collisions_after_law_start")
    line("deployment reached, x", ".2f", "deployment_x")
    print(f"{'  the paper (ours)':24}{PAPER[14.0]:>22}{PAPER[20.0]:>22}")
    print(f"{'  the paper ([20])':24}{'10 < x < 15':>22}{'(needs 9 robots)':>22}")
    line("coverage after it", ".4f", "coverage_after_deployment")
    line("overlap ratio after it", ".3f", "overlap_after_deployment")
    o14 = lattice_overlap(6, 2.0, 2.0, 14.0)
    o20 = lattice_overlap(9, 2.0, 2.0, 20.0)
    print(f"{'  [20], robots 2 apart':24}{f'{o14:.3f} (6 robots)':>22}{f'{o20:.3f} (9 robots)':>22}")
    line("min separation", ".3f", "min_separation")


if __name__ == "__main__":
    main()

"""Make the figures of docs/paper.md: fly every scenario of the paper's section 5 with `swarm sim` and keep its
figure in docs/figures/.

    python tools/make_figures.py [--out runs/figures]

Each mission's run directory (result.json, trajectory.csv, plan.json, figure.png) stays under --out;
docs/figures/<mission>.png is a copy of its figure.png. Runs are deterministic: the same code gives the
same figures.
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

from swarm import cli

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = (
    "regular",
    "extreme",
    "u_valley",
    "u_valley_auto",
    "too_few",
    "too_few_wide",
    "linesweep_q14",
    "linesweep_q20",
    "baseline_regular",
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=str(ROOT / "runs" / "figures"), help="where the run directories go")
    args = ap.parse_args()
    docs = ROOT / "docs" / "figures"
    docs.mkdir(parents=True, exist_ok=True)
    for name in SCENARIOS:
        run_dir = Path(args.out) / name
        code = cli.main(
            ["sim", str(ROOT / "missions" / f"{name}.yaml"), "--out", str(run_dir), "--no-recording", "--force"]
        )
        if code != cli.EXIT_OK:
            raise SystemExit(f"{name}: swarm sim exited {code}")
        shutil.copyfile(run_dir / "figure.png", docs / f"{name}.png")
        print(f"-> {docs / f'{name}.png'}\n")


if __name__ == "__main__":
    main()

"""Print a border as the sampled points of a mission file (the paper's Remark 13), from an expression.

    python tools/sample_borders.py "-15 + 2*sin(0.03*x)" --from -60 --to 200 --step 4
    python tools/sample_borders.py "-15 + 2*sin(0.03*x)" --from -60 --to 200 --step 4 --wall-to "14 + 2*cos(0.025*x)"

``--wall-to`` closes the border at its last x with a straight end wall up (or down) to the other
border's value there, sampled every 2 m: the valley's dead end. ``--wall-at-start`` puts the wall at the
first x instead (before the border). The missions with sampled borders were written with this.
"""

from __future__ import annotations

import argparse

import numpy as np

from swarm.core import expr


def sample(
    text: str, x_from: float, x_to: float, step: float, wall_to: str | None = None, wall_at_start: bool = False
) -> list[tuple[float, float]]:
    f = expr.parse(text)
    xs = np.arange(x_from, x_to + 1e-9, step)
    pts = [(float(x), float(y)) for x, y in zip(xs, f(xs), strict=True)]
    if wall_to is not None:
        g = expr.parse(wall_to)
        x_end = float(xs[0] if wall_at_start else xs[-1])
        y0 = float(f(np.array([x_end]))[0])
        y1 = float(g(np.array([x_end]))[0])
        count = max(2, int(abs(y1 - y0) / 2.0) + 1)
        wall = [(x_end, float(y)) for y in np.linspace(y0, y1, count)]
        pts = wall[::-1][:-1] + pts if wall_at_start else pts + wall[1:]
    return pts


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("expression")
    ap.add_argument("--from", dest="x_from", type=float, required=True)
    ap.add_argument("--to", dest="x_to", type=float, required=True)
    ap.add_argument("--step", type=float, default=4.0)
    ap.add_argument("--wall-to", help="close the border with a wall to this other border at its end")
    ap.add_argument("--wall-at-start", action="store_true", help="put the wall at the first x")
    args = ap.parse_args()
    pts = sample(args.expression, args.x_from, args.x_to, args.step, args.wall_to, args.wall_at_start)
    print("[" + ", ".join(f"[{x:g}, {y:.3f}]" for x, y in pts) + "]")


if __name__ == "__main__":
    main()

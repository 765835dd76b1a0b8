"""The paper-style figure of a flight (like Figure 5): paths between the borders with the chain at a
few sampled times, and the area covered by the R_a disks with any uncovered x intervals."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.collections import PatchCollection
from matplotlib.patches import Circle

from swarm.geometry import OffsetBorder, Valley
from swarm.metrics import Trajectory, densify

SNAPSHOTS = 6


def _border_xy(valley: Valley, which: str, x_lo: float, x_hi: float) -> tuple[np.ndarray, np.ndarray]:
    border = valley.upper if which == "upper" else valley.lower
    xs = np.linspace(x_lo, x_hi, 1200)
    ys = border.y_at(xs)
    if np.all(np.isnan(ys)):
        # A border that is not a function of x: draw its outline points.
        pts = valley.outline()
        return pts[:, 0], pts[:, 1]
    return xs, ys


def _draw_borders(ax: Axes, valley: Valley, x_lo: float, x_hi: float) -> None:
    for which in ("upper", "lower"):
        border = valley.upper if which == "upper" else valley.lower
        xs, ys = _border_xy(valley, which, x_lo, x_hi)
        style = "--" if isinstance(border, OffsetBorder) else "-"
        ax.plot(xs, ys, style, color="black", linewidth=2.0)


def draw(
    traj: Trajectory,
    valley: Valley,
    coverage_radius_m: float,
    out: Path,
    title: str,
    uncovered_x: list[tuple[float, float]] | None = None,
) -> None:
    """Write a two-panel PNG to ``out``."""
    x_lo = float(np.nanmin(traj.x_m)) - coverage_radius_m
    x_hi = float(np.nanmax(traj.x_m)) + coverage_radius_m
    fig, (ax_paths, ax_cov) = plt.subplots(2, 1, figsize=(12, 8.5), sharex=True, constrained_layout=True)
    n = traj.n
    grays = np.linspace(0.0, 0.6, n)
    for ax in (ax_paths, ax_cov):
        _draw_borders(ax, valley, x_lo, x_hi)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_ylabel("y (m)")

    for i in range(n):
        ax_paths.plot(traj.x_m[:, i], traj.y_m[:, i], color=str(grays[i]), linewidth=1.0)
    picks = np.linspace(0, traj.steps - 1, SNAPSHOTS).round().astype(int)
    for k in picks:
        ax_paths.plot(traj.x_m[k], traj.y_m[k], "-", color="tab:blue", linewidth=0.6, alpha=0.7)
        ax_paths.plot(traj.x_m[k], traj.y_m[k], "o", color="tab:blue", markersize=4)
        ax_paths.annotate(
            f"t={traj.t_s[k]:.0f}s",
            (float(traj.x_m[k].mean()), float(np.nanmax(traj.y_m[k]))),
            textcoords="offset points",
            xytext=(0, 6),
            ha="center",
            fontsize=7,
        )
    ax_paths.set_title(f"{title}: paths of {n} UAVs, the chain at {SNAPSHOTS} times")

    px, py = densify(traj, 0.5 * coverage_radius_m)
    keep = np.isfinite(px) & np.isfinite(py)
    circles = [Circle((float(a), float(b)), coverage_radius_m) for a, b in zip(px[keep], py[keep], strict=True)]
    ax_cov.add_collection(PatchCollection(circles, facecolor="tab:green", edgecolor="none", alpha=0.25))
    for a, b in uncovered_x or []:
        ax_cov.axvspan(a, b, color="tab:red", alpha=0.35, linewidth=0)
    ax_cov.set_title("covered area (union of the R_a disks)" + (", uncovered x in red" if uncovered_x else ""))
    ax_cov.set_xlabel("x (m)")
    ax_cov.set_xlim(x_lo, x_hi)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(out)

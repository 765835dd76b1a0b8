"""The paper-style figure of a flight (like Figures 5, 8, 9, 12): paths between the borders with the
swarm at a few sampled times, main-heading arrows where it changed, virtual borders dashed, and the
area covered by the R_a disks with what was left uncovered in red.

Drawn on a bare Agg canvas (no pyplot, no GUI backend to import), the disks and the uncovered strips as one
collection each, in a layout of fixed margins (a layout engine measures every artist in a first draw)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import EllipseCollection, PolyCollection
from matplotlib.figure import Figure

from swarm.core.geometry import Border, OffsetBorder, PolylineBorder, Valley
from swarm.core.metrics import AreaCoverage, CoverageOf, Trajectory, area_coverage, densify, sweep_range
from swarm.mission.loader import Mission

FloatArray = npt.NDArray[np.float64]
SNAPSHOTS = 6
# The fixed layout, in inches: room for the tick labels and axis labels, and per line of a panel's title.
_LEFT_IN, _RIGHT_IN, _BOTTOM_IN, _TITLE_LINE_IN, _TITLE_PAD_IN = 0.75, 0.2, 0.55, 0.17, 0.12


@dataclass(frozen=True)
class Extras:
    """What a planned flight adds to its figure."""

    virtual_borders: Sequence[Sequence[Sequence[float]]] = ()  # point lists, drawn dashed
    heading_changes: Sequence[Mapping[str, object]] = ()  # {heading_deg, x_m, y_m, ...}
    area: AreaCoverage | None = None  # uncovered strips of a polygon valley
    coverage_window_x: tuple[float, float] | None = None  # where coverage was measured
    subtitle: str = ""
    sweep_range: Valley | None = None  # the line sweep's band: frames the figure, its f_n + q dashed
    notes: Sequence[str] = field(default_factory=tuple)


def _border_points(border: Border, x_lo: float, x_hi: float) -> FloatArray:
    if isinstance(border, PolylineBorder):
        return np.asarray(border.points, dtype=float)
    if isinstance(border, OffsetBorder) and isinstance(border.base, PolylineBorder):
        pts = np.asarray(border.base.points, dtype=float).copy()
        pts[:, 1] += border.offset_m
        return pts
    xs = np.linspace(x_lo, x_hi, 1200)
    return np.column_stack([xs, border.y_at(xs)])


def _draw_borders(ax: Axes, valley: Valley, x_lo: float, x_hi: float) -> None:
    for border in (valley.upper, valley.lower):
        pts = _border_points(border, x_lo, x_hi)
        style = "--" if isinstance(border, OffsetBorder) else "-"
        ax.plot(pts[:, 0], pts[:, 1], style, color="black", linewidth=2.0)


def _limits(traj: Trajectory, valley: Valley, margin: float) -> tuple[float, float, float, float]:
    x_lo = float(np.nanmin(traj.x_m)) - margin
    x_hi = float(np.nanmax(traj.x_m)) + margin
    y_lo = float(np.nanmin(traj.y_m)) - margin
    y_hi = float(np.nanmax(traj.y_m)) + margin
    for border in (valley.upper, valley.lower):
        pts = _border_points(border, x_lo, x_hi)
        keep = (pts[:, 0] >= x_lo) & (pts[:, 0] <= x_hi) & np.isfinite(pts[:, 1])
        if keep.any():
            y_lo = min(y_lo, float(pts[keep, 1].min()) - 1.0)
            y_hi = max(y_hi, float(pts[keep, 1].max()) + 1.0)
    if not valley.is_function_of_x:
        # A polygon valley: show all of it, it is the mission's area.
        for border in (valley.upper, valley.lower):
            pts = _border_points(border, x_lo, x_hi)
            x_lo, x_hi = min(x_lo, float(pts[:, 0].min()) - 1.0), max(x_hi, float(pts[:, 0].max()) + 1.0)
            y_lo, y_hi = min(y_lo, float(pts[:, 1].min()) - 1.0), max(y_hi, float(pts[:, 1].max()) + 1.0)
    return x_lo, x_hi, y_lo, y_hi


def draw(
    traj: Trajectory,
    valley: Valley,
    coverage_radius_m: float,
    out: Path,
    title: str,
    uncovered_x: list[tuple[float, float]] | None = None,
    extras: Extras | None = None,
) -> None:
    """Write a two-panel PNG to ``out``: the paths, and the covered area."""
    ex = extras or Extras()
    x_lo, x_hi, y_lo, y_hi = _limits(traj, ex.sweep_range or valley, coverage_radius_m)
    wide = (x_hi - x_lo) / max(y_hi - y_lo, 1e-9)
    label = f"{title}: paths of {traj.n} UAVs, the swarm at {SNAPSHOTS} times"
    if ex.heading_changes:
        label += ", arrows: new main headings"
    paths_title = label + (f"\n{ex.subtitle}" if ex.subtitle else "")
    red = bool((ex.area is not None and ex.area.strips) or uncovered_x)
    cov_title = (
        "covered area (union of the R_a disks)"
        + (", uncovered in red" if red else "")
        + "".join(f"\n{note}" for note in ex.notes)
    )
    heads = [_TITLE_LINE_IN * (t.count("\n") + 1) + _TITLE_PAD_IN for t in (paths_title, cov_title)]
    # Two panels stacked for a long valley, side by side for a compact one (a U-turn).
    stacked = wide > 1.6
    size = (12.0, min(11.0, 2 * (12.0 / wide) + 1.8)) if stacked else (15.0, 7.0 / max(wide, 0.5) + 0.8)
    fig = Figure(figsize=size)
    FigureCanvasAgg(fig)
    w, h = size
    if stacked:
        panel_h = max(0.5, (h - 2 * _BOTTOM_IN - heads[0] - heads[1]) / 2)
        boxes = [
            (_LEFT_IN, _BOTTOM_IN + panel_h + heads[1] + _BOTTOM_IN, w - _LEFT_IN - _RIGHT_IN, panel_h),
            (_LEFT_IN, _BOTTOM_IN, w - _LEFT_IN - _RIGHT_IN, panel_h),
        ]
    else:
        panel_w = max(0.5, (w - 2 * (_LEFT_IN + _RIGHT_IN)) / 2)
        boxes = [
            (_LEFT_IN, _BOTTOM_IN, panel_w, h - _BOTTOM_IN - heads[0]),
            (2 * _LEFT_IN + _RIGHT_IN + panel_w, _BOTTOM_IN, panel_w, h - _BOTTOM_IN - heads[1]),
        ]
    ax_paths, ax_cov = (fig.add_axes((x / w, y / h, bw / w, bh / h)) for x, y, bw, bh in boxes)
    n = traj.n
    grays = np.linspace(0.0, 0.6, n)
    for ax in (ax_paths, ax_cov):
        _draw_borders(ax, valley, x_lo, x_hi)
        for wall in ex.virtual_borders:
            pts = np.asarray(wall, dtype=float)
            if pts.size:
                ax.plot(pts[:, 0], pts[:, 1], "--", color="black", linewidth=1.8)
        if ex.sweep_range is not None and not ex.virtual_borders:
            pts = _border_points(ex.sweep_range.upper, x_lo, x_hi)
            ax.plot(pts[:, 0], pts[:, 1], "--", color="black", linewidth=1.8)
        ax.set_aspect("equal", adjustable="box")
        ax.set_ylabel("y (m)")
        ax.set_xlabel("x (m)")
        ax.set_xlim(x_lo, x_hi)
        ax.set_ylim(y_lo, y_hi)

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
    arrow = 0.06 * max(x_hi - x_lo, y_hi - y_lo)
    for ch in ex.heading_changes:
        h = math.radians(float(str(ch["heading_deg"])))
        cx, cy = float(str(ch["x_m"])), float(str(ch["y_m"]))
        ax_paths.annotate(
            "",
            xy=(cx + arrow * math.cos(h), cy + arrow * math.sin(h)),
            xytext=(cx, cy),
            arrowprops={"arrowstyle": "-|>", "color": "black", "linewidth": 1.8},
        )
        ax_paths.annotate(
            f"{float(str(ch['heading_deg'])):.0f}°", (cx, cy), fontsize=7, xytext=(3, -9), textcoords="offset points"
        )
    ax_paths.set_title(paths_title, fontsize=9)

    px, py = densify(traj, 0.5 * coverage_radius_m)
    keep = np.isfinite(px) & np.isfinite(py)
    # One collection for every disk (not an artist each), drawn in data units.
    ax_cov.add_collection(
        EllipseCollection(
            2 * coverage_radius_m,
            2 * coverage_radius_m,
            0.0,
            units="xy",
            offsets=np.column_stack([px[keep], py[keep]]),
            offset_transform=ax_cov.transData,
            facecolor="tab:green",
            edgecolor="none",
            alpha=0.25,
        )
    )
    if ex.area is not None and ex.area.strips:
        half = 0.5 * ex.area.column_m
        x, a, b = np.asarray(ex.area.strips, dtype=float).T
        corners = np.stack(
            [np.column_stack(c) for c in ((x - half, a), (x + half, a), (x + half, b), (x - half, b))], 1
        )
        ax_cov.add_collection(PolyCollection(list(corners), facecolor="tab:red", edgecolor="tab:red", linewidth=0.3))
    else:
        band = ex.sweep_range or valley
        for a, b in uncovered_x or []:
            xs = np.linspace(a, b, 50)
            top, bottom = band.upper.y_at(xs), band.lower.y_at(xs)
            if np.all(np.isfinite(top)) and np.all(np.isfinite(bottom)):
                ax_cov.fill_between(xs, bottom, top, color="tab:red", alpha=0.35, linewidth=0)
            else:
                ax_cov.axvspan(a, b, color="tab:red", alpha=0.35, linewidth=0)
    if ex.coverage_window_x is not None:
        for xw in ex.coverage_window_x:
            if math.isfinite(xw) and x_lo < xw < x_hi:
                ax_cov.axvline(xw, color="gray", linestyle=":", linewidth=1.0)
    ax_cov.set_title(cov_title, fontsize=9)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp.png")
    # zlib level 3: half the time of the default 6 on these figures, and no larger.
    fig.savefig(tmp, dpi=110, pil_kwargs={"compress_level": 3})
    tmp.replace(out)


def draw_run(
    traj: Trajectory,
    mission: Mission,
    result: Mapping[str, object],
    plan_info: Mapping[str, object] | None,
    out: Path,
) -> None:
    """The figure of a run from what it wrote: its trajectory, ``result.json`` and ``plan.json``."""
    info = plan_info or {}
    area = None
    window = result.get("coverage_x")
    lo, hi = (float(str(window[0])), float(str(window[1]))) if isinstance(window, list) else (-math.inf, math.inf)
    # The uncovered ground as strips, on coarser columns than the metric's: the figure needs to show
    # it, not to measure its last square centimetre.
    if mission.coverage_of is CoverageOf.SWEEP_RANGE or mission.valley.is_function_of_x:
        band = sweep_range(mission.task) if mission.coverage_of is CoverageOf.SWEEP_RANGE else mission.valley
        if math.isfinite(lo) and math.isfinite(hi) and hi > lo:
            xs = np.linspace(lo, hi, max(2, math.ceil((hi - lo) / 0.5) + 1))
            outline = np.vstack(
                [np.column_stack([xs, band.upper.y_at(xs)]), np.column_stack([xs, band.lower.y_at(xs)])[::-1]]
            )
            if np.all(np.isfinite(outline)):
                area = area_coverage(traj, outline, mission.coverage_radius_m, lo, hi, column_m=0.25)
    else:
        area = area_coverage(traj, mission.valley.outline(), mission.coverage_radius_m, lo, hi, column_m=0.25)
    uncovered = result.get("uncovered_x")
    spans = [(float(a), float(b)) for a, b in uncovered] if isinstance(uncovered, list) else []
    changes = info.get("main_heading_changes")
    walls = info.get("virtual_borders")
    notes = [
        f"coverage {100 * float(str(result.get('coverage', 0.0))):.2f} % of the {result.get('coverage_of', 'valley')}"
        f" (dotted), collisions {result.get('collisions', '?')}"
    ]
    if result.get("overlap_ratio") is not None:
        notes[0] += f", overlap ratio {float(str(result['overlap_ratio'])):.2f}"
    sweep = sweep_range(mission.task) if mission.coverage_of is CoverageOf.SWEEP_RANGE else None
    extras = Extras(
        virtual_borders=walls if isinstance(walls, list) else (),
        heading_changes=changes if isinstance(changes, list) else (),
        area=area,
        coverage_window_x=(lo, hi) if math.isfinite(lo) or math.isfinite(hi) else None,
        subtitle=mission.description,
        sweep_range=sweep,
        notes=notes,
    )
    draw(traj, mission.valley, mission.coverage_radius_m, out, mission.name, spans, extras)

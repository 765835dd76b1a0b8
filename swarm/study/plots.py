"""A study's plots: each figure against each varied key (every run a dot, the cells' means with their 95 %
interval), and a heat map of each figure's mean when exactly two keys vary.

Drawn on a bare Agg canvas, as swarm/run/figure.py draws a run's figure (no pyplot, no GUI backend).
"""

from __future__ import annotations

import math
import os
import re
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from swarm.study import stats

DPI = 100


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("_") or "key"


def _numeric(values: Sequence[object]) -> bool:
    known = [v for v in values if v is not None]
    return bool(known) and all(isinstance(v, int | float) and not isinstance(v, bool) for v in known)


def _figure_value(value: object) -> float | None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(float(value)):
        return None
    return float(value)


def _save(fig: Figure, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".png", dir=path.parent)
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=DPI)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def against(rows: Sequence[Mapping[str, Any]], key: str, figure: str, path: Path) -> None:
    """``figure`` over ``key``: every run a dot, the mean over the runs at each value with its 95 % interval
    (runs of every other varied value pooled)."""
    xs_raw = [r.get(key) for r in rows]
    numeric = _numeric(xs_raw)
    order = sorted({v for v in xs_raw if v is not None}) if numeric else list(dict.fromkeys(map(str, xs_raw)))
    pos = {v: float(v) if numeric else float(i) for i, v in enumerate(order)}
    groups: dict[Any, list[float]] = {}
    for r in rows:
        x = r.get(key)
        y = _figure_value(r.get(figure))
        if y is None or (numeric and x is None):
            continue
        groups.setdefault(x if numeric else str(x), []).append(y)
    fig = Figure(figsize=(6.4, 4.0))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    for x, ys in groups.items():
        ax.plot(np.full(len(ys), pos[x]), ys, "o", color="tab:blue", alpha=0.3, markersize=3)
    spreads: list[tuple[float, stats.Spread]] = []
    for x, ys in groups.items():
        sp = stats.spread(ys)
        if sp is not None:
            spreads.append((pos[x], sp))
    spreads.sort(key=lambda ps: ps[0])
    if spreads:
        px = np.array([p for p, _ in spreads])
        mean = np.array([s.mean for _, s in spreads])
        lo = np.array([s.ci95_lo for _, s in spreads])
        hi = np.array([s.ci95_hi for _, s in spreads])
        err = np.maximum(0.0, [mean - lo, hi - mean])  # matplotlib refuses a rounding's -1e-16
        ax.errorbar(px, mean, yerr=err, fmt="-s", color="black", capsize=3, label="mean, 95 % CI")
        ax.legend(loc="best", fontsize="small")
    if not numeric:
        ax.set_xticks([pos[v] for v in order], [str(v) for v in order], rotation=20, ha="right", fontsize="small")
    ax.set_xlabel(key)
    ax.set_ylabel(figure)
    ax.set_title(f"{figure} against {key} ({len(rows)} runs)", fontsize="medium")
    ax.grid(True, alpha=0.3)
    fig.subplots_adjust(left=0.13, right=0.97, top=0.9, bottom=0.2 if not numeric else 0.13)
    _save(fig, path)


def collision_rate(rows: Sequence[Mapping[str, Any]], key: str, path: Path) -> None:
    """The fraction of runs with a collision at each value of ``key``, with its 95 % Wilson interval (which says how
    little 0 of 10 rules out)."""
    xs_raw = [r.get(key) for r in rows]
    numeric = _numeric(xs_raw)
    order = sorted({v for v in xs_raw if v is not None}) if numeric else list(dict.fromkeys(map(str, xs_raw)))
    counts: dict[Any, list[int]] = {v: [0, 0] for v in order}
    for r in rows:
        c = r.get("collisions")
        x = r.get(key) if numeric else str(r.get(key))
        if isinstance(c, bool) or not isinstance(c, int | float) or x not in counts:
            continue
        counts[x][0] += c > 0
        counts[x][1] += 1
    rates = [(i, v, stats.wilson(h, n)) for i, (v, (h, n)) in enumerate(counts.items())]
    known = [(float(v) if numeric else float(i), rate) for i, v, rate in rates if rate is not None]
    fig = Figure(figsize=(6.4, 4.0))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    if known:
        px = np.array([p for p, _ in known])
        frac = np.array([rate.fraction for _, rate in known])
        lo = np.array([rate.lo for _, rate in known])
        hi = np.array([rate.hi for _, rate in known])
        err = np.maximum(0.0, [100 * (frac - lo), 100 * (hi - frac)])
        ax.errorbar(px, 100 * frac, yerr=err, fmt="-o", color="tab:red", capsize=3)
        for p, rate in known:
            ax.annotate(
                f"{rate.hits}/{rate.runs}",
                (p, 100 * rate.fraction),
                textcoords="offset points",
                xytext=(4, 4),
                fontsize="x-small",
            )
    if not numeric:
        ax.set_xticks(range(len(order)), [str(v) for v in order], rotation=20, ha="right", fontsize="small")
    ax.set_ylim(-2, 102)
    ax.set_xlabel(key)
    ax.set_ylabel("runs with a collision (%)")
    ax.set_title(f"collision rate against {key}, 95 % Wilson interval", fontsize="medium")
    ax.grid(True, alpha=0.3)
    fig.subplots_adjust(left=0.13, right=0.97, top=0.9, bottom=0.2 if not numeric else 0.13)
    _save(fig, path)


def heat_map(rows: Sequence[Mapping[str, Any]], keys: tuple[str, str], figure: str, path: Path) -> None:
    """The mean of ``figure`` over the runs of each pair of values of the two keys."""
    kx, ky = keys
    xs = list(dict.fromkeys(r.get(kx) for r in rows))
    ys = list(dict.fromkeys(r.get(ky) for r in rows))
    if _numeric(xs):
        xs = sorted(xs, key=lambda v: (v is None, v if v is not None else 0))
    if _numeric(ys):
        ys = sorted(ys, key=lambda v: (v is None, v if v is not None else 0))
    grid = np.full((len(ys), len(xs)), np.nan)
    for j, yv in enumerate(ys):
        for i, xv in enumerate(xs):
            vals = [_figure_value(r.get(figure)) for r in rows if r.get(kx) == xv and r.get(ky) == yv]
            sp = stats.spread(vals)
            if sp is not None:
                grid[j, i] = sp.mean
    fig = Figure(figsize=(6.4, 4.8))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    image = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis")
    fig.colorbar(image, ax=ax, label=f"mean {figure}")
    ax.set_xticks(range(len(xs)), [str(v) for v in xs], fontsize="small")
    ax.set_yticks(range(len(ys)), [str(v) for v in ys], fontsize="small")
    lo, hi = image.get_clim()
    for j in range(len(ys)):
        for i in range(len(xs)):
            if math.isfinite(grid[j, i]):
                bright = hi > lo and (grid[j, i] - lo) / (hi - lo) > 0.6  # viridis is light at its top
                color = "black" if bright else "white"
                ax.text(i, j, f"{grid[j, i]:.3g}", ha="center", va="center", color=color, fontsize="x-small")
    ax.set_xlabel(kx)
    ax.set_ylabel(ky)
    ax.set_title(f"mean {figure}", fontsize="medium")
    fig.subplots_adjust(left=0.15, right=0.95, top=0.92, bottom=0.12)
    _save(fig, path)


def draw_all(out: Path, rows: Sequence[Mapping[str, Any]], varied: Sequence[str], figures: Sequence[str]) -> list[Path]:
    """Every plot of a study into ``out``: ``FIGURE-vs-KEY.png``, ``collision_rate-vs-KEY.png`` and, for two varied
    keys, ``FIGURE-KEY1-KEY2.png``.
    A key that has one value only in the study (a case's key the others leave alone) is not drawn."""
    made = []
    keys = [k for k in varied if len({str(r.get(k)) for r in rows}) > 1]
    if any(isinstance(r.get("collisions"), int | float) for r in rows):
        for key in keys:
            path = out / f"collision_rate-vs-{_slug(key)}.png"
            collision_rate(rows, key, path)
            made.append(path)
    for figure in figures:
        if not any(_figure_value(r.get(figure)) is not None for r in rows):
            continue
        for key in keys:
            path = out / f"{_slug(figure)}-vs-{_slug(key)}.png"
            against(rows, key, figure, path)
            made.append(path)
        if len(keys) == 2:
            path = out / f"{_slug(figure)}-{_slug(keys[0])}-{_slug(keys[1])}.png"
            heat_map(rows, (keys[0], keys[1]), figure, path)
            made.append(path)
    return made

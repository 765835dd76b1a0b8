"""How far along a valley that turns back on itself a point lies: the length of the shortest way to it inside
the valley from its entrance (a geodesic distance, on a raster).

A valley that is a function of x is measured up to the smallest final x of the swarm (the window of
Condition 3). A valley that turns back (the U-shaped one) has no such x; its window is the part of the
polygon no farther along than the UAV that got least far. Along a bend the shortest way hugs the inner
border, so a line across the valley is not a line of equal progress: the window then leaves out some of the
ground behind the swarm on the outer side and takes in a sliver ahead of it on the inner side, within the
inner UAV's distance of the bend's corner. Both are small against a valley's area and neither hides a gap
the swarm left behind it in the straight parts.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from swarm.core.geometry import cross_sections

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

# The raster's cell. The window's edge is drawn to about a cell; 1 m is small against the R_a disks that
# cover the valley (7 m in the paper) and keeps the field cheap (some 25,000 cells for the U valley).
PROGRESS_CELL_M = 1.0

# How far beyond the cells reached from the entrance the field is filled in, in cells.
_FILL_CELLS = 3

_STEPS = ((1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1))


@dataclass(frozen=True)
class ProgressField:
    """Progress (m) at the centres of a raster's cells: ``dist_m[i, j]`` at x = x0 + (i + 0.5) cell,
    y = y0 + (j + 0.5) cell. Cells outside the valley within a few cells of it (and pockets the raster
    cannot reach from the entrance, if that close to a reached cell) take the progress of the nearest
    reached cell plus the way there, so that a point on a border has one; cells farther out are inf."""

    x0_m: float
    y0_m: float
    cell_m: float
    dist_m: FloatArray
    inside: BoolArray  # cells whose centre is inside the valley

    def _index(self, x_m: FloatArray, y_m: FloatArray) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]]:
        nx, ny = self.dist_m.shape
        i = np.clip(np.floor((x_m - self.x0_m) / self.cell_m).astype(np.intp), 0, nx - 1)
        j = np.clip(np.floor((y_m - self.y0_m) / self.cell_m).astype(np.intp), 0, ny - 1)
        return i, j

    def at(self, x_m: FloatArray, y_m: FloatArray) -> FloatArray:
        """Progress of points (the cell each falls in); inf beyond the raster and farther than a few cells
        from the valley (a vehicle past the valley's end, or out of it, has passed it)."""
        x, y = np.asarray(x_m, dtype=float), np.asarray(y_m, dtype=float)
        i, j = self._index(x, y)
        nx, ny = self.dist_m.shape
        x1, y1 = self.x0_m + nx * self.cell_m, self.y0_m + ny * self.cell_m
        on = (x >= self.x0_m) & (x < x1) & (y >= self.y0_m) & (y < y1)
        return np.where(on, self.dist_m[i, j], np.inf)

    def length_within(self, x_m: FloatArray, y_lo_m: FloatArray, y_hi_m: FloatArray, limit_m: float) -> FloatArray:
        """The length of each vertical piece (x, [y_lo, y_hi]) whose cells' progress is at most ``limit_m``."""
        x = np.asarray(x_m, dtype=float)
        nx, ny = self.dist_m.shape
        inside = self.dist_m <= limit_m
        # Per raster column, the length in the window from the raster's bottom to each cell's lower edge.
        cum = np.zeros((nx, ny + 1))
        cum[:, 1:] = np.cumsum(inside, axis=1) * self.cell_m
        i = np.clip(np.floor((x - self.x0_m) / self.cell_m).astype(np.intp), 0, nx - 1)

        def below(y: FloatArray) -> FloatArray:
            t = np.clip((np.asarray(y, dtype=float) - self.y0_m) / self.cell_m, 0.0, float(ny))
            j = np.minimum(np.floor(t).astype(np.intp), ny - 1)
            frac = (t - j) * self.cell_m
            return np.asarray(cum[i, j] + np.where(inside[i, j], frac, 0.0), dtype=float)

        return np.maximum(below(y_hi_m) - below(y_lo_m), 0.0)

    def max_between(self, x_from_m: float, x_to_m: float) -> float:
        """The largest progress of a cell inside the valley with its centre in [x_from, x_to]."""
        nx = self.dist_m.shape[0]
        xc = self.x0_m + (np.arange(nx) + 0.5) * self.cell_m
        sel = self.inside & ((xc >= x_from_m) & (xc <= x_to_m))[:, None]
        return float(self.dist_m[sel].max()) if sel.any() else 0.0


def _relax(dist: FloatArray, allowed: BoolArray, cell_m: float, sweeps: int) -> None:
    """Ways of up to ``sweeps`` cells over the 8-connected raster, in place, into ``allowed`` cells only:
    every allowed cell takes the smallest of its neighbours' progress plus the step (Bellman-Ford by whole
    arrays, a sweep per cell of the way)."""
    nx, ny = dist.shape
    diag = cell_m * math.sqrt(2.0)
    for _ in range(sweeps):
        before = dist.copy()
        for di, dj in _STEPS:
            w = diag if di and dj else cell_m
            src_i = slice(max(0, -di), nx - max(0, di))
            dst_i = slice(max(0, di), nx - max(0, -di))
            src_j = slice(max(0, -dj), ny - max(0, dj))
            dst_j = slice(max(0, dj), ny - max(0, -dj))
            cand = dist[src_i, src_j] + w
            target = dist[dst_i, dst_j]
            np.minimum(target, np.where(allowed[dst_i, dst_j], cand, np.inf), out=target)
        if np.array_equal(before, dist):
            return


def _dijkstra(dist: FloatArray, inside: BoolArray, cell_m: float) -> None:
    """Shortest ways from the cells with a finite ``dist`` through the ``inside`` cells, in place."""
    nx, ny = dist.shape
    flat = dist.reshape(-1)
    ok = inside.reshape(-1)
    diag = cell_m * math.sqrt(2.0)
    moves = [(di * ny + dj, di, dj, diag if di and dj else cell_m) for di, dj in _STEPS]
    heap = [(float(flat[k]), int(k)) for k in np.flatnonzero(np.isfinite(flat))]
    heapq.heapify(heap)
    done = np.zeros(flat.size, dtype=bool)
    while heap:
        d, k = heapq.heappop(heap)
        if done[k]:
            continue
        done[k] = True
        i, j = divmod(k, ny)
        for off, di, dj, w in moves:
            if not (0 <= i + di < nx and 0 <= j + dj < ny):
                continue
            m = k + off
            nd = d + w
            if ok[m] and nd < flat[m]:
                flat[m] = nd
                heapq.heappush(heap, (nd, m))


def progress_field(
    outline: FloatArray, entrance: tuple[tuple[float, float], tuple[float, float]], cell_m: float = PROGRESS_CELL_M
) -> ProgressField:
    """The progress field of the closed polygon ``outline`` from its ``entrance`` segment (the valley's
    start: its lower border's first point to its upper border's)."""
    pts = np.asarray(outline, dtype=float)
    pad = 2.0 * cell_m
    x0, y0 = float(pts[:, 0].min()) - pad, float(pts[:, 1].min()) - pad
    nx = math.ceil((float(pts[:, 0].max()) + pad - x0) / cell_m)
    ny = math.ceil((float(pts[:, 1].max()) + pad - y0) / cell_m)
    xc = x0 + (np.arange(nx) + 0.5) * cell_m
    yc = y0 + (np.arange(ny) + 0.5) * cell_m
    col, lo, hi = cross_sections(pts, xc)
    inside = np.zeros((nx, ny), dtype=bool)
    for c, a, b in zip(col.tolist(), lo.tolist(), hi.tolist(), strict=True):
        inside[c, (yc >= a) & (yc <= b)] = True
    # Sources: the inside cells within a cell of the entrance, at their distance to it.
    (ax, ay), (bx, by) = entrance
    gx, gy = np.meshgrid(xc, yc, indexing="ij")
    ex, ey = bx - ax, by - ay
    seg2 = ex * ex + ey * ey
    t = np.clip(((gx - ax) * ex + (gy - ay) * ey) / seg2, 0.0, 1.0) if seg2 > 0 else np.zeros_like(gx)
    to_entrance = np.hypot(gx - (ax + t * ex), gy - (ay + t * ey))
    dist = np.full((nx, ny), np.inf)
    source = inside & (to_entrance <= cell_m)
    if not source.any():  # an entrance narrower than a cell: its nearest inside cell
        near = np.where(inside, to_entrance, np.inf)
        source = near == near.min()
    dist[source] = to_entrance[source]
    _dijkstra(dist, inside, cell_m)
    # The cells along the borders (an interval of the valley's cross-section ends in a cell whose centre
    # may be outside) and inside cells the raster could not reach (a pocket narrower than a cell) take the
    # nearest reached cell's progress plus the way there; a reached cell keeps its way inside the valley.
    near = inside.copy()
    for _ in range(_FILL_CELLS):
        grown = near.copy()
        grown[1:, :] |= near[:-1, :]
        grown[:-1, :] |= near[1:, :]
        grown[:, 1:] |= near[:, :-1]
        grown[:, :-1] |= near[:, 1:]
        near = grown
    _relax(dist, near & ~np.isfinite(dist), cell_m, _FILL_CELLS)
    return ProgressField(x0, y0, cell_m, dist, inside)

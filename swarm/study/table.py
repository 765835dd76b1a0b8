"""A study's tables: one row per run (runs.csv, runs.parquet) and one per cell (summary.csv).

Rows are built from the runs' result.json in the study's own order (cell by cell, seed by seed), whatever order
the runs finished in, so the same study gives the same table. Building them is pure; writing is atomic.
"""

from __future__ import annotations

import csv
import io
import math
import os
import tempfile
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from swarm.io import results
from swarm.study import stats
from swarm.study.expand import RunSpec

NOT_FIGURES = frozenset({"mission_file"})  # a path, not a figure: it differs with the output directory
TIMINGS = frozenset({"wall_time_s"})  # what differs from one flight of a run to the next
Row = dict[str, Any]


def is_scalar(value: object) -> bool:
    return value is None or isinstance(value, bool | int | float | str)


def run_row(run: RunSpec, result: Mapping[str, Any]) -> Row:
    """A run's row: its cell, the cell's varied values (by dotted path), the seed, then every scalar figure of its
    result.json under its own name (lists and mappings, such as ``final_x`` or ``safety``, stay in the file)."""
    row: Row = {"cell": run.cell.id, **dict(run.cell.values), "seed": run.seed}
    for key, value in result.items():
        if key not in NOT_FIGURES and key not in row and is_scalar(value):
            row[key] = value
    return row


def columns(rows: Iterable[Mapping[str, Any]]) -> list[str]:
    """Every column of the rows, in the order first seen (the rows come in the study's order: a fixed order)."""
    out: dict[str, None] = {}
    for r in rows:
        out.update(dict.fromkeys(r))
    return list(out)


def _cell_text(value: object) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ("nan" if math.isnan(value) else str(value))
    return str(value)


def csv_text(cols: Sequence[str], rows: Iterable[Mapping[str, Any]]) -> str:
    """CSV with every float to its full precision (repr), nothing for a figure a run does not report."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        w.writerow([_cell_text(r.get(c)) for c in cols])
    return buf.getvalue()


def _arrow_column(values: list[Any]) -> Any:
    import pyarrow as pa

    try:
        return pa.array(values)
    except (pa.ArrowInvalid, pa.ArrowTypeError):  # mixed kinds (a choice of a number and a name): as text
        return pa.array([None if v is None else str(v) for v in values], type=pa.string())


def write_parquet(path: Path, cols: Sequence[str], rows: Sequence[Mapping[str, Any]]) -> None:
    """The table as Parquet (typed columns: pandas, Polars and DuckDB read it as it is), written atomically."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.table({c: _arrow_column([r.get(c) for r in rows]) for c in cols})
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    os.close(fd)
    try:
        pq.write_table(table, tmp)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def summary_rows(rows: Sequence[Mapping[str, Any]], varied: Sequence[str], figures: Sequence[str]) -> list[Row]:
    """One row per cell: its varied values, how many runs, each figure's mean, median, min, max and the 95 %
    interval of its mean, and the fraction of runs with a collision (Wilson interval)."""
    cells: dict[str, list[Mapping[str, Any]]] = {}
    for r in rows:
        cells.setdefault(str(r["cell"]), []).append(r)
    out: list[Row] = []
    for cell, mine in cells.items():
        s: Row = {"cell": cell, **{k: mine[0].get(k) for k in varied}, "runs": len(mine)}
        s["completed"] = sum(r.get("ended") == "completed" for r in mine)
        for f in figures:
            sp = stats.spread([_number(r.get(f)) for r in mine])
            for part in ("mean", "median", "min", "max", "ci95_lo", "ci95_hi"):
                s[f"{f}_{part}"] = None if sp is None else getattr(sp, part)
        known = [r["collisions"] for r in mine if isinstance(r.get("collisions"), int | float)]
        rate = stats.wilson(sum(c > 0 for c in known), len(known))
        s["collision_runs"] = None if rate is None else rate.hits
        s["collision_rate"] = None if rate is None else rate.fraction
        s["collision_rate_lo"] = None if rate is None else rate.lo
        s["collision_rate_hi"] = None if rate is None else rate.hi
        out.append(s)
    return out


def _number(value: object) -> float | None:
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    return float(value)


def write_tables(out: Path, rows: Sequence[Mapping[str, Any]], varied: Sequence[str], figures: Sequence[str]) -> None:
    """runs.csv, runs.parquet and summary.csv in ``out``."""
    cols = columns(rows) or ["cell", *varied, "seed"]
    results.write_atomic(out / "runs.csv", csv_text(cols, rows))
    write_parquet(out / "runs.parquet", cols, rows)
    summary = summary_rows(rows, varied, figures)
    results.write_atomic(out / "summary.csv", csv_text(columns(summary) or ["cell", *varied, "runs"], summary))

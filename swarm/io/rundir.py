"""Run directories: a fresh one per run, never two runs mixed in one.

`swarm sim` and `swarm run` write a run into a directory of its own. A default one is
``runs/<mission>-<YYYYmmdd-HHMMSS>/``, created exclusively (``-2``, ``-3``, ... when two runs start in the
same second), so it is unique. ``--out DIR`` may name a new or an empty directory; a run directory refuses
unless ``--force``, which empties it first; any other directory is left alone. A run directory is one that
holds :data:`MARKER` (written first into every run directory) or a ``result.json`` of ours.
"""

from __future__ import annotations

import datetime as dt
import json
import os
import re
import shutil
from pathlib import Path

MARKER = ".valley-swarm-run"
RUNS = Path("runs")
_ENGINES = ("sim", "mavlink")
_MAX_RESULT_BYTES = 64 * 1024 * 1024


class RunDirError(ValueError):
    """An output directory that cannot be used; the message names it and says why, on one line."""


def _slug(name: str) -> str:
    """A mission name as one safe path component (names are free text: '/', '..', spaces)."""
    slug = re.sub(r"[^A-Za-z0-9._-]+", "_", name).lstrip(".")[:80]
    return slug or "mission"


def is_run_dir(path: Path) -> bool:
    """Does ``path`` hold a run of ours (the marker, or a result.json that a run of ours wrote)?"""
    if (path / MARKER).is_file():
        return True
    result = path / "result.json"
    try:
        if not result.is_file() or result.stat().st_size > _MAX_RESULT_BYTES:
            return False
        data = json.loads(result.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(data, dict) and data.get("engine") in _ENGINES and "ended" in data and "mission" in data


def _mark(path: Path, flag: str) -> None:
    try:
        (path / MARKER).write_text("a valley-swarm run directory (swarm sim, swarm run)\n", encoding="utf-8")
    except OSError as exc:
        raise RunDirError(f"{flag} {path}: cannot write there: {exc.strerror or exc}") from None


def create_default(mission_name: str, now: dt.datetime | None = None, parent: Path = RUNS) -> Path:
    """A new run directory ``parent/<mission>-<time>[-k]``, created here (so no other run can take it)."""
    stamp = (now or dt.datetime.now()).strftime("%Y%m%d-%H%M%S")
    base = f"{_slug(mission_name)}-{stamp}"
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise RunDirError(f"{parent}: cannot make the runs directory: {exc.strerror or exc}") from None
    for k in range(1, 10_000):
        path = parent / (base if k == 1 else f"{base}-{k}")
        try:
            path.mkdir()
        except FileExistsError:
            continue
        except OSError as exc:
            raise RunDirError(f"{path}: cannot make the run directory: {exc.strerror or exc}") from None
        _mark(path, "run directory")
        return path
    raise RunDirError(f"{parent / base}: 10,000 runs of this name in one second")


def _empty(path: Path) -> None:
    for entry in os.scandir(path):
        if entry.is_dir(follow_symlinks=False):
            shutil.rmtree(entry.path)
        else:
            os.unlink(entry.path)  # a link is removed, never what it points to


def prepare(out: Path, force: bool, keep: tuple[Path, ...] = (), flag: str = "--out") -> Path:
    """Make ``out`` ready for a new run: create it, or take an empty directory, or (``force``) empty a run
    directory. ``keep`` are files the run still needs (its mission): a directory holding one is refused."""
    if out.is_symlink() and not out.exists():
        raise RunDirError(f"{flag} {out}: a dangling symbolic link")
    if out.exists() and not out.is_dir():
        raise RunDirError(f"{flag} {out}: exists and is not a directory")
    if out.is_dir():
        try:
            entries = [e.name for e in os.scandir(out)]
        except OSError as exc:
            raise RunDirError(f"{flag} {out}: cannot list it: {exc.strerror or exc}") from None
        if entries:
            if not is_run_dir(out):
                raise RunDirError(
                    f"{flag} {out}: not empty and not a run directory: choose a new or empty directory"
                    " (--force empties run directories only)"
                )
            if not force:
                raise RunDirError(f"{flag} {out}: holds a run already: give --force to replace it, or another --out")
            resolved = out.resolve()
            for needed in keep:
                if resolved in needed.resolve().parents:
                    raise RunDirError(f"{flag} {out}: holds {needed}, which this run needs: choose another --out")
            try:
                _empty(out)
            except OSError as exc:
                raise RunDirError(f"{flag} {out}: cannot empty it: {exc.strerror or exc}") from None
    else:
        try:
            out.mkdir(parents=True)
        except OSError as exc:
            raise RunDirError(f"{flag} {out}: cannot make the directory: {exc.strerror or exc}") from None
    _mark(out, flag)
    return out

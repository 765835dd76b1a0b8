"""swarm.io.rundir: unique default run directories, and --out that never mixes two runs."""

from __future__ import annotations

import datetime as dt
import json
from pathlib import Path

import pytest

from swarm.io import rundir

NOON = dt.datetime(2026, 12, 14, 12, 0, 0)


def test_default_directories_of_one_second_are_distinct(tmp_path: Path) -> None:
    made = [rundir.create_default("regular", NOON, tmp_path) for _ in range(3)]
    base = "regular-20261214-120000"
    assert [p.name for p in made] == [base, f"{base}-2", f"{base}-3"]
    assert all(rundir.is_run_dir(p) for p in made)


def test_a_mission_name_cannot_leave_the_runs_directory(tmp_path: Path) -> None:
    made = rundir.create_default("../../etc/x y", NOON, tmp_path / "runs")
    assert made.parent == tmp_path / "runs" and made.name == "_.._etc_x_y-20261214-120000"


def test_a_run_directory_is_known_by_its_marker_or_its_result(tmp_path: Path) -> None:
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "result.json").write_text(json.dumps({"engine": "sim", "ended": "completed", "mission": "m"}))
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "result.json").write_text(json.dumps({"engine": "something else", "ended": 1, "mission": 2}))
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / "result.json").write_text("not json")
    assert rundir.is_run_dir(tmp_path / "a")
    assert not rundir.is_run_dir(tmp_path / "b") and not rundir.is_run_dir(tmp_path / "c")


def test_prepare_makes_a_new_directory_and_takes_an_empty_one(tmp_path: Path) -> None:
    assert rundir.is_run_dir(rundir.prepare(tmp_path / "new" / "deep", force=False))
    (tmp_path / "empty").mkdir()
    assert rundir.is_run_dir(rundir.prepare(tmp_path / "empty", force=False))


def test_prepare_refuses_a_run_directory_unless_forced_and_then_empties_it(tmp_path: Path) -> None:
    out = rundir.prepare(tmp_path / "run", force=False)
    (out / "result.json").write_text("{}")
    (out / "logs").mkdir()
    (out / "logs" / "a.log").write_text("old")
    outside = tmp_path / "keep.txt"
    outside.write_text("mine")
    (out / "link").symlink_to(outside)
    with pytest.raises(rundir.RunDirError, match="holds a run already: give --force"):
        rundir.prepare(out, force=False)
    rundir.prepare(out, force=True)
    assert sorted(p.name for p in out.iterdir()) == [rundir.MARKER]
    assert outside.read_text() == "mine"  # a link is removed, not what it points to


def test_force_leaves_other_directories_and_needed_files_alone(tmp_path: Path) -> None:
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes").write_text("x")
    with pytest.raises(rundir.RunDirError, match="not empty and not a run directory"):
        rundir.prepare(tmp_path / "mine", force=True)
    out = rundir.prepare(tmp_path / "run", force=False)
    (out / "mission.yaml").write_text("m")
    with pytest.raises(rundir.RunDirError, match=r"holds .*mission.yaml, which this run needs"):
        rundir.prepare(out, force=True, keep=(out / "mission.yaml",))
    assert (out / "mission.yaml").exists()
    (tmp_path / "file").write_text("x")
    with pytest.raises(rundir.RunDirError, match=r"^--out .*file: exists and is not a directory$"):
        rundir.prepare(tmp_path / "file", force=True)

"""The pure parts of tools/faults.py (issue 10's fault study): seeds, rows, overrides, targets, tables."""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tools"))

import faults  # noqa: E402

from swarm.core import frames  # noqa: E402
from swarm.mission import loader as mission  # noqa: E402
from swarm.study import execute  # noqa: E402


def fake_run(seed: int = 1, row: str = "r", **kw: Any) -> dict[str, Any]:
    run: dict[str, Any] = {
        "mission": "m",
        "row": row,
        "seed": seed,
        "status": "ran",
        "ended": "completed",
        "collisions": 0,
        "min_separation": 1.1,
        "window_coverage": 1.0,
        "wall_time_s": 10.0,
        "safety_interventions": None,
        "safety_max_correction_m_s": None,
    }
    run.update(kw)
    return run


# -- seeds, missions, rows ------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "seeds"),
    [("1-5", [1, 2, 3, 4, 5]), ("1,3,7", [1, 3, 7]), ("4", [4]), ("1-3,7", [1, 2, 3, 7]), ("3,1-3", [3, 1, 2])],
)
def test_seeds_parse_ranges_and_lists(text: str, seeds: list[int]) -> None:
    assert faults.parse_seeds(text) == seeds


@pytest.mark.parametrize("text", ["", "a", "5-1", "1,,2", "-1", "1-", "1.5"])
def test_bad_seeds_are_refused(text: str) -> None:
    with pytest.raises(ValueError):
        faults.parse_seeds(text)


def test_missions_by_name_or_path(tmp_path: Path) -> None:
    d = ROOT / "missions"
    assert faults.mission_paths("regular,u_valley", d) == [d / "regular.yaml", d / "u_valley.yaml"]
    own = tmp_path / "mine.yaml"
    own.write_text("x")
    assert faults.mission_paths(str(own), d) == [own]
    with pytest.raises(ValueError):
        faults.mission_paths("no_such_mission", d)


def test_default_missions_exist() -> None:
    assert len(faults.mission_paths(",".join(faults.DEFAULT_MISSIONS), ROOT / "missions")) == 2


def test_only_selects_an_exact_name_alone_else_by_part() -> None:
    names = [r.name for r in faults.select_rows(faults.ROWS, ["none"])]
    assert names == ["none"]
    gps = [r.name for r in faults.select_rows(faults.ROWS, ["GPS"])]
    assert gps == ["GPS noise 0.5 m"]
    assert len(faults.select_rows(faults.ROWS, ["peer loss"])) >= 4
    assert faults.select_rows(faults.ROWS, None) == list(faults.ROWS)
    with pytest.raises(ValueError):
        faults.select_rows(faults.ROWS, ["nothing like it"])


def test_issue_rows_are_all_there() -> None:
    names = {r.name for r in faults.ROWS}
    assert len(names) == len(faults.ROWS)
    for part in ("wall clock 5x", "MAVLink loss 30 %", "GPS noise", "accel limit", "both cores busy", "field day"):
        assert any(part in n for n in names), part


def test_every_row_is_a_valid_swarm_run_command_line() -> None:
    from swarm import cli

    for r in faults.ROWS:
        cli.build_parser().parse_args(["run", "x.yaml", *r.args])


def test_repeats_follow_the_clock() -> None:
    seeds = [1, 2, 3, 4, 5]
    assert faults.seeds_for((), seeds) == seeds
    assert faults.seeds_for(("--peer-loss", "0.3"), seeds) == seeds
    assert faults.seeds_for(("--speedup", "5"), seeds) == [1, 2, 3]
    assert faults.seeds_for(("--speedup", "1", "--mavlink-delay", "0.1"), seeds) == [1]
    assert faults.seeds_for(("--speedup", "5"), [7, 9]) == [7, 9]
    assert faults.repeats(("--speedup", "1")) == "once"


def test_killed_uavs() -> None:
    assert faults.killed_uavs(("--kill-controller", "3@100")) == (3,)
    assert faults.killed_uavs(("--speedup", "5")) == ()


# -- overrides ------------------------------------------------------------------------------------------------


def test_deep_merge_merges_mappings_and_replaces_the_rest() -> None:
    base = {"faults": {"seed": 1, "wind": {"sigma_m_s": 0.1}}, "law": {"period_s": 0.5}, "uavs": [1, 2]}
    over = {"faults": {"wind": {"mean_east_m_s": 1.0}, "gps": {"sigma_m": 0.5}}, "uavs": [3], "vehicle": "x"}
    got = faults.deep_merge(base, over)
    assert got == {
        "faults": {"seed": 1, "wind": {"sigma_m_s": 0.1, "mean_east_m_s": 1.0}, "gps": {"sigma_m": 0.5}},
        "law": {"period_s": 0.5},
        "uavs": [3],
        "vehicle": "x",
    }
    assert base == {"faults": {"seed": 1, "wind": {"sigma_m_s": 0.1}}, "law": {"period_s": 0.5}, "uavs": [1, 2]}
    assert over["faults"] == {"wind": {"mean_east_m_s": 1.0}, "gps": {"sigma_m": 0.5}}
    # a mapping over a value, and a value over a mapping, replace
    assert faults.deep_merge({"v": "arducopter"}, {"v": {"preset": "arducopter"}}) == {"v": {"preset": "arducopter"}}
    assert faults.deep_merge({"v": {"preset": "a"}}, {"v": "b"}) == {"v": "b"}
    got["faults"]["wind"]["sigma_m_s"] = 9.0  # a copy, not the input's objects
    assert base["faults"]["wind"]["sigma_m_s"] == 0.1


@pytest.mark.parametrize("bearing_deg", [0.0, 90.0, 37.0, -120.0])
def test_wind_across_is_toward_plus_y_of_the_valley(bearing_deg: float) -> None:
    site = frames.Site(bearing_deg=bearing_deg)
    north, east = faults.wind_across_ned(site, 1.0)
    assert math.hypot(north, east) == pytest.approx(1.0)
    x, y = frames.ned_to_valley(site, north, east)
    assert float(x) == pytest.approx(0.0, abs=1e-12)
    assert float(y) == pytest.approx(1.0)


def test_wind_across_at_simple_bearings() -> None:
    # +x north: +y (90 degrees left) is west; +x east: +y is north
    assert faults.wind_across_ned(frames.Site(bearing_deg=0.0), 1.0) == pytest.approx((0.0, -1.0))
    assert faults.wind_across_ned(frames.Site(bearing_deg=90.0), 1.0) == pytest.approx((1.0, 0.0))


def test_row_override_carries_wind_and_seed() -> None:
    row = faults.Row("w", wind_across_m_s=1.0, gust_m_s=0.2, override={"faults": {"gps": {"sigma_m": 0.5}}})
    got = faults.row_override(row, frames.Site(bearing_deg=90.0), seed=4)
    assert got["faults"]["seed"] == 4
    assert got["faults"]["gps"] == {"sigma_m": 0.5}
    w = got["faults"]["wind"]
    assert (w["sigma_m_s"], w["mean_north_m_s"], w["mean_east_m_s"]) == pytest.approx((0.2, 1.0, 0.0))
    assert faults.row_override(faults.Row("plain", ("--wind", "0.1")), frames.Site(), 1) == {}


def test_field_day_row_has_it_all() -> None:
    (row,) = faults.select_rows(faults.ROWS, ["field day"])
    assert faults.flag_value(row.args, "--speedup") == "5"
    assert faults.killed_uavs(row.args) == (3,)
    over = faults.row_override(row, frames.Site(), 1)
    assert over["vehicle"] == {"velocity_loop": "arducopter"}
    assert over["faults"]["gps"] == {"sigma_m": 0.5}
    assert over["faults"]["wind"]["sigma_m_s"] == 0.2


def test_merged_mission_still_loads(tmp_path: Path) -> None:
    """A row whose override the loader accepts (wind) gives a mission whose wind is across the valley."""
    (row,) = faults.select_rows(faults.ROWS, ["steady wind"])
    m, path = faults.prepare(row, ROOT / "missions" / "regular.yaml", 3, tmp_path)
    assert path.parent == tmp_path
    assert m.fault_seed == 3 and m.wind is not None
    assert (m.wind.mean_north_m_s, m.wind.mean_east_m_s) == pytest.approx(faults.wind_across_ned(m.site, 1.0))
    assert m.name == mission.load(ROOT / "missions" / "regular.yaml").name


def test_absolute_secrets(tmp_path: Path) -> None:
    got = faults.absolute_secrets({"secrets": "keys.yaml", "a": 1}, tmp_path / "m.yaml")
    assert got == {"secrets": str((tmp_path / "keys.yaml").resolve()), "a": 1}
    assert faults.absolute_secrets({"a": 1}, tmp_path / "m.yaml") == {"a": 1}


# -- figures, targets, aggregation ----------------------------------------------------------------------------


def test_safety_figures_nested_dotted_per_uav_or_absent() -> None:
    assert set(faults.safety_figures({}).values()) == {None}
    nested = {"safety": {"interventions": {"1": 3, "2": 4}, "max_correction_m_s": [0.1, 0.7], "infeasible": 2}}
    got = faults.safety_figures(nested)
    assert (got["safety_interventions"], got["safety_max_correction_m_s"]) == (7.0, 0.7)
    assert (got["safety_infeasible"], got["safety_below_min_speed"]) == (2.0, None)
    dotted = faults.safety_figures({"safety.interventions": 5, "safety.max_correction_m_s": 0.25})
    assert (dotted["safety_interventions"], dotted["safety_max_correction_m_s"]) == (5.0, 0.25)


def test_safety_figures_of_the_filters_summary() -> None:
    from swarm.core import safety

    summary = safety.summary({1: safety.Tally(), 2: safety.Tally()}, True)
    got = faults.safety_figures({"safety": summary})  # result.json["safety"], as swarm sim writes it
    assert got["safety_interventions"] == 0.0 and got["safety_max_correction_m_s"] == 0.0


def test_shortfalls() -> None:
    assert faults.shortfalls(fake_run(), 1.0) == []
    assert faults.shortfalls(fake_run(min_separation=1.0), 1.0) == []  # >= R_p is enough
    assert faults.shortfalls(fake_run(window_coverage=0.99), 1.0) == []
    assert faults.shortfalls(fake_run(collisions=2), 1.0) == ["2 collisions"]
    assert faults.shortfalls(fake_run(min_separation=0.42), 1.0) == ["min separation 0.420 < 1"]
    assert faults.shortfalls(fake_run(window_coverage=0.95), 1.0) == ["coverage 95.00 %"]
    assert faults.shortfalls(fake_run(ended="failed: x"), 1.0) == ["ended failed: x"]
    none = fake_run(collisions=None, min_separation=None, window_coverage=None, ended="failed: y")
    assert len(faults.shortfalls(none, 1.0)) == 4
    assert faults.shortfalls(fake_run(status="not available yet: e"), 1.0) == ["not available yet: e"]


def test_spread() -> None:
    assert faults.spread([3, 1, 2, None]) == (1.0, 2.0, 3.0)
    assert faults.spread([1, 2]) == (1.0, 1.5, 2.0)
    assert faults.spread([None]) is None
    assert faults.spread([]) is None


def test_aggregate_all_met() -> None:
    runs = [fake_run(s, min_separation=1.0 + s / 10) for s in (1, 2, 3)] + [fake_run(1, row="other", collisions=5)]
    agg = faults.aggregate(runs, "r", "m", 1.0)
    assert agg["runs"] == 3 and agg["seeds"] == [1, 2, 3]
    assert agg["collisions"] == (0.0, 0.0, 0.0)
    assert agg["min_separation"] == pytest.approx((1.1, 1.2, 1.3))
    assert agg["target_met"] is True and agg["target"] == "yes" and agg["failed_seeds"] == []


def test_aggregate_names_the_failed_runs() -> None:
    runs = [fake_run(1), fake_run(2, collisions=3, min_separation=0.3), fake_run(3, window_coverage=0.9)]
    agg = faults.aggregate(runs, "r", "m", 1.0)
    assert agg["target_met"] is False
    assert agg["failed_seeds"] == [2, 3]
    assert agg["target"] == "no (seed 2: 3 collisions, min separation 0.300 < 1; seed 3: coverage 90.00 %)"
    assert agg["collisions"] == (0.0, 0.0, 3.0)


def test_aggregate_not_available_and_not_run() -> None:
    runs = [fake_run(s, status="not available yet: <mission>: vehicle: unknown key") for s in (1, 2)]
    agg = faults.aggregate(runs, "r", "m", 1.0)
    assert agg["runs"] == 0 and agg["collisions"] is None
    assert agg["target_met"] is False and agg["target"].startswith("not available yet: ")
    assert faults.aggregate([], "r", "m", 1.0)["target"] == "not run"


def test_tables() -> None:
    runs = [fake_run(1), fake_run(2, collisions=2, min_separation=0.5)]
    aggs = [faults.aggregate(runs, "r", "m", 1.0)]
    text = faults.text_table("m", 1.0, aggs)
    assert "0 / 1 / 2" in text and "0.500 / 0.800 / 1.100" in text and "100.00 / 100.00 / 100.00" in text
    assert "no (seed 2:" in text
    md = faults.markdown_table("m", 1.0, aggs).splitlines()
    header = next(line for line in md if line.startswith("| row"))
    rule = md[md.index(header) + 1]
    body = md[md.index(header) + 2]
    assert header.count("|") == rule.count("|") == body.count("|") == 7
    assert body.startswith("| r | 2 | 0 / 1 / 2 |")


def test_run_line() -> None:
    assert "ok" in faults.run_line(fake_run(), 1.0)
    assert "MISSED: 2 collisions" in faults.run_line(fake_run(collisions=2), 1.0)
    assert faults.run_line(fake_run(status="not available yet: x"), 1.0).endswith("not available yet: x")


def test_bad_arguments_exit_2() -> None:
    assert faults.main(["--seeds", "5-1"]) == 2
    assert faults.main(["--mission", "no_such_mission"]) == 2
    assert faults.main(["--only", "nothing like it"]) == 2


def test_an_override_the_loader_refuses_names_the_mission(tmp_path: Path) -> None:
    row = faults.Row("x", override={"no_such_section": {"a": 1}})
    with pytest.raises(mission.MissionError, match=r"^regular\.yaml \+ the row's override: .*no_such_section"):
        faults.prepare(row, ROOT / "missions" / "regular.yaml", 1, tmp_path)
    assert not (tmp_path / "mission.yaml").exists()


def test_busy_processes_are_killed_when_the_block_ends(monkeypatch: pytest.MonkeyPatch) -> None:
    started: list[Any] = []
    real_popen = execute.subprocess.Popen

    def spy(*args: Any, **kw: Any) -> Any:
        p = real_popen(*args, **kw)
        started.append(p)
        return p

    monkeypatch.setattr(execute.subprocess, "Popen", spy)
    with pytest.raises(RuntimeError), faults.busy_cores(2, 30.0):
        assert len(started) == 2 and all(p.poll() is None for p in started)
        raise RuntimeError("the run failed")
    assert all(p.returncode is not None for p in started)  # killed and reaped, though the block raised

"""Study files and their expansion into runs: the loader's errors, the pure expansion, the summary's statistics."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from swarm.mission import loader as mission
from swarm.study import expand, stats, table
from swarm.study import loader as study
from tests.conftest import MISSIONS

HEAD = f"type: valley-sweep-study\nversion: 1\nname: t\nmission: {MISSIONS / 'regular.yaml'}\n"


def load(tmp_path: Path, body: str, head: str = HEAD) -> study.Study:
    path = tmp_path / "s.yaml"
    path.write_text(head + body)
    return study.load(path)


def error(tmp_path: Path, body: str, head: str = HEAD) -> str:
    with pytest.raises(study.StudyError) as exc:
        load(tmp_path, body, head)
    text = str(exc.value)
    assert text.startswith(f"{tmp_path / 's.yaml'}: ") and "\n" not in text
    return text


def test_the_issues_example_loads_as_written(tmp_path: Path) -> None:
    (tmp_path / "studies").mkdir()
    text = (
        "type: valley-sweep-study\nversion: 1\nname: rm-window\nmission: ../regular.yaml\nengine: sim\n"
        "seeds: [1, 2, 3]\ngrid:\n  law.repulsion_radius: [3.4, 3.45, 3.5, 3.6]\n  faults.peer.loss: [0.0, 0.3]\n"
    )
    (tmp_path / "regular.yaml").write_text((MISSIONS / "regular.yaml").read_text())
    path = tmp_path / "studies" / "rm.yaml"
    path.write_text(text)
    s = study.load(path)
    assert s.mission_path == tmp_path / "studies" / ".." / "regular.yaml"
    assert len(s.cells) == 8 and len(s.runs) == 24
    assert s.design.varied == ("law.repulsion_radius", "faults.peer.loss")
    assert s.cells[1].values == (("law.repulsion_radius", 3.4), ("faults.peer.loss", 0.3))
    assert s.runs[4].id == "cell-0001/seed-2"
    assert study.notes(s) and "faults.peer.loss" in study.notes(s)[0]


def test_every_shipped_study_loads() -> None:
    found = sorted((MISSIONS / "studies").glob("*.yaml"))
    assert found
    for path in found:
        study.load(path)


def test_seeds_from_count_and_list(tmp_path: Path) -> None:
    assert load(tmp_path, "seeds: {from: 4, count: 3}\n").seeds == (4, 5, 6)
    assert load(tmp_path, "seeds: [7, 1]\n").seeds == (7, 1)
    assert load(tmp_path, "").seeds == (0,)


@pytest.mark.parametrize(
    ("body", "names"),
    [
        ("seeds: [1, 1]\n", "seeds: expected a list of distinct whole numbers"),
        ("seeds: {from: 1}\n", "seeds.count: missing"),
        ("seeds: {from: 1, count: 0}\n", "seeds.count: expected a whole number from 1"),
        ("engine: slurm\n", "engine: expected one of 'sim', 'run'"),
        ("grid:\n  law.repulsion_radiuss: [3.5]\n", "grid.law.repulsion_radiuss[0]: the mission refuses it"),
        ("grid:\n  law.repulsion_radius: [3.5, 9]\n", "grid.law.repulsion_radius[1]: the mission refuses it"),
        ("grid:\n  law.repulsion_radius: 3.5\n", "grid.law.repulsion_radius: expected a list of the values"),
        ("grid:\n  law.spacing.x: [1]\n", "grid.law.spacing.x[0]: law.spacing.x: law.spacing is a single value"),
        ("grid:\n  faults.seed: [1]\n", "grid.faults.seed: expected no faults.seed"),
        ("set:\n  duration_s: -1\n", "set.duration_s: the mission refuses it"),
        ("random:\n  samples: 3\n  law.spacing: {uniform: [6, 5]}\n", "random.law.spacing.uniform: expected [lo, hi]"),
        ("random:\n  samples: 3\n  law.spacing: {gauss: [6, 5]}\n", "random.law.spacing.gauss: expected one of"),
        ("random:\n  samples: 3\n", "random: expected samples and at least one"),
        ("grid: {law.spacing: [5]}\nrandom: {samples: 2, law.spacing: {choice: [5]}}\n", "random: expected a grid or"),
        ("cases:\n  - {name: a}\n  - {name: a}\n", "cases[1].name: expected a name of its own"),
        ("cases:\n  - {name: a, set: {law.nope: 1}}\n", "cases[0] (a): the mission refuses it"),
        ("figures: [coverage, speed]\n", "figures[1]: expected one of"),
        ("jitter_m: -1\n", "jitter_m: expected metres >= 0"),
        ("sets: {}\n", "sets: unknown key"),
        ("set: {run.speedup: 5}\n", "run.speedup: run options need engine: run"),
        ("engine: run\nset: {run.kill_controller: 3}\n", "set.run.kill_controller: run.kill_controller: expected I@T"),
        ("engine: run\nset: {run.fly: 3}\n", "run.fly: unknown run option"),
        ("engine: run\nset: {run.cut_link: '3@100'}\n", "run.cut_link: expected I@T+D"),
        ("engine: run\nset: {run.speedup: 0}\n", "run.speedup: expected a speed-up > 0"),
        ("engine: run\nset: {faults.mavlink.delay_s: 0.1}\n", "need the wall clock (run.speedup)"),
        ("engine: run\nset: {vehicles: [a, b, c, d, e, f]}\n", "a study flies the stub"),
    ],
)
def test_bad_study_files_are_refused_naming_the_key(tmp_path: Path, body: str, names: str) -> None:
    assert names in error(tmp_path, body)


def test_a_bad_header_or_mission_is_refused(tmp_path: Path) -> None:
    assert "type: expected 'valley-sweep-study'" in error(tmp_path, "", HEAD.replace("-study", "-mission"))
    assert "version: expected 1" in error(tmp_path, "", HEAD.replace("version: 1", "version: 2"))
    assert "mission: " in error(tmp_path, "", HEAD.replace("regular.yaml", "nothere.yaml"))
    assert "not valid YAML" in error(tmp_path, "grid: [\n")


def test_a_cell_whose_values_do_not_go_together_is_named(tmp_path: Path) -> None:
    # r_m must stay below R_s: each value is fine alone, not together.
    text = error(tmp_path, "grid:\n  law.repulsion_radius: [3.5, 6.5]\n  law.sensing_radius: [7, 6]\n")
    assert "cell-0003 (law.repulsion_radius=6.5, law.sensing_radius=6)" in text
    assert "law.repulsion_radius: expected r_m below sensing_radius" in text


def test_cases_times_grid_and_their_columns(tmp_path: Path) -> None:
    s = load(
        tmp_path,
        "cases:\n  - {name: calm}\n  - {name: gusty, set: {faults.wind.sigma_m_s: 0.3}}\n"
        "grid: {law.spacing: [5, 5.5]}\nset: {duration_s: 20}\n",
    )
    assert s.design.varied == ("case", "faults.wind.sigma_m_s", "law.spacing")
    assert [c.values for c in s.cells] == [
        (("case", "calm"), ("faults.wind.sigma_m_s", None), ("law.spacing", 5)),
        (("case", "calm"), ("faults.wind.sigma_m_s", None), ("law.spacing", 5.5)),
        (("case", "gusty"), ("faults.wind.sigma_m_s", 0.3), ("law.spacing", 5)),
        (("case", "gusty"), ("faults.wind.sigma_m_s", 0.3), ("law.spacing", 5.5)),
    ]
    assert s.cells[2].overrides == (("duration_s", 20), ("faults.wind.sigma_m_s", 0.3), ("law.spacing", 5))


def test_random_samples_are_drawn_from_the_studys_seed() -> None:
    d = expand.Design(
        random=(
            ("law.spacing", expand.Distribution("uniform", (5.0, 6.0))),
            ("law.beams", expand.Distribution("integers", (4, 8))),
            ("x", expand.Distribution("choice", ("a", "b"))),
        ),
        samples=50,
    )
    a, b, c = expand.cells(d, 1), expand.cells(d, 1), expand.cells(d, 2)
    assert a == b and a != c and len(a) == 50
    spacing = [dict(cell.values)["law.spacing"] for cell in a]
    assert all(5.0 <= v <= 6.0 for v in spacing)
    assert {dict(cell.values)["law.beams"] for cell in a} <= set(range(4, 9))
    assert {dict(cell.values)["x"] for cell in a} == {"a", "b"}


def test_set_path_makes_sections_indexes_lists_and_leaves_its_input() -> None:
    base = {"law": {"spacing": 5}, "uavs": [{"x": 0}, {"x": 1}]}
    out = expand.set_path(base, "faults.peer.loss", 0.3)
    assert out["faults"] == {"peer": {"loss": 0.3}} and "faults" not in base
    assert expand.set_path(base, "uavs.1.x", 9)["uavs"][1] == {"x": 9} and base["uavs"][1] == {"x": 1}
    with pytest.raises(expand.OverrideError, match="uavs is a list of 2 items; '2' is not an index"):
        expand.set_path(base, "uavs.2.x", 0)
    with pytest.raises(expand.OverrideError, match=r"law\.spacing is a single value"):
        expand.set_path(base, "law.spacing.m", 0)


def test_jitter_follows_the_seed_alone_and_none_leaves_the_mission_as_it_is() -> None:
    data = mission.parse_yaml((MISSIONS / "regular.yaml").read_text(), "regular.yaml")
    assert isinstance(data, dict)
    assert expand.jittered(data, 3, 0.0, 0.0) == data
    a = expand.jittered(data, 3, 0.5, 0.1)
    assert a == expand.jittered(data, 3, 0.5, 0.1) and a != expand.jittered(data, 4, 0.5, 0.1)
    for moved, was in zip(a["uavs"], data["uavs"], strict=True):
        assert abs(moved["x"] - was["x"]) <= 0.5 and abs(moved["y"] - was["y"]) <= 0.5
        assert abs(moved["heading_rad"] - was["heading_rad"]) <= 0.1
    run = expand.RunSpec(expand.Cell(0, (), (("law.spacing", 5.5),)), 7)
    flown = expand.mission_data(data, run, 0.0, 0.0)
    assert flown["faults"] == {"seed": 7} and flown["law"]["spacing"] == 5.5 and flown["uavs"] == data["uavs"]
    mission.from_dict(flown, str(MISSIONS / "regular.yaml"))


def test_t_quantiles_and_the_wilson_interval() -> None:
    assert stats.t_975(1) == pytest.approx(12.7062)
    assert stats.t_975(30) == pytest.approx(2.0423)
    for dof, want in ((31, 2.0395), (40, 2.0211), (60, 2.0003), (120, 1.9799), (10_000, 1.9602)):
        assert stats.t_975(dof) == pytest.approx(want, abs=2e-4)
    # 0 of 10 and 10 of 10: the interval still has width; 5 of 10: symmetric about 0.5.
    none = stats.wilson(0, 10)
    assert none is not None and none.lo == 0.0 and none.hi == pytest.approx(0.2775, abs=1e-4)
    half = stats.wilson(5, 10)
    assert half is not None and half.lo == pytest.approx(0.2366, abs=1e-4) and half.lo + half.hi == pytest.approx(1)
    assert stats.wilson(0, 0) is None
    for runs in range(1, 60):
        for hits in (0, runs // 2, runs):
            rate = stats.wilson(hits, runs)
            assert rate is not None and 0.0 <= rate.lo <= rate.fraction <= rate.hi <= 1.0
    full = stats.wilson(5, 5)
    assert full is not None and full.hi == 1.0


def test_spread_of_a_cell() -> None:
    sp = stats.spread([1.0, 2.0, None, 3.0, math.nan, 4.0])
    assert sp is not None and (sp.count, sp.mean, sp.median, sp.min, sp.max) == (4, 2.5, 2.5, 1.0, 4.0)
    half = stats.t_975(3) * math.sqrt((1.5**2 + 0.5**2) * 2 / 3 / 4)
    assert (sp.ci95_lo, sp.ci95_hi) == pytest.approx((2.5 - half, 2.5 + half))
    one = stats.spread([2.0])
    assert one is not None and one.ci95_lo == one.ci95_hi == 2.0
    assert stats.spread([None]) is None


def test_rows_and_summary() -> None:
    cell = expand.Cell(0, (("law.spacing", 5),), (("law.spacing", 5),))
    rows = [
        table.run_row(expand.RunSpec(cell, s), {"ended": "completed", "collisions": c, "final_x": [1, 2], "x": None})
        for s, c in ((1, 0), (2, 3))
    ]
    assert rows[0] == {
        "cell": "cell-0000",
        "law.spacing": 5,
        "seed": 1,
        "ended": "completed",
        "collisions": 0,
        "x": None,
    }
    (s,) = table.summary_rows(rows, ["law.spacing"], ["collisions"])
    assert (s["runs"], s["completed"], s["collisions_mean"], s["collision_runs"], s["collision_rate"]) == (
        2,
        2,
        1.5,
        1,
        0.5,
    )
    assert table.csv_text(["seed", "x", "collisions"], rows) == "seed,x,collisions\n1,,0\n2,,3\n"


def test_run_options_are_study_keys(tmp_path: Path) -> None:
    s = load(
        tmp_path,
        "engine: run\nset: {faults.mavlink.delay_s: 0.1}\ncases:\n"
        "  - {name: a, set: {run.speedup: 5, run.kill_controller: '3@100', run.busy_cores: 2}}\n"
        "  - {name: b, set: {run.speedup: 2, run.cut_link: '3@100+5', run.timeout_s: 60}}\n",
    )
    a, b = (study.run_options(s.path, c.id, c.run_overrides) for c in s.cells)
    assert a == study.RunOptions(speedup=5.0, kill_controller=(3, 100.0), busy_cores=2)
    assert b == study.RunOptions(speedup=2.0, cut_link=(3, 100.0, 5.0), timeout_s=60.0)
    assert a.wall_clock and not study.RunOptions().wall_clock
    assert s.cells[0].mission_overrides == (("faults.mavlink.delay_s", 0.1),)


def test_a_generated_start_is_jittered_as_the_list_the_mission_makes_of_it(tmp_path: Path) -> None:
    s = load(tmp_path, "seeds: [1, 2]\njitter_m: 0.3\nset: {uavs: {count: 5}}\n")
    listed = study.listed_uavs(str(s.mission_path))
    one, two = (expand.mission_data(s.base, run, s.jitter_m, s.jitter_rad, listed) for run in s.runs)
    assert len(one["uavs"]) == len(two["uavs"]) == 5 and one["uavs"] != two["uavs"]
    made = mission.from_dict(expand.with_overrides(s.base, (("uavs", {"count": 5}),)), str(s.mission_path)).uavs
    for u, start in zip(one["uavs"], made, strict=True):
        assert 0 < abs(u["x"] - start.x_m) <= 0.3 and abs(u["y"] - start.y_m) <= 0.3
    assert mission.from_dict(one, str(s.mission_path)).n == 5

"""The progress field of a valley that turns back, and its coverage window (swarm/core/progress.py,
swarm/core/metrics.py's progress_window)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm.core import metrics
from swarm.core.geometry import Valley, polyline_from
from swarm.core.metrics import Task, Trajectory
from swarm.core.progress import progress_field

# The U of test_area_metrics: east between y = -10 and 10, round the hill's end at x = 60, back west
# between y = 20 and 40. The entrance is x = 0, y in [-10, 10].
HILL = [(0.0, 10.0), (60.0, 10.0), (60.0, 20.0), (0.0, 20.0)]
OUTER = [(0.0, -10.0), (80.0, -10.0), (80.0, 40.0), (0.0, 40.0)]
U = Valley(polyline_from(HILL), polyline_from(OUTER))
TASK = Task("u", U, coverage_radius_m=4.0, safety_radius_m=1.0, sensing_radius_m=7.0, coverage_from_x_m=0.0)


def test_progress_along_a_straight_leg_is_the_distance_from_the_entrance() -> None:
    field = metrics.valley_progress(U)
    x = np.array([5.5, 20.5, 40.5])
    got = field.at(x, np.zeros(3))
    # Cell centres, 1 m cells: exact along the raster's axis to within a cell.
    assert got == pytest.approx(x, abs=1.0)
    assert np.all(np.diff(got) > 0)


def test_progress_goes_round_the_bend_not_across_the_hill() -> None:
    field = metrics.valley_progress(U)
    first_leg = field.at(np.array([30.0]), np.array([5.0]))[0]
    way_back = field.at(np.array([30.0]), np.array([30.0]))[0]
    # Straight across the hill these are 25 m apart; inside the valley the way back is round x = 60.
    assert way_back - first_leg > 2 * (60.0 - 30.0) - 5.0
    # The farthest cell is the way back's west end.
    assert field.max_between(0.0, 80.0) == pytest.approx(field.at(np.array([0.5]), np.array([39.5]))[0], abs=1e-9)


def test_an_entrance_narrower_than_a_cell_still_has_a_source() -> None:
    outline = np.array([(0.0, 0.0), (10.0, 0.0), (10.0, 0.3), (0.0, 0.3)])
    field = progress_field(outline, ((0.0, 0.0), (0.0, 0.3)))
    assert np.isfinite(field.at(np.array([5.0]), np.array([0.15]))[0])


def sweep(until_s: float, gap_at_x: float | None = None) -> Trajectory:
    """Three UAVs across the U's first leg, flying east at 1 m/s until ``until_s``; all three fly along
    the hill for 20 m from ``gap_at_x``, leaving the leg's lower part uncovered there."""
    t = np.arange(0.0, until_s + 1e-9, 0.5)
    x = np.repeat(t[:, None], 3, axis=1) + 1.0
    y = np.tile(np.array([6.5, 0.0, -6.5]), (t.size, 1))
    if gap_at_x is not None:
        hole = (x[:, 1] >= gap_at_x) & (x[:, 1] < gap_at_x + 20.0)
        y[hole, :] = 7.0
    return Trajectory(t, x, y, np.zeros_like(x), np.ones_like(x))


def test_a_swarm_that_has_not_finished_is_measured_on_what_it_passed() -> None:
    traj = sweep(40.0)
    cov = metrics.mission_coverage(traj, TASK)
    assert cov.window is not None and cov.area is not None
    # The whole polygon is far from covered (the swarm is 41 m along a 190 m valley) ...
    assert cov.area.fraction < 0.4
    # ... but the ground up to its progress is (within the raster's cell and the R_a disks' round ends).
    assert cov.window.limit_m == pytest.approx(41.0, abs=1.0)
    assert cov.window.fraction > 0.97
    # The mission's coverage figure stays the whole polygon's; result.json has the window beside it.
    assert cov.fraction == cov.area.fraction
    res = metrics.evaluate(traj, TASK)
    assert res["coverage"] == cov.area.fraction and res["coverage_passed"] == cov.window.fraction


def test_a_gap_behind_the_swarm_still_counts() -> None:
    whole = metrics.evaluate(sweep(40.0), TASK)["coverage_passed"]
    holed = metrics.evaluate(sweep(40.0, gap_at_x=10.0), TASK)["coverage_passed"]
    assert isinstance(whole, float) and isinstance(holed, float)
    # On y = 7 for 20 m the three leave y in [-10, 3) uncovered for some 12 m (the disks' round ends take
    # the rest): about 150 m2 of the 840 m2 passed.
    assert whole - holed > 0.12


def test_the_window_is_the_whole_polygon_once_the_swarm_is_through() -> None:
    # Round the U and out west on the way back: every UAV is farther along than any cell east of x = 0.
    t = np.linspace(0.0, 1.0, 400)
    s = np.repeat(t[:, None] * 200.0, 3, axis=1)
    x = np.where(s < 70, s, np.where(s < 100, 70.0, 70.0 - (s - 100)))
    y = np.where(s < 70, 0.0, np.where(s < 100, s - 70, 30.0)) + np.array([6.0, 0.0, -6.0])
    x = np.minimum(x, 74.0)
    traj = Trajectory(t * 200.0, x, y, np.zeros_like(x), np.ones_like(x))
    cov = metrics.mission_coverage(traj, TASK)
    assert cov.window is not None and cov.area is not None
    assert cov.window.limit_m >= cov.window.full_m
    assert cov.window.fraction == cov.area.fraction
    res = metrics.evaluate(traj, TASK)
    assert res["coverage"] == res["coverage_passed"]


def test_uavs_out_of_the_window_do_not_end_it() -> None:
    traj = sweep(40.0)
    x = traj.x_m.copy()
    x[:, 2] = np.minimum(x[:, 2], 10.0)  # UAV 3 stopped at x = 10 (a pilot took it)
    stopped = Trajectory(traj.t_s, x, traj.y_m, traj.heading_rad, traj.speed_m_s)
    every = metrics.mission_coverage(stopped, TASK)
    controlled = metrics.mission_coverage(stopped, TASK, window_uavs=[0, 1])
    assert every.window is not None and controlled.window is not None
    assert every.window.limit_m == pytest.approx(11.0, abs=1.0)
    assert controlled.window.limit_m == pytest.approx(41.0, abs=1.0)
    assert math.isfinite(controlled.window.fraction)

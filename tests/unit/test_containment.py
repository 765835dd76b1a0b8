"""Back into the valley (swarm/core/containment.py): a crossing is told from a bend of the border, and the way
back leads across the crossed border again."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm.core import containment
from swarm.core.containment import Containment


def test_a_uav_inside_stays_inside() -> None:
    c = Containment()
    for x in range(10):
        c = containment.update(c, float(x), 2.0, [(float(x), 0.0), (float(x), 5.0)])
        assert not c.outside and containment.way_back_rad(c) is None
    assert len(c.lines) == 2
    assert c.lines[0][2:] == pytest.approx((0.0, 1.0)) and c.lines[1][2:] == pytest.approx((0.0, -1.0))


def test_across_the_border_and_back() -> None:
    c = containment.update(Containment(), 0.0, 0.5, [(0.0, 0.0)])  # 0.5 m above the border y = 0
    c = containment.update(c, 0.5, -0.3, [(0.5, 0.0)])  # a gust: 0.3 m below it, the border now above
    assert c.outside
    assert containment.way_back_rad(c) == pytest.approx(math.pi / 2)
    c = containment.update(c, 0.6, -0.1, [(0.6, 0.0)])  # on the way back
    assert c.outside
    c = containment.update(c, 0.7, 0.2, [(0.7, 0.0)])  # across it again
    assert not c.outside and containment.way_back_rad(c) is None


def test_past_the_tangent_line_of_a_pocket_is_not_outside() -> None:
    # The border y = -x^2 / 2 bends away: its tangent line at x = 0 is y = 0. A UAV at (1.0, -0.2) is past
    # that line but still above the border (whose nearest point lies below it).
    c = containment.update(Containment(), 0.0, 0.5, [(0.0, 0.0)])
    c = containment.update(c, 1.0, -0.2, [(1.0, -0.5)])
    assert not c.outside


def test_the_crossed_border_out_of_sight_keeps_the_way_back() -> None:
    c = containment.update(Containment(), 0.0, 0.5, [(0.0, 0.0)])
    c = containment.update(c, 0.0, -0.3, [(0.0, 0.0)])
    assert c.outside
    c = containment.update(c, 0.0, -0.2, [])
    assert c.outside and containment.way_back_rad(c) == pytest.approx(math.pi / 2)


def test_position_noise_neither_flips_a_uav_that_hugs_its_border_nor_hides_its_crossing() -> None:
    # The border y = 0; the fix is off by up to 0.5 m each step, the range sensor's reading (where the
    # border is from the UAV) is not. Flown along it 0.3 m inside, then across it and 2 m out, then back.
    rng = np.random.default_rng(7)
    c = Containment()
    true_y = [0.3] * 60 + [0.2, 0.1, 0.05, 0.02, -0.02, -0.06, -0.3, -1.0, -2.0, -1.0, -0.3, 0.2, 0.5]
    outside = []
    for k, y in enumerate(true_y):
        ex, ey = rng.uniform(-0.5, 0.5, size=2)
        x_believed, y_believed = 0.5 * k + ex, y + ey
        foot = (x_believed, y_believed - y)  # the border straight below (or above) the UAV, by the sensor
        c = containment.update(c, x_believed, y_believed, [foot])
        outside.append(c.outside)
        if c.outside:
            assert containment.way_back_rad(c) == pytest.approx(math.pi / 2)  # back in is +y
    assert outside == [y < 0.0 for y in true_y]


def test_the_normals_orient_the_barriers_of_a_uav_just_outside() -> None:
    # Seen from 2 cm outside, the direction from the foot to the UAV points out of the valley: the line
    # keeps the inward normal the border had.
    c = containment.update(Containment(), 0.0, 1.0, [(0.0, 0.0)])
    c = containment.update(c, 0.5, 0.02, [(0.5, 0.0)])
    c = containment.update(c, 1.0, -0.02, [(1.0, 0.0)])
    assert c.outside and c.lines[0][2:] == pytest.approx((0.0, 1.0))
    c = containment.update(c, 1.5, -0.5, [(1.5, 0.0)])
    assert c.outside and c.lines[0][2:] == pytest.approx((0.0, 1.0))


def test_a_stray_reading_beside_the_border_is_not_a_crossing() -> None:
    # UAV 6 of a field-day flight: a stale beam showed a "border" 3.8 m ahead; three steps on, the real border
    # below was matched to it (its normal pointing back along x), and the UAV, 4 m inside, took itself for out.
    c = containment.update(Containment(), 10.0, -2.0, [(10.0, -5.0), (13.8, -1.6)])
    for k in range(1, 6):
        x = 10.0 + 0.8 * k
        c = containment.update(c, x, -2.0, [(x, -5.0), (x, -5.0)])  # the ring shows the foot twice
        assert not c.outside
    assert all(line[2:] == pytest.approx((0.0, 1.0)) for line in c.lines)


def test_back_inside_once_the_crossed_border_is_seen_from_the_inside_anywhere_near() -> None:
    # UAV 5 of a field-day flight came back in within three steps, but the foot it saw then was matched to
    # the last step's point of that border, not to the one where it crossed: it stayed "outside" for good and
    # flew its way back, out through the other border.
    c = containment.update(Containment(), 0.0, 0.5, [(0.0, 0.0)])
    c = containment.update(c, 0.5, -0.3, [(0.5, 0.0)])
    assert c.outside
    c = containment.update(c, 1.0, -0.1, [(1.0, 0.0), (1.1, 0.0)])
    assert c.outside
    c = containment.update(c, 1.5, 0.3, [(1.5, 0.0), (1.6, 0.0)])
    assert not c.outside and containment.way_back_rad(c) is None


def test_a_crossed_border_out_of_sight_is_flown_back_to_for_a_while_only() -> None:
    c = containment.update(Containment(), 0.0, 0.5, [(0.0, 0.0)])
    c = containment.update(c, 0.0, -0.3, [(0.0, 0.0)], crossed_memory_steps=3)
    flags = []
    for _ in range(4):
        c = containment.update(c, 0.0, -0.2, [], crossed_memory_steps=3)
        flags.append(c.outside)
    assert flags == [True, True, False, False]


def test_a_border_crossed_while_the_ring_was_blind_is_still_told_apart() -> None:
    # The upper border y = 0 to the left of the main heading (+x), the UAV 0.6 m below it; two steps
    # without a ring (its messages lost), in which the wind carries it 0.5 m across; then the border is seen
    # below it: the upper border, seen from outside.
    c = containment.update(Containment(), 0.0, -0.6, [(0.0, 0.0)])
    c = containment.update(c, 1.0, -0.3, [])
    c = containment.update(c, 2.0, 0.0, [])
    assert not c.outside and c.barrier_lines == ((0.0, 0.0, 0.0, -1.0),)  # the filter keeps the last seen
    c = containment.update(c, 3.0, 0.5, [(3.0, 0.0)])
    assert c.outside and containment.way_back_rad(c) == pytest.approx(-math.pi / 2)


def test_a_border_missing_while_the_other_is_seen_is_kept_and_told_apart() -> None:
    # Between y = 2 (upper) and y = -2 (lower); the lower border's beams lost for a step while the upper
    # one's came, the UAV carried 0.3 m across it meanwhile.
    c = containment.update(Containment(), 0.0, -1.0, [(0.0, -2.0), (0.0, 2.0)])
    c = containment.update(c, 0.8, -1.6, [(0.8, 2.0)])
    assert not c.outside
    assert (0.0, -2.0, 0.0, 1.0) in c.barrier_lines  # the filter still keeps clear of it
    c = containment.update(c, 1.6, -2.3, [(1.6, -2.0), (1.6, 2.0)])
    assert c.outside and containment.way_back_rad(c) == pytest.approx(math.pi / 2)

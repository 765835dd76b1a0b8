"""Back into the valley (swarm/containment.py): a crossing is told from a bend of the border, and the way
back leads across the crossed border again."""

from __future__ import annotations

import math

import pytest

from swarm import containment
from swarm.containment import Containment


def test_a_uav_inside_stays_inside() -> None:
    c = Containment()
    for x in range(10):
        c = containment.update(c, float(x), 2.0, [(float(x), 0.0), (float(x), 5.0)])
        assert not c.outside and containment.way_back_rad(c) is None
    assert len(c.inside_lines) == 2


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

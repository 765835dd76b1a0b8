"""The baseline the paper argues against: a fixed-formation parallel-line sweep.

The straight-corridor sweep methods the paper cites ([20, 36, 37]) line the robots up across the
corridor's entrance and move them along parallel lines; the formation does not adapt to the width. Here
every UAV keeps the lane it starts in (its offset across the main heading) and flies straight on along
the main heading at a constant speed. It senses nothing and avoids nothing: where the valley narrows it
leaves the valley (a collision with the border), where it widens it leaves gaps. That is the behaviour
that motivates the paper, shown on the same valley and flown by the same engine and metrics.
"""

from __future__ import annotations

import numpy as np

from swarm.core.law import Command


def command(n: int, main_heading_rad: float, speed_m_s: float) -> Command:
    """Every UAV's command: along the main heading, at the formation's speed."""
    return Command(np.full(n, main_heading_rad), np.full(n, speed_m_s))

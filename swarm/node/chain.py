"""The chain: who this UAV is linked to, who has vanished, who has stopped cooperating.

The paper keeps a fixed chain, UAV i between i - 1 and i + 1. A UAV whose controller died would leave its
neighbours unlinked, so here the chain closes over whoever is out of the swarm: vanished (heard once, silent
too long) or released (its controller let go of its vehicle, swarm.mavlink.takeover). Each function takes what
it decides on, the time as a step or an age included; ``gone`` says of a UAV whether it is out of the swarm.

In lockstep every decision is counted in the steps the states are of, never in when they came: whether a
peer's state of this very step is in yet is a race, and a run must not depend on process timing.
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Iterable, Mapping

from swarm.core.law import Role


def vanished_by_steps(heard_steps: Collection[int], step: int, period_s: float, vanished_after_s: float) -> bool:
    """Lockstep: heard once, and its newest state of an earlier step is more than ``vanished_after_s`` old."""
    before = [s for s in heard_steps if s < step]
    if not before:
        return False  # never heard, or only this step's state so far: heard just now
    return (step - max(before)) * period_s > vanished_after_s


def vanished_by_age(age_s: float | None, vanished_after_s: float) -> bool:
    """Wall clock: heard once (``age_s`` since its newest state came; None if never), silent too long."""
    return age_s is not None and age_s > vanished_after_s


def released(first_released_step: int | None, step: int, lockstep: bool) -> bool:
    """Has a peer's controller let go of its vehicle (a state of ``first_released_step`` said so)? In lockstep from
    the step after: whether that state of this very step is in yet is a race."""
    if first_released_step is None:
        return False
    return not lockstep or first_released_step < step


def linked(uav: int, n: int, direction: int, gone: Callable[[int], bool]) -> int | None:
    """This UAV's chain neighbour on one side (``direction`` -1 or +1): UAV i -/+ 1, or, when that one is gone,
    the next one along the chain that is not, so the line closes again."""
    j = uav + direction
    while 1 <= j <= n:
        if not gone(j):
            return j
        j += direction
    return None


def links(uav: int, n: int, role: Role, gone: Callable[[int], bool]) -> tuple[int | None, int | None]:
    """Both chain neighbours (previous, next); the extreme UAVs follow their borders and have none."""
    if role is not Role.MIDDLE:
        return None, None
    return linked(uav, n, -1, gone), linked(uav, n, +1, gone)


def chain_neighbours(uav: int, n: int, role: Role, gone: Callable[[int], bool]) -> list[int]:
    return [j for j in links(uav, n, role, gone) if j is not None]


def waited_for(uav: int, n: int, role: Role, planned: bool, gone: Callable[[int], bool]) -> list[int]:
    """Whose state of a step the law waits for in lockstep: the chain neighbours, and with a plan every UAV that
    is not gone (their beacons carry the main heading and UAV n's border samples)."""
    if not planned:
        return chain_neighbours(uav, n, role, gone)
    return [j for j in range(1, n + 1) if j != uav and not gone(j)]


def all_in(arrived: Mapping[int, int], step: int, waited: Iterable[int]) -> bool:
    """Has the state of ``step`` (or a later one) arrived from every UAV waited for?"""
    return all(arrived.get(j, -1) >= step for j in waited)


def relinked(was: tuple[int | None, int | None], now: tuple[int | None, int | None], uav: int) -> bool:
    """Is a change of links news (the "relinked" event)? Every change is, but the first links of the paper's
    chain, UAV i between i - 1 and i + 1."""
    if now == was:
        return False
    return was != (None, None) or now != (uav - 1, uav + 1)

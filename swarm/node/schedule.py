"""The schedule: when a step is due, when the last report is answered again, how long to wait, and the
lockstep wait for the neighbours' states. Pure: the state (:class:`Schedule`) and the time go in, the next
state and the decision come out; the controller keeps the one and carries out the other.

Two clocks (the controller module's docstring): in lockstep the autopilot's ``time_boot_ms`` is the clock, and
a step is due when a new position (with distance sensors, the whole ring) of a new time arrives; on the wall
clock a hovering or flying controller answers each position report as it arrives, and the last one again when
no new one has come for 1.5 periods (the setpoint stream must not stop).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from swarm.node.bringup import PX4_STREAM_PERIOD_S, Phase

# Wall clock, hovering or flying: the share of a period after a report in which the controller sleeps.
QUIET_SHARE = 0.8
STALE_PERIODS = 1.5  # without a new report for this long, the last one is answered again
LATE_SHARE = 0.1  # an answer this share of a period after its report came is late (counted)
LONGEST_WAIT_S = 0.5  # the longest a controller waits for anything: it looks at the time at least this often
# The phases in which a wall-clock controller answers each position report as it comes.
ANSWERING = frozenset({Phase.HOVER, Phase.FLYING, Phase.RELEASED})


@dataclass(frozen=True)
class Pace:
    """How the run keeps time: lockstep, or the wall clock at a simulator's speed-up (1 in the field)."""

    lockstep: bool
    period_s: float  # the mission's T, autopilot seconds
    speedup: float = 1.0

    @property
    def wall_period_s(self) -> float:
        return self.period_s / self.speedup


@dataclass(frozen=True)
class Schedule:
    last_step_ms: int | None = None  # the telemetry time of the step last answered
    next_tick_s: float = 0.0  # wall clock: before this, nothing is due (without a new report)
    report_due_s: float | None = None  # wall clock, hovering or flying: the next report's arrival (last + T)
    woke_s: float | None = None  # when data woke us after the quiet part of the period
    timesync_due_s: float | None = None  # wall clock, flying: when to ask for the next TIMESYNC
    pending_ms: int | None = None  # a lockstep step waiting for the neighbours' states
    pending_deadline_s: float = 0.0  # ... until this instant at most


@dataclass(frozen=True)
class Answer:
    """Wall clock, flying: how a step's answer was timed (the "done" event's ticks, stale_ticks, late_ticks,
    answer_delay_us)."""

    stale: bool  # the last report again, no new one having come
    delay_s: float  # from when its report woke us to now (0 for a stale one)

    def late(self, pace: Pace) -> bool:
        # Answered more than a tenth of a period after it came: the autopilot flew the old setpoint that much
        # longer (a report later than due is the autopilot's lateness, not ours).
        return self.delay_s > LATE_SHARE * pace.wall_period_s


def due(
    s: Schedule, time_ms: int | None, now_s: float, phase: Phase, ring_ready: bool, pace: Pace
) -> tuple[Schedule, int | None, Answer | None]:
    """The telemetry time (ms) of a step to answer now, or None; ``time_ms`` is the newest position's, and
    ``ring_ready`` whether the ring of that time is whole where the step waits for it (lockstep)."""
    if time_ms is None:
        return s, None, None
    if pace.lockstep:
        if time_ms == s.last_step_ms or not ring_ready:
            return s, None, None
        return s, time_ms, None
    period = pace.wall_period_s
    if phase in ANSWERING:
        return report_due(s, time_ms, now_s, period, counted=phase is Phase.FLYING)
    if now_s < s.next_tick_s:
        return s, None, None
    if phase is Phase.STREAMING:
        period = min(period, PX4_STREAM_PERIOD_S / pace.speedup)
    return dataclasses.replace(s, next_tick_s=max(s.next_tick_s + period, now_s)), time_ms, None


def report_due(
    s: Schedule, time_ms: int, now_s: float, period_s: float, counted: bool
) -> tuple[Schedule, int | None, Answer | None]:
    """Wall clock, hovering or flying: answer each new position report at once, so the setpoint acts from the
    autopilot's next tick (as in model (3), the step's command from the step's position); a free-running tick
    would answer it up to a period late, at a phase of its own. Without a new report for 1.5 periods, the last
    known one is answered again (the setpoint stream must not stop). ``counted``: the answer's timing is told."""
    fresh = time_ms != s.last_step_ms
    if not fresh and now_s < s.next_tick_s:
        return s, None, None
    answer = None
    if counted:
        delay_s = now_s - (s.woke_s if s.woke_s is not None else now_s) if fresh else 0.0
        answer = Answer(not fresh, delay_s)
    if fresh:
        s = dataclasses.replace(
            s, report_due_s=now_s + period_s, woke_s=None, timesync_due_s=now_s + QUIET_SHARE * period_s
        )
    return dataclasses.replace(s, next_tick_s=now_s + STALE_PERIODS * period_s), time_ms, answer


def answered(s: Schedule, time_ms: int) -> Schedule:
    """The step of ``time_ms`` is being answered: the same report is not due again (but stale, on the wall clock)."""
    return dataclasses.replace(s, last_step_ms=time_ms)


@dataclass(frozen=True)
class Wait:
    """How long to wait before looking again."""

    timeout_s: float  # until the first deadline
    answering: bool  # wall clock, hovering or flying: each report is answered as it comes
    quiet_until_s: float | None  # ... and until this instant nothing needs the sockets watched


def wait(s: Schedule, now_s: float, phase: Phase, setpoints: bool, deadlines_s: tuple[float, ...], pace: Pace) -> Wait:
    """Sockets wake the controller when data comes; otherwise only a deadline does (a hundred controllers on two
    cores must not spin): ``deadlines_s`` (the heartbeat, a retry), the next tick where it sends setpoints
    (``setpoints``: the phase is one of its dialect's with setpoints; the others do not tick, and a next tick
    left in the past would spin), and a lockstep step's wait for its neighbours."""
    deadlines = [*deadlines_s, now_s + LONGEST_WAIT_S]
    if not pace.lockstep and setpoints:
        deadlines.append(s.next_tick_s)
    if s.pending_ms is not None:
        deadlines.append(s.pending_deadline_s)
    timeout_s = max(0.0, min(deadlines) - now_s)
    if pace.lockstep or phase not in ANSWERING:
        return Wait(timeout_s, False, None)
    # Until shortly before the next report is due the socket buffers hold what arrives (waking for each of a
    # burst's forty datagrams would cost a hundred controllers more CPU than the law does).
    quiet = None if s.report_due_s is None else s.report_due_s - (1 - QUIET_SHARE) * pace.wall_period_s
    return Wait(timeout_s, True, quiet)


def hold_for_neighbours(s: Schedule, time_ms: int, now_s: float, wait_s: float) -> Schedule:
    """Lockstep, flying: the step waits for the chain neighbours' states of the same step, ``wait_s`` at most."""
    return dataclasses.replace(s, pending_ms=time_ms, pending_deadline_s=now_s + wait_s)


def settle_pending(s: Schedule, now_s: float, neighbours_in: bool) -> tuple[Schedule, int | None, bool]:
    """A step waiting for its neighbours: answered now (their states are in, or its wait is over) or not yet;
    the telemetry time to answer, if now, and whether the wait ran out."""
    if s.pending_ms is None or not (neighbours_in or now_s >= s.pending_deadline_s):
        return s, None, False
    return dataclasses.replace(s, pending_ms=None), s.pending_ms, not neighbours_in


def drop_pending(s: Schedule) -> Schedule:
    """A step waiting for its neighbours is not answered after all (the vehicle was taken over)."""
    return dataclasses.replace(s, pending_ms=None)

"""A whole running stub: the world, its endpoints and its clock in one loop (one thread, one selector).

The command line runs one in the main thread; tests may run one on a thread of their own and stop it
with :meth:`Stub.request_stop`, which is safe from any thread and from a signal handler.
"""

from __future__ import annotations

import contextlib
import selectors
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from autopilot_stub.endpoints import EndpointConfig, Endpoints, VehicleUrls
from autopilot_stub.rc import RcSwitch
from autopilot_stub.truth import TruthLog
from autopilot_stub.world import Scheduler, World, WorldConfig
from swarm.core.wind import Wind
from swarm.mission.loader import Mission
from swarm.net.signing import timestamp_now

DEFAULT_LOCKSTEP_TIMEOUT_S = 1.0
# Lockstep: the pace of the bring-up (while no vehicle is lockstepped, or one is armed on the ground).
# 5x leaves a controller written for real time 2 s of wall time between arming and its takeoff before
# DISARM_DELAY (10 s) disarms the vehicle, and brings a swarm up in about 2 s.
DEFAULT_WARMUP_SPEEDUP = 5.0


@dataclass(frozen=True)
class StubConfig:
    vehicles: int
    endpoints: EndpointConfig = field(default_factory=EndpointConfig)
    lockstep: bool = False
    speedup: float | None = None  # default: 1 in real time, DEFAULT_WARMUP_SPEEDUP in lockstep
    lockstep_timeout_s: float = DEFAULT_LOCKSTEP_TIMEOUT_S
    params: dict[str, float] = field(default_factory=dict)
    truth: Path | None = None
    events: Path | None = None
    max_time_s: float | None = None  # stop after this much simulated time
    autopilot: str = "ardupilot"  # the vehicles' personality ("ardupilot", "px4")
    wind: Wind | None = None  # the world's wind (None: none)
    wind_seed: int = 0
    gps_seed: int | None = None  # the seed of the GPS noise; None: the mission's faults.seed
    signing_key: bytes | None = None  # MAVLink 2 signing on every link
    rc_switches: tuple[RcSwitch, ...] = ()  # the pilots' RC stand-in (autopilot_stub.rc)

    @property
    def pace(self) -> float:
        if self.speedup is not None:
            return self.speedup
        return DEFAULT_WARMUP_SPEEDUP if self.lockstep else 1.0


class Stub:
    def __init__(self, mission: Mission, config: StubConfig, clock: Callable[[], float] = time.monotonic) -> None:
        self.mission = mission
        self.config = config
        self.clock = clock
        self.truth = TruthLog(config.truth, config.events)
        self.truth.event(
            {
                "event": "start",
                "step": 0,
                "t_s": 0.0,
                "mission": mission.name,
                "mission_file": mission.path,
                "vehicles": config.vehicles,
                "period_s": mission.period_s,
                "lockstep": config.lockstep,
                "speedup": config.pace,
                "lockstep_timeout_s": config.lockstep_timeout_s,
                "params": config.params,
                "autopilot": config.autopilot,
                "wind": None if config.wind is None or not config.wind.active else vars(config.wind),
                "wind_seed": config.wind_seed,
                "gps_seed": mission.fault_seed if config.gps_seed is None else config.gps_seed,
                "velocity_loop": None if mission.vehicle is None else vars(mission.vehicle.velocity_loop),
                "gps": None if mission.gps is None else vars(mission.gps),
                "signing": config.signing_key is not None,  # never the key itself
                "rc_switches": [vars(r) for r in config.rc_switches],
            }
        )
        self.endpoints: Endpoints | None = None
        self.world = World(
            mission,
            WorldConfig(
                config.vehicles,
                dict(config.params),
                boot_unix_us=time.time_ns() // 1000,
                lockstep=config.lockstep,
                autopilot=config.autopilot,
                wind=config.wind,
                wind_seed=config.wind_seed,
                gps_seed=config.gps_seed,
                signing_key=config.signing_key,
                rc_switches=config.rc_switches,
            ),
            self._send,
            self.truth,
        )
        self.scheduler = Scheduler(
            self.world, lockstep=config.lockstep, speedup=config.pace, lockstep_timeout_s=config.lockstep_timeout_s
        )
        self._stop_reason: str | None = None
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self._closed = False
        self.ready = threading.Event()

    def _send(self, vehicle: int, link: int, frames: list[bytes]) -> None:
        if self.endpoints is not None:
            self.endpoints.send(vehicle, link, frames)

    def open(self) -> list[VehicleUrls]:
        """Bind every endpoint; raises endpoints.PortError (and closes everything) if one is taken."""
        ep = Endpoints(self.world, self.config.endpoints, self.clock)
        try:
            urls = ep.open()
        except BaseException:
            self.world.close("could not open the endpoints")
            raise
        ep.selector.register(self._wake_r, selectors.EVENT_READ, (self._drain_wake, 0))
        self.endpoints = ep
        return urls

    def _drain_wake(self) -> None:
        try:
            while self._wake_r.recv(4096):
                pass
        except (BlockingIOError, InterruptedError):
            pass

    def request_stop(self, reason: str) -> None:
        """Stop the loop at its next turn (thread- and signal-safe)."""
        if self._stop_reason is None:
            self._stop_reason = reason
        with contextlib.suppress(OSError):
            self._wake_w.send(b"x")

    def run(self) -> str:
        """Run until stopped or ``max_time_s``; returns why it ended (the events file says it too)."""
        ep = self.endpoints
        assert ep is not None, "open() first"
        limit_us = None if self.config.max_time_s is None else round(self.config.max_time_s * 1e6)
        last_expire = self.clock()
        self.ready.set()
        try:
            return self._loop(ep, limit_us, last_expire)
        except BaseException as exc:
            # Whatever stops the loop, the events log says so when close() writes its end.
            self._stop_reason = self._stop_reason or f"error: {type(exc).__name__}: {exc}"
            raise

    def _loop(self, ep: Endpoints, limit_us: int | None, last_expire: float) -> str:
        while self._stop_reason is None:
            wait = self.scheduler.run_due(self.clock())
            ep.flush()
            if self.truth.failed is not None:
                # Flying on unrecorded would lose the flight's record: stop, keeping what was written.
                self._stop_reason = f"the ground truth could not be written: {self.truth.failed}"
                break
            if limit_us is not None and self.world.now_us >= limit_us:
                self._stop_reason = f"max time {self.config.max_time_s:g} s"
                break
            now = self.clock()
            if now - last_expire > 1.0:
                ep.expire_peers()
                self.world.signing_time(timestamp_now())
                last_expire = now
            ep.poll(min(wait, 0.25))
            ep.flush()
        return self._stop_reason

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self.endpoints is not None:
            self.endpoints.close()
        self.world.close(self._stop_reason or "closed")
        self._wake_r.close()
        self._wake_w.close()

"""The two transports a controller is wired to, as protocols: its autopilot and its peers.

``Controller`` talks to nothing else. Each protocol has a real adapter (:class:`swarm.mavlink.link.MavLink` for
the autopilot, :class:`PeerSocket` here for the peers) and an in-memory one (``swarm.node.memory``), so that a
unit test runs a whole controller without a socket or a process.

What the peers receive is screened, counted and put through the seeded link faults in one place,
:class:`PeerEndpoint`, whichever way the datagrams travel: the in-memory peers are the UDP ones minus the socket.
"""

from __future__ import annotations

import socket
from collections.abc import Callable, Iterator, Sequence
from typing import Protocol

import numpy as np

from swarm.mavlink.link import Telemetry
from swarm.net import protocol
from swarm.net.faults import FaultyChannel, LinkFaults
from swarm.net.protocol import PeerState, StateFlags


class AutopilotTransport(Protocol):
    """The link to one autopilot: its telemetry cache, and the commands the controller sends it."""

    telemetry: Telemetry

    def fileno(self) -> int | None:
        """A descriptor to wait on for data, or None where the link must be polled (a serial port)."""
        ...

    def poll(self, now_s: float) -> int:
        """Take in what has arrived (into ``telemetry``, stamped ``now_s``); how many messages were ours."""
        ...

    def heartbeat(self) -> None: ...

    def timesync(self, now_s: float) -> int:
        """A TIMESYNC request stamped ``now_s``; its stamp (ns), which the answer carries back."""
        ...

    def param_read(self, name: str) -> None: ...

    def param_set(self, name: str, value: float) -> None: ...

    def request_interval(self, message_id: int, interval_s: float) -> None: ...

    def set_mode(self, custom_mode: int, custom_sub_mode: int = 0) -> None: ...

    def arm(self) -> None: ...

    def takeoff(self, altitude_m: float) -> None: ...

    def velocity(self, vel_ned_m_s: tuple[float, float, float], yaw_rad: float, time_boot_ms: int) -> None:
        """A velocity + yaw setpoint answering the telemetry of ``time_boot_ms``."""
        ...

    def flush_log(self) -> None:
        """Write out the telemetry log kept so far (a killed controller leaves what was flushed)."""
        ...


class PeerTransport(Protocol):
    """The states this UAV sends to and hears from every other UAV."""

    bad: dict[str, int]  # datagrams refused, by why (the "done" event's counts, result.json's rejected)
    arrived: dict[int, int]  # by sender, the newest step that really arrived (what a lockstep step waits for)
    screen: Callable[[PeerState], str | None] | None  # why a decoded state is refused before anything sees it

    def fileno(self) -> int | None:
        """A descriptor to wait on for data, or None where there is none (in memory)."""
        ...

    def send(self, state: PeerState) -> None: ...

    def receive(self, now_s: float) -> list[tuple[PeerState, float]]:
        """The states taken now, each with the time it counts as received."""
        ...

    def fault_counts(self) -> dict[str, int]: ...

    def close(self) -> None: ...


class PeerEndpoint:
    """Peer states over some datagram carrier: encode and send, decode, screen and fault what arrives.

    With ``faults``, what arrives passes through a seeded :class:`~swarm.net.faults.FaultyChannel` per sender
    before the controller sees it; ``arrived`` still records every state that really arrived (by sender,
    its newest step), which is what a lockstep controller waits for. In lockstep (``lockstep``) a state's
    delay counts from the step it was sent at (its sender's stamp, simulated time) and its burst slot is that
    step, not from when it happened to reach the carrier: the same seed then gives the same faults however
    the processes are scheduled. A subclass carries the datagrams (``_send_datagram``, ``_datagrams``).
    """

    def __init__(
        self,
        key: bytes | None,
        faults: LinkFaults | None = None,
        seed: int = 0,
        own: int = 0,
        lockstep: bool = False,
    ) -> None:
        self.lockstep = lockstep
        self.key = key
        self.bad: dict[str, int] = {}
        self.faults = faults if faults is not None and faults.active else None
        self.seed, self.own = seed, own
        self.channels: dict[int, FaultyChannel] = {}
        self.arrived: dict[int, int] = {}
        # Why a decoded state is refused before anything sees it (None: taken); the controller's stamp window.
        self.screen: Callable[[PeerState], str | None] | None = None

    def _send_datagram(self, data: bytes) -> None:
        raise NotImplementedError

    def _datagrams(self) -> Iterator[bytes]:
        """What has arrived, oldest first, until nothing more is waiting."""
        raise NotImplementedError

    def fileno(self) -> int | None:
        return None

    def send(self, state: PeerState) -> None:
        self._send_datagram(state.to_bytes(self.key))

    def receive(self, now_s: float) -> list[tuple[PeerState, float]]:
        """What the controller gets now (``now_s`` on the clock the faults' delays are counted in), each
        state with the time it counts as received: ``now_s``; in lockstep the simulated time it was due
        (sent, plus its fault delay), so that its age does not depend on when the process got to it."""
        out: list[tuple[PeerState, float]] = []
        for data in self._datagrams():
            try:
                msg = protocol.decode(data, self.key)
            except protocol.DecodeError as exc:
                self.bad[exc.reason] = self.bad.get(exc.reason, 0) + 1
                continue
            refused = None if self.screen is None else self.screen(msg)
            if refused is not None:  # before ``arrived``: a stamp far ahead must not count as every step's state
                self.bad[refused] = self.bad.get(refused, 0) + 1
                continue
            self.arrived[msg.sender] = max(self.arrived.get(msg.sender, -1), msg.step)
            # Faults strike the flight: from the sender's first state flying the law. Its bring-up lasts as
            # long as the wall clock makes it, and faults drawn from the first message on would fall on
            # different steps of the flight in two runs of one seed.
            if self.faults is None or not (msg.flags & StateFlags.FLYING_LAW or msg.sender in self.channels):
                out.append((msg, min(msg.time_s, now_s) if self.lockstep else now_s))
                continue
            channel = self.channels.get(msg.sender)
            if channel is None:
                # One generator per (receiver, sender) link: the same seed gives the same faults.
                rng = np.random.default_rng([self.seed, self.own, msg.sender])
                channel = self.channels[msg.sender] = FaultyChannel(self.faults, rng)
            if self.lockstep:
                channel.push(data, msg.time_s, slot=msg.step)
            else:
                channel.push(data, now_s)
        for channel in self.channels.values():
            for due_s, d in channel.pop_due_timed(now_s):
                out.append((protocol.decode(d, self.key), due_s if self.lockstep else now_s))
        return out

    def fault_counts(self) -> dict[str, int]:
        total: dict[str, int] = {}
        for channel in self.channels.values():
            for k, v in channel.counts.items():
                total[f"fault_{k}"] = total.get(f"fault_{k}", 0) + v
        return total

    def close(self) -> None:
        pass


class PeerSocket(PeerEndpoint):
    """The UDP adapter for peer states: a bound socket, each state sent to every peer's address."""

    def __init__(
        self,
        bind: tuple[str, int],
        peers: Sequence[tuple[str, int]],
        key: bytes | None,
        faults: LinkFaults | None = None,
        seed: int = 0,
        own: int = 0,
        lockstep: bool = False,
    ) -> None:
        super().__init__(key, faults=faults, seed=seed, own=own, lockstep=lockstep)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(bind)
        self.sock.setblocking(False)
        self.peers = list(peers)

    def fileno(self) -> int | None:
        return self.sock.fileno()

    def _send_datagram(self, data: bytes) -> None:
        for addr in self.peers:
            try:
                self.sock.sendto(data, addr)
            except OSError:
                self.bad["send"] = self.bad.get("send", 0) + 1

    def _datagrams(self) -> Iterator[bytes]:
        while True:
            try:
                data, _ = self.sock.recvfrom(protocol.MAX_DATAGRAM + 1)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                self.bad["recv"] = self.bad.get("recv", 0) + 1
                return
            yield data

    def close(self) -> None:
        self.sock.close()

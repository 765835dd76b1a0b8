"""The sockets: one MAVLink endpoint per vehicle, all on one selector, thin around :class:`World`.

Per vehicle i (0-based, system id i+1, component 1):

- UDP (default): a socket bound to ``bind:base_port+i``; it answers whatever address sends to it (a
  client uses ``udpout:HOST:PORT``) and keeps streaming to every address it has heard a good MAVLink
  message from within ``PEER_TIMEOUT_S`` (at most ``MAX_PEERS``; the least recently heard goes first);
- ``--tcp``: a TCP server on ``bind:base_port+i`` instead (``tcp:HOST:PORT``), any number of clients;
- ``--udp-out-base-port Q``: the vehicle also sends first, from its UDP socket, to ``out_host:Q+i``,
  where a client listens (``udpin:HOST:Q+i``, MAVSDK ``udpin://0.0.0.0:Q+i``);
- ``--gcs-base-port G``: the same towards ``gcs_host:G+i``, for a ground station beside the controller.

Each address or connection is a *link* with its own telemetry rates (SET_MESSAGE_INTERVAL applies to
the link it came on, as ArduPilot's channels). Frames for one link are packed into datagrams of at
most ``MAX_DATAGRAM`` bytes (MAVSDK reads 2 KB at a time; Ethernet carries 1472 unfragmented).
"""

from __future__ import annotations

import contextlib
import errno
import selectors
import socket
from collections.abc import Callable
from dataclasses import dataclass

from autopilot_stub.world import World

MAX_DATAGRAM = 1400
PEER_TIMEOUT_S = 30.0
MAX_PEERS = 8
MAX_TCP_BACKLOG = 1 << 22  # bytes queued for a slow TCP client before it is dropped
RECV_BATCH = 256  # datagrams read from one socket before the others get a turn


class PortError(OSError):
    """A port the stub needs is taken (or cannot be bound)."""


@dataclass(frozen=True)
class EndpointConfig:
    bind_host: str = "127.0.0.1"
    base_port: int = 14560  # 0: let the system choose (tests)
    tcp: bool = False
    udp_out_base_port: int | None = None
    out_host: str = "127.0.0.1"
    gcs_base_port: int | None = None
    gcs_host: str = "127.0.0.1"


@dataclass
class _Peer:
    link: int
    address: tuple[str, int]
    heard_s: float
    fixed: bool  # an output we were told to send to: never expires


@dataclass
class _Tcp:
    link: int
    vehicle: int
    sock: socket.socket
    pending: bytearray


@dataclass(frozen=True)
class VehicleUrls:
    sysid: int
    url: str  # what a client passes to pymavlink's mavlink_connection
    out: str | None  # the udpin URL of the --udp-out-base-port output
    gcs: str | None


def _client_host(host: str) -> str:
    return "127.0.0.1" if host in ("", "0.0.0.0") else host


class Endpoints:
    def __init__(self, world: World, config: EndpointConfig, clock: Callable[[], float]) -> None:
        self.world = world
        self.config = config
        self.clock = clock
        self.selector = selectors.DefaultSelector()
        self.udp: list[socket.socket | None] = []
        self.listeners: list[socket.socket] = []
        self.peers: list[dict[tuple[str, int], _Peer]] = []
        self.tcp: dict[int, _Tcp] = {}
        self.by_link: dict[int, tuple[int, _Peer | _Tcp]] = {}
        self.queued: dict[int, list[bytes]] = {}
        self._next_link = 1
        self.urls: list[VehicleUrls] = []
        self.counters = world.counters

    # -- setup -----------------------------------------------------------------------------------

    def _link_id(self) -> int:
        link = self._next_link
        self._next_link += 1
        return link

    def _bind(self, kind: int, vehicle: int) -> socket.socket:
        cfg = self.config
        port = cfg.base_port + vehicle if cfg.base_port else 0
        sock = socket.socket(socket.AF_INET, kind)
        try:
            if kind == socket.SOCK_STREAM:
                # TIME_WAIT only: two listeners still cannot share a port on Linux with this.
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            sock.bind((cfg.bind_host, port))
            if kind == socket.SOCK_STREAM:
                sock.listen(8)
        except OSError as exc:
            sock.close()
            what = "TCP" if kind == socket.SOCK_STREAM else "UDP"
            hint = " (taken: another stub, SITL or a pymavlink listener? choose --base-port)"
            raise PortError(
                exc.errno or errno.EADDRINUSE,
                f"cannot bind {what} {cfg.bind_host}:{port} for vehicle {vehicle + 1}: "
                f"{exc.strerror or exc}{hint if exc.errno == errno.EADDRINUSE else ''}",
            ) from None
        sock.setblocking(False)
        return sock

    def open(self) -> list[VehicleUrls]:
        """Bind every vehicle's sockets (all or none) and register the fixed outputs."""
        cfg = self.config
        try:
            for i in range(self.world.n):
                self.peers.append({})
                need_udp = not cfg.tcp or cfg.udp_out_base_port is not None or cfg.gcs_base_port is not None
                udp = self._bind(socket.SOCK_DGRAM, i) if need_udp and not cfg.tcp else None
                if cfg.tcp:
                    lst = self._bind(socket.SOCK_STREAM, i)
                    self.listeners.append(lst)
                    self.selector.register(lst, selectors.EVENT_READ, ("accept", i))
                    port = lst.getsockname()[1]
                    url = f"tcp:{_client_host(cfg.bind_host)}:{port}"
                    if need_udp:  # the UDP outputs still need a socket of their own
                        udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                        udp.bind((cfg.bind_host, 0))
                        udp.setblocking(False)
                else:
                    assert udp is not None
                    url = f"udpout:{_client_host(cfg.bind_host)}:{udp.getsockname()[1]}"
                self.udp.append(udp)
                if udp is not None:
                    self.selector.register(udp, selectors.EVENT_READ, ("udp", i))
                out = gcs = None
                if cfg.udp_out_base_port is not None:
                    address = (cfg.out_host, cfg.udp_out_base_port + i)
                    self._fixed_peer(i, address)
                    out = f"udpin:{address[0]}:{address[1]}"
                if cfg.gcs_base_port is not None:
                    address = (cfg.gcs_host, cfg.gcs_base_port + i)
                    self._fixed_peer(i, address)
                    gcs = f"udpin:{address[0]}:{address[1]}"
                self.urls.append(VehicleUrls(i + 1, url, out, gcs))
        except BaseException:
            self.close()
            raise
        return self.urls

    def _fixed_peer(self, vehicle: int, address: tuple[str, int]) -> None:
        peer = _Peer(self._link_id(), address, self.clock(), fixed=True)
        self.peers[vehicle][address] = peer
        self.by_link[peer.link] = (vehicle, peer)
        self.world.open_link(vehicle, peer.link)

    def close(self) -> None:
        self.flush()
        for key in list(self.selector.get_map().values()):
            self.selector.unregister(key.fileobj)
        for s in [*self.udp, *self.listeners, *(c.sock for c in self.tcp.values())]:
            if s is not None:
                s.close()
        self.udp, self.listeners, self.tcp = [], [], {}
        self.selector.close()

    # -- the world's output ----------------------------------------------------------------------

    def send(self, vehicle: int, link: int, frames: list[bytes]) -> None:
        """The world's send callback: queue frames for one link (sent by :meth:`flush`)."""
        q = self.queued.get(link)
        if q is None:
            self.queued[link] = list(frames)
        else:
            q.extend(frames)

    def flush(self) -> None:
        queued, self.queued = self.queued, {}
        for link, frames in queued.items():
            entry = self.by_link.get(link)
            if entry is None:
                continue
            vehicle, peer = entry
            if isinstance(peer, _Tcp):
                peer.pending.extend(b"".join(frames))
                self._tcp_write(peer)
                continue
            sock = self.udp[vehicle]
            if sock is None:
                continue
            for datagram in _datagrams(frames):
                try:
                    sock.sendto(datagram, peer.address)
                    self.counters["tx_datagrams"] += 1
                except BlockingIOError:
                    self.counters["tx_dropped"] += 1
                except OSError:
                    self.counters["tx_errors"] += 1

    def _tcp_write(self, conn: _Tcp) -> None:
        if conn.pending:
            try:
                sent = conn.sock.send(conn.pending)
                del conn.pending[:sent]
            except BlockingIOError:
                pass
            except OSError:
                self._tcp_close(conn)
                return
        if len(conn.pending) > MAX_TCP_BACKLOG:
            self.counters["tcp_slow_dropped"] += 1
            self._tcp_close(conn)
            return
        events = selectors.EVENT_READ | (selectors.EVENT_WRITE if conn.pending else 0)
        with contextlib.suppress(KeyError, ValueError):
            self.selector.modify(conn.sock, events, ("tcp", conn.link))

    def _tcp_close(self, conn: _Tcp) -> None:
        self.tcp.pop(conn.link, None)
        self.by_link.pop(conn.link, None)
        self.world.close_link(conn.vehicle, conn.link)
        self.world.forget_decoder(("tcp", conn.link))
        with contextlib.suppress(KeyError, ValueError):
            self.selector.unregister(conn.sock)
        conn.sock.close()

    # -- input -----------------------------------------------------------------------------------

    def poll(self, timeout_s: float) -> None:
        """Wait up to ``timeout_s`` for input and hand all of it to the world."""
        for key, events in self.selector.select(max(0.0, timeout_s)):
            kind, ident = key.data
            if kind == "udp":
                self._read_udp(ident, key.fileobj)  # type: ignore[arg-type]
            elif kind == "accept":
                self._accept(ident, key.fileobj)  # type: ignore[arg-type]
            elif kind == "tcp":
                conn = self.tcp.get(ident)
                if conn is None:
                    continue
                if events & selectors.EVENT_READ:
                    self._read_tcp(conn)
                if events & selectors.EVENT_WRITE and conn.link in self.tcp:
                    self._tcp_write(conn)
            elif callable(kind):
                kind()

    def _read_udp(self, vehicle: int, sock: socket.socket) -> None:
        peers = self.peers[vehicle]
        now = self.clock()
        key = ("udp", vehicle)
        for _ in range(RECV_BATCH):
            try:
                data, address = sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                self.counters["rx_errors"] += 1
                return
            self.counters["rx_datagrams"] += 1
            address = (address[0], address[1])
            peer = peers.get(address)
            if peer is not None:
                if self.world.receive(
                    vehicle, peer.link, data, decoder=("udp", vehicle), datagram=True, new_link=False
                ):
                    peer.heard_s = now
                continue
            link = self._link_id()
            if self.world.receive(vehicle, link, data, decoder=key, datagram=True, new_link=True):
                self._add_peer(vehicle, _Peer(link, address, now, fixed=False))

    def _add_peer(self, vehicle: int, peer: _Peer) -> None:
        peers = self.peers[vehicle]
        learned = [p for p in peers.values() if not p.fixed]
        if len(learned) >= MAX_PEERS:
            oldest = min(learned, key=lambda p: p.heard_s)
            self._drop_peer(vehicle, oldest)
            self.counters["peers_evicted"] += 1
        peers[peer.address] = peer
        self.by_link[peer.link] = (vehicle, peer)

    def _drop_peer(self, vehicle: int, peer: _Peer) -> None:
        self.peers[vehicle].pop(peer.address, None)
        self.by_link.pop(peer.link, None)
        self.world.close_link(vehicle, peer.link)

    def expire_peers(self) -> None:
        """Stop streaming to UDP peers silent for PEER_TIMEOUT_S (call now and then)."""
        now = self.clock()
        for vehicle, peers in enumerate(self.peers):
            for peer in [p for p in peers.values() if not p.fixed and now - p.heard_s > PEER_TIMEOUT_S]:
                self._drop_peer(vehicle, peer)
                self.counters["peers_expired"] += 1

    def _accept(self, vehicle: int, listener: socket.socket) -> None:
        for _ in range(16):
            try:
                sock, _address = listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                self.counters["accept_errors"] += 1
                return
            sock.setblocking(False)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            conn = _Tcp(self._link_id(), vehicle, sock, bytearray())
            self.tcp[conn.link] = conn
            self.by_link[conn.link] = (vehicle, conn)
            self.world.open_link(vehicle, conn.link)
            self.selector.register(sock, selectors.EVENT_READ, ("tcp", conn.link))
            self.counters["tcp_accepted"] += 1

    def _read_tcp(self, conn: _Tcp) -> None:
        try:
            data = conn.sock.recv(65536)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            self._tcp_close(conn)
            return
        if not data:
            self._tcp_close(conn)
            return
        self.world.receive(conn.vehicle, conn.link, data, decoder=("tcp", conn.link), datagram=False, new_link=False)


def _datagrams(frames: list[bytes]) -> list[bytes]:
    """Whole frames packed into datagrams of at most MAX_DATAGRAM bytes."""
    out: list[bytes] = []
    cur: list[bytes] = []
    size = 0
    for f in frames:
        if cur and size + len(f) > MAX_DATAGRAM:
            out.append(b"".join(cur))
            cur, size = [], 0
        cur.append(f)
        size += len(f)
    if cur:
        out.append(b"".join(cur))
    return out

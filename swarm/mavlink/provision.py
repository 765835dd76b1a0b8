"""`swarm keys setup|off`: put a MAVLink 2 signing key on autopilots (SETUP_SIGNING), or take it off, and
check that each vehicle did what it was asked.

SETUP_SIGNING is a message, not a command: no autopilot acknowledges it (ArduPilot stores the key and uses it
at once on every link; it refuses it while armed, with a STATUSTEXT). So after sending it this asks the
vehicle for something (REQUEST_MESSAGE, a command every autopilot answers with COMMAND_ACK), signed with the
new key, and takes the key as set only when the answer comes back signed with that key: the vehicle then
both checks the key and signs with it. Taking signing off is checked the other way round: an unsigned
request answered unsigned. A vehicle that is armed is left alone (refused before anything is sent).

The decisions are pure functions of what arrived (:func:`autopilot_heartbeat`, :func:`refusal`,
:func:`judge_answer`); :func:`provision` is the edge: one pymavlink connection per vehicle, clocks passed in.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from swarm.mavlink import link
from swarm.mission import loader as mission
from swarm.net.signing import BAD_SIGNATURE, KEY_LEN, UNSIGNED, Verifier, is_signed, timestamp_now

M = link.mavlink
AUTOPILOT_VERSION_ID = 148  # what the check asks for: every autopilot answers REQUEST_MESSAGE for it
RETRY_S = 0.5  # SETUP_SIGNING and the check are sent again this often (a datagram may be lost)
HEARTBEAT_S = 1.0  # our GCS heartbeat: it also tells a UDP server (udpout:) where to answer
OFF = bytes(KEY_LEN)  # with timestamp 0: "signing off" (the MAVLink specification, ArduPilot, PX4)
URL_SCHEMES = ("udpin:", "udpout:", "udp:", "udpbcast:", "tcp:", "tcpin:")


def url_problem(url: str) -> str | None:
    """Why ``url`` is not something pymavlink can open (None if it looks like one): a network URL needs
    HOST:PORT; anything else must be a serial device that exists."""
    for scheme in URL_SCHEMES:
        if url.startswith(scheme):
            try:
                mission.host_port(url[len(scheme) :])
            except ValueError:
                return f"{url}: expected {scheme}HOST:PORT"
            return None
    device = url.split(",", 1)[0]  # pymavlink takes "DEVICE,BAUD" too
    if not device or not Path(device).exists():
        return f"{url}: expected udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT or a serial device that exists"
    return None


@dataclass(frozen=True)
class Heartbeat:
    """An autopilot's HEARTBEAT, with what its frame says about the vehicle's signing now."""

    system: int
    component: int
    autopilot: int
    base_mode: int
    signing: str  # "unsigned", "signed with the key", "signed with another key"

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)


def autopilot_heartbeat(msg: Any, frame: bytes, key: bytes) -> Heartbeat | None:
    """The HEARTBEAT of an autopilot (not a ground station's, not a companion's), or None."""
    if msg.get_type() != "HEARTBEAT" or msg.type == M.MAV_TYPE_GCS or msg.autopilot == M.MAV_AUTOPILOT_INVALID:
        return None
    why = Verifier(key, 0).check(frame)  # the signature only: any timestamp is new to a fresh verifier
    state = {UNSIGNED: "unsigned", BAD_SIGNATURE: "signed with another key"}.get(why or "", "signed with the key")
    return Heartbeat(msg.get_srcSystem(), msg.get_srcComponent(), int(msg.autopilot), int(msg.base_mode), state)


def refusal(hb: Heartbeat) -> str | None:
    """Why a vehicle must not be given a key now, or None. An armed vehicle may be flying: a link whose key
    changes mid-air can lose its vehicle, and ArduPilot and PX4 refuse SETUP_SIGNING while armed anyway."""
    if hb.armed:
        return "armed (HEARTBEAT's SAFETY_ARMED bit): keys are set on the ground, disarmed; land and disarm it first"
    return None


def judge_answer(frame: bytes, verifier: Verifier | None) -> str | None:
    """None if the answer to our check (the COMMAND_ACK's whole frame) shows what was asked: signed with the
    key (``verifier``'s) to set it, unsigned (``verifier`` None) to take it off; else what it shows."""
    if verifier is None:
        return None if not is_signed(frame) else "the answer came signed: signing is still on"
    why = verifier.check(frame)
    if why is None:
        return None
    if why == UNSIGNED:
        return "the answer came unsigned: the vehicle did not take the key (an autopilot without signing ignores it)"
    if why == BAD_SIGNATURE:
        return "the answer came signed with another key"
    return f"the answer's signature was refused ({why})"


@dataclass(frozen=True)
class Outcome:
    url: str
    ok: bool
    detail: str
    system: int | None = None

    def line(self, label: str) -> str:
        who = f"{label} {self.url}" + (f" (system {self.system})" if self.system is not None else "")
        return f"{who}: {self.detail}" if self.ok else f"{who}: FAILED: {self.detail}"


def _pass_all(_mav: Any, _msg_id: int) -> bool:
    return True  # pymavlink passes every frame on; what counts is checked here, not by pymavlink


class _Session:
    """One vehicle's pymavlink connection, as a ground station (system 255, component MISSIONPLANNER)."""

    def __init__(self, url: str, baud: int, clock: Callable[[], float]) -> None:
        self.clock = clock
        self.conn = link.connection(
            url,
            mavlink_version=2,  # SETUP_SIGNING exists in MAVLink 2 only
            baud=baud,
            source_system=255,
            source_component=M.MAV_COMP_ID_MISSIONPLANNER,
            retries=0,  # tcp: refused is an answer (pymavlink would retry, printing to our stdout, and sleep)
        )
        self.conn.mav.robust_parsing = True  # broken input comes back as BAD_DATA, never as an exception
        self._next_heartbeat = clock()

    def sign_with(self, key: bytes | None, not_before: int) -> None:
        """Sign what we send from now on with ``key`` (None: unsigned), timestamps from ``not_before``."""
        sign = self.conn.mav.signing
        if key is None:
            sign.sign_outgoing = False
            sign.secret_key = None
            return
        sign.secret_key, sign.sign_outgoing, sign.allow_unsigned_callback = key, True, _pass_all
        sign.link_id = 0
        sign.timestamp = max(int(sign.timestamp), not_before)  # never back: ours is one stream

    def send(self, msg: Any) -> None:
        self.conn.mav.send(msg)

    def recv(self, until: float) -> tuple[Any, bytes] | None:
        """The next message and its frame before the clock reads ``until``; our heartbeat goes out meanwhile."""
        while (now := self.clock()) < until:
            if now >= self._next_heartbeat:
                self.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
                self._next_heartbeat = now + HEARTBEAT_S
            msg = self.conn.recv_match(blocking=True, timeout=max(0.0, min(until, self._next_heartbeat) - now))
            if msg is not None and msg.get_type() != "BAD_DATA":
                return msg, bytes(msg.get_msgbuf())
        return None

    def close(self) -> None:
        self.conn.close()


def provision(
    url: str,
    key: bytes | None,
    auth_key: bytes,
    *,
    timeout_s: float,
    clock: Callable[[], float],
    unix_s: Callable[[], float],
    baud: int = 57600,
) -> Outcome:
    """Give the vehicle at ``url`` the signing ``key`` (None: take signing off), sending SETUP_SIGNING signed
    with ``auth_key`` (the key the vehicle holds now, if any: once a vehicle signs, it takes only frames
    signed with its key; one without a key takes signed frames too), and check it took it."""
    deadline = clock() + timeout_s
    try:
        session = _Session(url, baud, clock)
    except (OSError, ValueError) as exc:
        return Outcome(url, False, f"cannot open: {getattr(exc, 'strerror', None) or exc}")
    except ImportError as exc:  # pymavlink imports pyserial only for a serial device, and it is not ours to require
        return Outcome(url, False, f"cannot open: pymavlink needs pyserial for a serial device ({exc})")
    try:
        return _provision(session, url, key, auth_key, deadline, unix_s, timeout_s)
    except OSError as exc:  # a device unplugged, a network gone: this vehicle failed, the next may not
        return Outcome(url, False, f"link failed: {exc.strerror or exc}")
    finally:
        session.close()


def _provision(
    s: _Session,
    url: str,
    key: bytes | None,
    auth_key: bytes,
    deadline: float,
    unix_s: Callable[[], float],
    timeout_s: float,
) -> Outcome:
    if key is not None:
        hint = "a vehicle that holds another key takes SETUP_SIGNING only signed with it: --current-key-file"
    else:
        hint = "a vehicle takes SETUP_SIGNING only signed with the key it holds: is --key-file that key?"
    start = timestamp_now(unix_s())
    s.sign_with(auth_key, start)  # from the first frame: a vehicle that holds the key drops unsigned ones
    hb: Heartbeat | None = None
    while hb is None:
        got = s.recv(deadline)
        if got is None:
            # The stub (and a vehicle behind a UDP server) answers only a sender it took a frame from.
            return Outcome(url, False, f"no autopilot HEARTBEAT within {timeout_s:g} s ({hint}; or a wrong URL)")
        hb = autopilot_heartbeat(*got, key or auth_key)
    why = refusal(hb)
    if why is not None:
        return Outcome(url, False, why, hb.system)
    stamp = timestamp_now(unix_s())
    setup = M.MAVLink_setup_signing_message(hb.system, hb.component, list(key or OFF), stamp if key else 0)
    check = M.MAVLink_command_long_message(
        hb.system, hb.component, M.MAV_CMD_REQUEST_MESSAGE, 0, AUTOPILOT_VERSION_ID, 0, 0, 0, 0, 0, 0
    )
    verifier = Verifier(key, stamp) if key is not None else None
    last = "no answer to the check"
    next_try = s.clock()
    while s.clock() < deadline:
        if s.clock() >= next_try:
            s.sign_with(auth_key, stamp)
            s.send(setup)
            s.sign_with(key, stamp)  # the check: signed with the new key, or unsigned to see signing is off
            s.send(check)
            next_try = s.clock() + RETRY_S
        got = s.recv(min(next_try, deadline))
        if got is None:
            continue
        msg, frame = got
        if msg.get_type() != "COMMAND_ACK" or msg.get_srcSystem() != hb.system:
            continue
        if msg.command != M.MAV_CMD_REQUEST_MESSAGE:
            continue
        why = judge_answer(frame, verifier)
        if why is None:
            done = (
                "signing on: a request signed with the key was answered signed with it"
                if key is not None
                else "signing off: an unsigned request was answered unsigned"
            )
            return Outcome(url, True, f"{done} (before: {hb.signing})", hb.system)
        last = why
    return Outcome(url, False, f"{last} within {timeout_s:g} s ({hint}; before: {hb.signing})", hb.system)

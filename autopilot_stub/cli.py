"""`autopilot-stub MISSION [options]`: start a world of SITL-style MAVLink 2 vehicles.

Prints one line per vehicle, ``vehicle I sysid S url URL [out URL] [gcs URL]`` (URL is what a client
passes to pymavlink's ``mavlink_connection``), then ``truth FILE`` / ``events FILE`` when recorded and
``ready``, flushing stdout, so a runner can parse it. Stops cleanly on SIGINT/SIGTERM (exit 0), and
with ``--watchdog S`` (what `swarm run` passes) also when its parent dies or its stdin, the runner's
heartbeat, reaches end of file or is silent for S seconds (swarm.io.lifecycle). Exit codes: 0 stopped,
1 a port is taken or cannot be bound, 2 a bad mission file or command line, 4 the disk filled (or a
write failed) under the ground truth: the files keep what was written.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from autopilot_stub import params as prm
from autopilot_stub import rc
from autopilot_stub.endpoints import EndpointConfig, PortError
from autopilot_stub.stub import DEFAULT_LOCKSTEP_TIMEOUT_S, DEFAULT_WARMUP_SPEEDUP, Stub, StubConfig
from autopilot_stub.vehicle import PERSONALITIES
from swarm.core.wind import Wind
from swarm.io import lifecycle
from swarm.mission import loader as mission_mod
from swarm.net import keys

DEFAULT_BASE_PORT = 14560
MAX_VEHICLES = 244  # system ids 1..244: MAVSDK's ground station is 245, ground stations use 255


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="autopilot-stub",
        description="A SITL-style MAVLink 2 autopilot world: the mission's valley and N vehicles flying model (3) "
        "or the mission's copter (vehicle.velocity_loop).",
    )
    ap.add_argument("mission", help="the mission file (YAML)")
    ap.add_argument("--vehicles", type=int, default=None, help="how many vehicles (default: the mission's UAVs)")
    ap.add_argument(
        "--base-port",
        type=int,
        default=DEFAULT_BASE_PORT,
        help=f"vehicle i listens on this port + i (default {DEFAULT_BASE_PORT}; 0: any free port)",
    )
    ap.add_argument("--bind", default="127.0.0.1", help="the address to bind (default 127.0.0.1)")
    ap.add_argument("--tcp", action="store_true", help="a TCP server per vehicle instead of UDP")
    ap.add_argument(
        "--udp-out-base-port",
        type=int,
        default=None,
        metavar="Q",
        help="vehicle i also sends first to OUT_HOST:Q+i (the client listens: udpin:HOST:Q+i)",
    )
    ap.add_argument("--out-host", default="127.0.0.1", help="where --udp-out-base-port sends (default 127.0.0.1)")
    ap.add_argument(
        "--gcs-base-port",
        type=int,
        default=None,
        metavar="G",
        help="a ground-station output: vehicle i sends to GCS_HOST:G+i",
    )
    ap.add_argument("--gcs-host", default="127.0.0.1", help="where --gcs-base-port sends (default 127.0.0.1)")
    ap.add_argument(
        "--speedup",
        type=float,
        default=None,
        help=f"simulated seconds per wall second (default 1; with --lockstep, the pace while no vehicle is "
        f"lockstepped, default {DEFAULT_WARMUP_SPEEDUP:g})",
    )
    ap.add_argument(
        "--lockstep", action="store_true", help="step k+1 waits for every flying vehicle's setpoint of step k"
    )
    ap.add_argument(
        "--lockstep-timeout",
        type=float,
        default=DEFAULT_LOCKSTEP_TIMEOUT_S,
        metavar="S",
        help=f"wall seconds a lockstep step waits for late setpoints (default {DEFAULT_LOCKSTEP_TIMEOUT_S:g})",
    )
    ap.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="set a parameter on every vehicle (repeatable): "
        + ", ".join(s.name for s in prm.SPECS if not s.read_only),
    )
    ap.add_argument(
        "--truth", type=Path, default=None, help="trajectory CSV (default runs/stub-MISSION-TIME/truth.csv)"
    )
    ap.add_argument(
        "--events", type=Path, default=None, help="events JSON lines (default: events.jsonl beside --truth)"
    )
    ap.add_argument("--no-truth", action="store_true", help="record nothing")
    ap.add_argument(
        "--autopilot",
        choices=("ardupilot", "px4"),
        default="ardupilot",
        help="answer as ArduPilot Copter (default) or as PX4 (OFFBOARD after a setpoint stream, COM_OF_LOSS_T)",
    )
    ap.add_argument("--max-time", type=float, default=None, metavar="S", help="stop after S simulated seconds")
    ap.add_argument(
        "--wind-sigma",
        type=float,
        default=None,
        metavar="M_S",
        help="wind gusts: a Gaussian velocity per control period, this sigma per axis, m/s (overrides the "
        "mission's faults.wind.sigma_m_s; 0: only the mission's mean wind)",
    )
    ap.add_argument(
        "--signing-key-file",
        default=None,
        metavar="FILE",
        help="MAVLink 2 signing: the 32-byte key (32 raw bytes or 64 hex digits); sign everything sent, accept only "
        "validly signed frames (default: the mission's secrets file's, if any)",
    )
    ap.add_argument(
        "--rc-switch",
        action="append",
        default=[],
        metavar="I@T:MODE",
        help="a pilot's RC stand-in (repeatable): vehicle I to MODE (LOITER, POSHOLD, LAND, ...; PX4: AUTO.LOITER, "
        "...) or DISARM, T simulated seconds after it began to fly on velocity setpoints",
    )
    ap.add_argument(
        "--fault-seed",
        type=int,
        default=None,
        metavar="N",
        help="seed of the stub's faults, the gusts and the GPS noise (default: the mission's faults.seed)",
    )
    ap.add_argument(
        "--wind-seed",
        type=int,
        default=None,
        metavar="N",
        help="seed of the gusts alone (default: --fault-seed, else the mission's faults.seed)",
    )
    ap.add_argument(
        "--watchdog",
        type=float,
        default=None,
        metavar="S",
        help="stop (writing the files) when the parent dies or stdin is closed or silent for S seconds: how "
        "swarm run keeps its stub from outliving it (default: off)",
    )
    return ap


def _new_directory(base: Path) -> Path:
    """``base``, or ``base-2``, ``base-3``, ...: the first that did not exist, made here, so that two stubs
    started in the same second never write into one directory."""
    base.parent.mkdir(parents=True, exist_ok=True)
    for k in range(1, 10_000):
        path = base if k == 1 else base.with_name(f"{base.name}-{k}")
        try:
            path.mkdir()
        except FileExistsError:
            continue
        return path
    raise FileExistsError(f"{base}: 10,000 stubs of this name in one second")


def main(argv: Sequence[str] | None = None) -> int:
    ap = _parser()
    args = ap.parse_args(argv)

    def fail(msg: str) -> int:
        print(f"error: {msg}", file=sys.stderr)
        return 2

    try:
        mission = mission_mod.load(args.mission)
    except mission_mod.MissionError as exc:
        return fail(str(exc))
    n = mission.n if args.vehicles is None else args.vehicles
    if not 1 <= n <= min(mission.n, MAX_VEHICLES):
        return fail(
            f"--vehicles: expected 1 to {min(mission.n, MAX_VEHICLES)} (the mission has {mission.n} UAVs), got {n}"
        )
    for name in ("base_port", "udp_out_base_port", "gcs_base_port"):
        port = getattr(args, name)
        if port is not None and not (port == 0 and name == "base_port") and not 1 <= port <= 65535 - n + 1:
            return fail(f"--{name.replace('_', '-')}: expected a port from 1 to {65536 - n}, got {port}")
    if args.speedup is not None and not args.speedup > 0:
        return fail(f"--speedup: expected a number > 0, got {args.speedup:g}")
    if not args.lockstep_timeout > 0:
        return fail(f"--lockstep-timeout: expected a number > 0, got {args.lockstep_timeout:g}")
    if args.watchdog is not None and not args.watchdog > 0:
        return fail(f"--watchdog: expected a number > 0, got {args.watchdog:g}")
    if args.max_time is not None and not args.max_time > 0:
        return fail(f"--max-time: expected a number of seconds > 0, got {args.max_time:g}")
    wind = mission.wind or Wind()
    if args.wind_sigma is not None:
        wind = dataclasses.replace(wind, sigma_m_s=args.wind_sigma)
    if (problem := wind.problem()) is not None:
        return fail(f"--wind-sigma: {problem}")
    if args.fault_seed is not None and args.fault_seed < 0:
        return fail(f"--fault-seed: expected a whole number >= 0, got {args.fault_seed}")
    seed = mission.fault_seed if args.fault_seed is None else args.fault_seed
    wind_seed = seed if args.wind_seed is None else args.wind_seed
    if wind_seed < 0:
        return fail(f"--wind-seed: expected a whole number >= 0, got {wind_seed}")
    try:
        signing_key = keys.resolve_signing_key(args.signing_key_file, mission.secrets_file)
    except keys.KeyFileError as exc:
        return fail(str(exc))
    try:
        switches = tuple(rc.parse(text) for text in args.rc_switch)
    except ValueError as exc:
        return fail(f"--rc-switch: {exc}")
    personality = PERSONALITIES[args.autopilot]
    for r in switches:
        if r.uav > n:
            return fail(f"--rc-switch: vehicle {r.uav}: there are vehicles 1 to {n}")
        if r.mode != rc.DISARM and personality.mode_named(r.mode) is None:
            known = ", ".join(name for mode, name in personality.names.items() if mode in personality.wire)
            return fail(f"--rc-switch: {r.mode}: not a mode of {args.autopilot} here (known: {known}, DISARM)")
    try:
        values = dict(prm.parse_assignment(a) for a in args.param)
    except prm.ParamError as exc:
        return fail(f"--param: {exc}")
    truth = events = None
    if not args.no_truth:
        if args.truth is None:
            try:
                args.truth = _new_directory(Path("runs") / f"stub-{mission.name}-{time.strftime('%Y%m%d-%H%M%S')}")
            except OSError as exc:
                return fail(f"runs/: cannot make the stub's directory: {exc.strerror or exc}")
            args.truth /= "truth.csv"
        truth = args.truth
        events = args.events or truth.with_name("events.jsonl")

    config = StubConfig(
        vehicles=n,
        endpoints=EndpointConfig(
            bind_host=args.bind,
            base_port=args.base_port,
            tcp=args.tcp,
            udp_out_base_port=args.udp_out_base_port,
            out_host=args.out_host,
            gcs_base_port=args.gcs_base_port,
            gcs_host=args.gcs_host,
        ),
        lockstep=args.lockstep,
        speedup=args.speedup,
        lockstep_timeout_s=args.lockstep_timeout,
        params=values,
        truth=truth,
        events=events,
        max_time_s=args.max_time,
        autopilot=args.autopilot,
        wind=wind if wind.active else None,
        wind_seed=wind_seed,
        gps_seed=seed,
        signing_key=signing_key,
        rc_switches=switches,
    )
    try:
        stub = Stub(mission, config)
    except OSError as exc:
        with contextlib.suppress(OSError):
            print(f"error: cannot write the ground truth: {exc}", file=sys.stderr)
        return lifecycle.EXIT_DISK_FULL if lifecycle.is_disk_full(exc) else 1
    try:
        urls = stub.open()
    except PortError as exc:
        print(f"error: {exc.strerror}", file=sys.stderr)
        return 1
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, _frame: stub.request_stop(signal.Signals(signum).name))
    lifecycle.start_watchdog(args.watchdog, stub.request_stop)
    try:
        for u in urls:
            line = f"vehicle {u.sysid} sysid {u.sysid} url {u.url}"
            line += f" out {u.out}" if u.out else ""
            line += f" gcs {u.gcs}" if u.gcs else ""
            print(line)
        if truth is not None:
            print(f"truth {truth}")
            print(f"events {events}")
        mode = "lockstep" if args.lockstep else f"real time x{config.pace:g}"
        extra = ""
        if config.wind is not None:
            w = config.wind
            extra = (
                f", wind sigma {w.sigma_m_s:g} m/s mean north {w.mean_north_m_s:g} east {w.mean_east_m_s:g} m/s"
                f" seed {wind_seed}"
            )
        signed = ", signed" if signing_key is not None else ""
        copter = ", velocity loop" if mission.vehicle is not None else ""
        if mission.gps is not None:
            g = mission.gps
            copter += f", gps sigma {g.sigma_m:g} m bias {g.bias_sigma_m:g} m over {g.bias_time_constant_s:g} s"
        print(f"ready {n} vehicles, {mode}, period {mission.period_s:g} s{signed}{copter}{extra}")
        sys.stdout.flush()
        reason = stub.run()
    finally:
        stub.close()
    failed = stub.truth.failed
    with contextlib.suppress(OSError):  # stderr is a file on that full disk, as likely as not
        print(f"stopped: {reason}", file=sys.stderr)
    if failed is not None:
        return lifecycle.EXIT_DISK_FULL if lifecycle.is_disk_full(failed) else 1
    return 0

"""`swarm` command line: sim, run, sweep, check, view, plot, controller, keys."""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import sys
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, NoReturn

from swarm.core import metrics
from swarm.io import lifecycle, readfile, results, rundir
from swarm.mission import loader as mission
from swarm.net import keys, signing
from swarm.net.faults import LinkFaults
from swarm.run import sim

EXIT_OK = 0
EXIT_FAILED = 1  # the mission flew but fell short (collision, coverage)
EXIT_BAD_INPUT = 2
RUN_FILE_BYTES = 256 * 1024 * 1024  # a run directory's result.json and plan.json, read by swarm plot


def _out_dir(args: argparse.Namespace, m: mission.Mission) -> Path:
    """The run's directory, made ready for it (swarm.io.rundir), for swarm sim and swarm run alike: ``--out``
    new or empty, or a run directory replaced with ``--force``; by default a new ``runs/<mission>-<time>``."""
    if args.out:
        return rundir.prepare(Path(args.out), args.force, keep=(Path(args.mission),))
    return rundir.create_default(m.name)


def _number(kind: type[float] | type[int], expected: str, ok: Callable[[float], bool]) -> Callable[[str], Any]:
    """An argparse type: a finite number of ``kind`` for which ``ok`` holds, else a one-line usage error."""

    def parse(text: str) -> float | int:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}") from None
        if not (math.isfinite(value) and ok(value)):
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}")
        return value

    return parse


POSITIVE_S = _number(float, "seconds > 0", lambda v: v > 0)
SECONDS = _number(float, "seconds >= 0", lambda v: v >= 0)
PROBABILITY = _number(float, "a probability in [0, 1]", lambda v: 0 <= v <= 1)
FRACTION = _number(float, "a fraction in [0, 1]", lambda v: 0 <= v <= 1)
SPEEDUP = _number(float, "a speed-up > 0 (times real time)", lambda v: v > 0)
GUST = _number(float, "a gust sigma >= 0 (m/s)", lambda v: v >= 0)
SEED = _number(int, "a whole number >= 0", lambda v: v >= 0)
STEP = _number(int, "a step number >= 0", lambda v: v >= 0)
BAUD = _number(int, "a baud rate > 0", lambda v: v > 0)
UAV = _number(int, "a UAV number >= 1", lambda v: v >= 1)
WORKERS = _number(int, "a number of processes >= 1", lambda v: v >= 1)


class _Parser(argparse.ArgumentParser):
    """Usage errors on one line, naming the flag, exit 2 (as every input error of swarm)."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_BAD_INPUT, f"error: {self.prog}: {message} (see {self.prog} --help)\n")


def _summary(res: Mapping[str, Any]) -> str:
    cov_x, fx = res["coverage_x"], res["final_x"]
    lines = [
        f"mission         {res['mission']} ({res['uavs']} UAVs, {res['steps']} steps, {res['engine']} engine)",
        f"ended           {res['ended']}",
        f"min separation  {res['min_separation']:.3f} m   (min over time of min(d_ij/2, d_if))",
        f"collisions      {res['collisions']}",
        f"coverage        {100 * float(res['coverage']):.3f} %  of the {_coverage_of(res)}"
        f" for x in [{cov_x[0]:.1f}, {cov_x[1]:.1f}]" + _progress_of(res),
        f"final x         {fx[0]:.1f} .. {fx[1]:.1f} m",
        _lemma5_line(res),
    ]
    lines += _plan_lines(res)
    lines.append(
        f"wall time       {float(res['wall_time_s']):.3f} s "
        + ("for the simulation loop" if res["engine"] == "sim" else "from start-up to shut-down")
    )
    return "\n".join(lines)


def _coverage_of(res: Mapping[str, Any]) -> str:
    kind = str(res.get("coverage_of", metrics.CoverageKind.FUNCTION.value))
    if kind == metrics.CoverageKind.POLYGON.value:
        return "valley polygon"
    if kind == metrics.CoverageKind.SWEEP_RANGE.value:
        return "sweep range"
    return "valley"


def _progress_of(res: Mapping[str, Any]) -> str:
    """A polygon valley the swarm has not passed: how much of what it passed it covered."""
    window = res.get("coverage_progress_m")
    if not window or float(window[0]) >= float(window[1]):
        return ""
    return (
        f"; {100 * float(res['coverage_passed']):.3f} % of what it passed"
        f" ({float(window[0]):.0f} of {float(window[1]):.0f} m along it)"
    )


def _plan_lines(res: Mapping[str, Any]) -> list[str]:
    """The figures of a planned or special run (absent keys print nothing)."""
    out = []
    if "uncovered_area_m2" in res:
        out.append(f"uncovered       {float(res['uncovered_area_m2']):.1f} m2")
    if "collisions_after_law_start" in res:
        out.append(
            f"law start       step {res['law_start_step']}; {res['collisions_after_law_start']} collisions after it"
        )
    if res.get("main_heading_changes"):
        out.append(f"main heading    {res['main_heading_changes']} changes")
    if res.get("guard_corrections"):
        out.append(f"border guard    {res['guard_corrections']} corrected commands (UAV-steps)")
    if res.get("deployment_x") is not None and "coverage_after_deployment" in res:
        out.append(
            f"deployment      reached at x = {float(res['deployment_x']):.2f} m; coverage after it"
            f" {100 * float(res['coverage_after_deployment']):.3f} %, overlap ratio"
            f" {float(res['overlap_after_deployment']):.3f}"
        )
    return out


def _lemma5_line(res: Mapping[str, Any]) -> str:
    if res.get("lemma5_fraction") is None:
        return "Lemma 5 (8)     not checked (the valley is not a function of x)"
    return f"Lemma 5 (8)     holds in {100 * float(res['lemma5_fraction']):.1f} % of the steps"


def cmd_sim(args: argparse.Namespace) -> int:
    # SIGTERM stops the flight as Ctrl-C does: sim.run keeps what was flown, and it is written.
    with lifecycle.sigterm_as_sigint():
        return _sim(args)


def _sim(args: argparse.Namespace) -> int:
    text = mission.read(args.mission)  # read once: the copy in the run directory is what was flown
    m = mission.loads(text, str(args.mission))
    out = _out_dir(args, m)
    flight = sim.run(m)
    res, plan_info = sim.outcome(flight, m, str(args.mission))
    with lifecycle.signals_held():  # a second Ctrl-C now would leave the run half written; it waits
        if plan_info:
            results.write_json(out / "plan.json", plan_info)
        results.write_atomic(out / "mission.yaml", text)
        results.write_atomic(out / "trajectory.csv", results.trajectory_csv(flight.trajectory))
        results.write_json(out / "result.json", res)
    if not args.no_recording:
        from swarm.run import record

        record.record_trajectory(m, flight.trajectory, out / "flight.rrd", live=args.live, plan_info=plan_info)
    if not args.no_figure:
        from swarm.run import figure

        figure.draw_run(flight.trajectory, m, res, plan_info, out / "figure.png")
    print(_summary(res))
    print(f"results in      {out}/")
    return EXIT_OK if flight.ended == "completed" else EXIT_FAILED


def cmd_run(args: argparse.Namespace) -> int:
    from swarm.run import runner

    m = mission.load(args.mission)
    try:
        mav_faults, mav_uavs = mavlink_faults(args, m)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    options = runner.RunOptions(
        lockstep=args.speedup is None,
        speedup=args.speedup or 1.0,
        live=args.live,
        min_coverage=args.min_coverage,
        figure=not args.no_figure,
        recording=not args.no_recording,
        timeout_s=args.timeout,
        trace=args.trace,
        controller_args=(*_fault_argv(args), *_key_argv(args, m)),
        stub_args=tuple(_stub_argv(args)),
        kill=_kill(args.kill_controller),
        link_cut=_cut(args.cut_link),
        mavlink_faults=mav_faults,
        mavlink_fault_uavs=mav_uavs,
        fault_seed=fault_seed(args, m),
        signing_key=(given := keys.resolve(args.signing_key_file, args.peer_key_file, m.secrets_file)).signing_key,
        peer_key=given.peer_key,  # None: the run makes a fresh key of its own (nobody in by default)
    )
    try:
        _peer_faults(args, m.period_s)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    out = _out_dir(args, m)  # last: a run refused for its flags leaves the directory as it was
    res, code = runner.run(m, Path(args.mission), out, options)
    if "min_separation" in res:
        print(_summary(res))
    else:
        print(f"ended           {res['ended']}")
    print(f"results in      {out}/")
    return code


def cmd_view(args: argparse.Namespace) -> int:
    import subprocess

    path = Path(args.run)
    if path.is_dir() and (said := lifecycle.reconcile(path)) is not None:
        print(said, file=sys.stderr)  # a run whose runner was killed says so, and result.json now says "killed"
    rrd = path / "flight.rrd" if path.is_dir() else path
    if not rrd.is_file():
        print(f"error: {rrd}: no recording there", file=sys.stderr)
        return EXIT_BAD_INPUT
    # The viewer ships with rerun-sdk; it needs a display (or use the web viewer: rerun --web-viewer FILE).
    return subprocess.call([sys.executable, "-m", "rerun", str(rrd)])


FAULT_FLAGS = {
    "--peer-loss": ("loss", "probability that a peer message is lost"),
    "--peer-burst": ("burst_s", "mean length of a loss burst, s (0: independent losses)"),
    "--peer-delay": ("delay_s", "delay added to every peer message, s"),
    "--peer-jitter": ("jitter_s", "plus a random delay up to this, s"),
    "--peer-duplicate": ("duplicate", "probability that a peer message arrives twice"),
    "--peer-reorder": ("reorder", "probability that a peer message is held back behind the next one"),
}


def _fault_type(field: str) -> Callable[[str], Any]:
    """A fault flag's values: the probabilities in [0, 1], the times (``*_s``) seconds >= 0."""
    return SECONDS if field.endswith("_s") else PROBABILITY


def _add_fault_flags(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("fault injection on the peer links (seeded, on the receiving side)")
    for flag, (field, help_text) in FAULT_FLAGS.items():
        g.add_argument(flag, type=_fault_type(field), default=0.0, help=help_text)
    g.add_argument(
        "--fault-seed",
        type=SEED,
        default=None,
        help="seed of every fault generator of the run (default: the mission's faults.seed, else 0)",
    )


MAVLINK_FAULT_FLAGS = {
    "--mavlink-loss": ("loss", "probability that a MAVLink datagram (in lockstep: a step's exchange) is lost"),
    "--mavlink-burst": ("burst_s", "mean length of a MAVLink loss burst, s of the autopilot's clock"),
    "--mavlink-delay": ("delay_s", "delay added to every MAVLink datagram, s (the wall clock only: --speedup)"),
    "--mavlink-jitter": ("jitter_s", "plus a random delay up to this, s (the wall clock only)"),
    "--mavlink-duplicate": ("duplicate", "probability that a MAVLink datagram arrives twice"),
    "--mavlink-reorder": ("reorder", "probability that a MAVLink datagram is held back 1.5 periods (wall clock)"),
}


def _add_mavlink_fault_flags(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group(
        "fault injection on the MAVLink links (a seeded relay per UAV, from the law's start; overrides faults.mavlink)"
    )
    for flag, (field, help_text) in MAVLINK_FAULT_FLAGS.items():
        g.add_argument(flag, type=_fault_type(field), default=0.0, help=help_text)
    g.add_argument("--mavlink-uavs", metavar="I,J,...", help="only these UAVs' links (default: every UAV's)")


def mavlink_faults(args: argparse.Namespace, m: mission.Mission) -> tuple[LinkFaults | None, tuple[int, ...]]:
    """The MAVLink faults of `swarm run`: the command line's, else the mission's ``faults.mavlink``. Delays
    need the wall clock: in lockstep the autopilot's clock waits for each step's answer (swarm/mavlink/relay.py)."""
    values = {field: getattr(args, flag[2:].replace("-", "_")) for flag, (field, _) in MAVLINK_FAULT_FLAGS.items()}
    given = LinkFaults(period_s=m.period_s, **values)
    given.validate()
    faults = given if given.active else m.mavlink_faults
    uavs = m.mavlink_fault_uavs
    if args.mavlink_uavs:
        parts = [u.strip() for u in args.mavlink_uavs.split(",") if u.strip()]
        if not all(u.isdigit() and 1 <= int(u) <= m.n for u in parts):
            raise ValueError(f"--mavlink-uavs: expected UAV numbers from 1 to {m.n}, got {args.mavlink_uavs!r}")
        uavs = tuple(sorted({int(u) for u in parts}))
    if faults is not None and faults.delays and args.speedup is None and not m.vehicles:
        raise ValueError(
            "MAVLink delay, jitter and reordering need the wall clock (swarm run --speedup S): in lockstep the"
            " autopilot's clock waits at every step for the step's answer"
        )
    return faults, uavs


def _peer_faults(args: argparse.Namespace, period_s: float) -> LinkFaults | None:
    values = {field: getattr(args, flag[2:].replace("-", "_")) for flag, (field, _) in FAULT_FLAGS.items()}
    faults = LinkFaults(period_s=period_s, **values)
    faults.validate()
    return faults if faults.active else None


def _fault_argv(args: argparse.Namespace) -> list[str]:
    out = []
    for flag in FAULT_FLAGS:
        value = getattr(args, flag[2:].replace("-", "_"))
        if value:
            out += [flag, f"{value:g}"]
    # The run's seed goes to every controller, whichever peer faults they fly (the flags' or the mission's).
    return [*out, "--fault-seed", str(args.fault_seed)] if args.fault_seed is not None else out


def fault_seed(args: argparse.Namespace, m: mission.Mission) -> int:
    """The one seed of a run's fault generators (peer links, MAVLink relays, the stub's wind and GPS noise):
    ``--fault-seed``, else the mission's ``faults.seed``."""
    return int(args.fault_seed) if args.fault_seed is not None else m.fault_seed


def _stub_argv(args: argparse.Namespace) -> list[str]:
    """What `swarm run` passes on to the autopilot stub: the wind (the stub reads the rest from the mission)."""
    out = []
    if args.wind is not None:
        if not (math.isfinite(args.wind) and args.wind >= 0):
            raise mission.MissionError(f"--wind: expected a gust sigma >= 0 (m/s), got {args.wind}")
        out += ["--wind-sigma", repr(args.wind)]
    if args.fault_seed is not None:
        out += ["--fault-seed", str(args.fault_seed)]  # the stub's wind and GPS noise: the run's seed
    if getattr(args, "signing_key_file", None):
        out += ["--signing-key-file", str(Path(args.signing_key_file).resolve())]
    for text in getattr(args, "rc_switch", None) or []:
        from autopilot_stub import rc

        try:
            rc.parse(text)
        except ValueError as exc:
            raise mission.MissionError(f"--rc-switch: {exc}") from None
        out += ["--rc-switch", text]
    return out


def _key_argv(args: argparse.Namespace, m: mission.Mission) -> list[str]:
    """What `swarm run` passes on to every controller about keys: key file paths, never keys (a command line
    is public). Without them the controllers read the mission's secrets file themselves. Checked here first,
    so a bad key stops the run before anything starts."""
    try:
        keys.resolve(args.signing_key_file, args.peer_key_file, m.secrets_file)
    except keys.KeyFileError as exc:
        raise mission.MissionError(str(exc)) from None
    out = []
    for flag, path in (("--signing-key-file", args.signing_key_file), ("--peer-key-file", args.peer_key_file)):
        if path:
            out += [flag, str(Path(path).resolve())]
    return out


def _kill(text: str | None) -> tuple[int, float] | None:
    if not text:
        return None
    uav, sep, at = text.partition("@")
    try:
        if sep and int(uav) >= 1 and float(at) >= 0:
            return int(uav), float(at)
    except ValueError:
        pass
    raise mission.MissionError(f"--kill-controller: expected I@T (UAV number @ seconds), got {text!r}")


def _cut(text: str | None) -> tuple[int, float, float] | None:
    if not text:
        return None
    uav, _, rest = text.partition("@")
    at, _, length = rest.partition("+")
    try:
        if int(uav) >= 1 and float(at) >= 0 and float(length) > 0:
            return int(uav), float(at), float(length)
    except ValueError:
        pass
    raise mission.MissionError(f"--cut-link: expected I@T+D (UAV @ seconds + seconds), got {text!r}")


def cmd_controller(args: argparse.Namespace) -> int:
    import signal

    from swarm.mavlink import link
    from swarm.node import controller, transport

    m = mission.load(args.mission)
    if not 1 <= args.uav <= m.n:
        print(f"error: --uav {args.uav}: the mission has UAVs 1..{m.n}", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        if args.peers:
            peers = [mission.host_port(p) for p in args.peers.split(",") if p]
        else:
            peers = [mission.host_port(p) for k, p in enumerate(m.peers) if k != args.uav - 1]
        if args.peer_bind:
            bind = mission.host_port(args.peer_bind)
        elif m.peers:
            bind = mission.host_port(m.peers[args.uav - 1])
        else:
            bind = ("127.0.0.1", 0)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    url = args.mavlink or (m.vehicles[args.uav - 1] if m.vehicles else None)
    if not url:
        print("error: --mavlink URL is required (or a vehicles: list in the mission)", file=sys.stderr)
        return EXIT_BAD_INPUT
    from swarm.mavlink import provision

    url_flag = "--mavlink" if args.mavlink else f"{args.mission}: vehicles[{args.uav - 1}]"
    if (problem := provision.url_problem(url)) is not None:
        print(f"error: {url_flag}: {problem}", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        secrets = keys.resolve(args.signing_key_file, args.peer_key_file, m.secrets_file)
    except keys.KeyFileError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    key = secrets.peer_key
    if key is None and not args.insecure:
        # Nobody in by default: unkeyed peers take any datagram for a UAV's state.
        print(
            "error: no peer key (--peer-key-file, or peer_key_file in the mission's secrets); --insecure to fly "
            "with unauthenticated peers",
            file=sys.stderr,
        )
        return EXIT_BAD_INPUT
    cfg = controller.ControllerConfig(
        mission=m,
        uav=args.uav,
        mavlink_url=url,
        peer_bind=bind,
        peers=tuple(peers),
        lockstep=args.lockstep,
        speedup=args.speedup,
        tlog=Path(args.tlog) if args.tlog else None,
        peer_key=key,
        start_step=args.start_step,
        peer_max_age_s=args.peer_max_age,
        trace=Path(args.trace) if args.trace else None,
    )
    stopping = {"now": False}

    def stop(signum: int, frame: object) -> None:
        stopping["now"] = True

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    # swarm run's watchdog (swarm.io.lifecycle): without a word from the runner, stop commanding (the
    # vehicle's GUIDED timeout brakes it) and exit. Off by default: a field controller never stops on its own.
    watchdog = lifecycle.start_watchdog(args.watchdog, lambda reason: stopping.update(now=True))
    try:
        faults = _peer_faults(args, m.period_s)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    seed = fault_seed(args, m)
    if faults is None:  # the command line's faults override the mission's faults.peer
        faults = m.peer_faults
    try:
        peer_io = transport.PeerSocket(bind, peers, key, faults=faults, seed=seed, own=args.uav, lockstep=args.lockstep)
    except OSError as exc:
        where = "--peer-bind" if args.peer_bind else f"{args.mission}: network.peers[{args.uav - 1}]"
        print(f"error: {where}: cannot bind {bind[0]}:{bind[1]}: {exc.strerror or exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        mav = link.MavLink(url, tlog=cfg.tlog, baud=args.baud, signing_key=secrets.signing_key)
    except OSError as exc:
        peer_io.close()
        if cfg.tlog is not None and str(exc.filename) == str(cfg.tlog):
            print(f"error: --tlog {cfg.tlog}: cannot write: {exc.strerror or exc}", file=sys.stderr)
        else:
            print(f"error: {url_flag}: cannot open {url}: {exc.strerror or exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        try:
            ctl = controller.Controller(cfg, mav, peer_io)
        except OSError as exc:
            if cfg.trace is None or str(exc.filename) != str(cfg.trace):
                raise
            print(f"error: --trace {cfg.trace}: cannot write: {exc.strerror or exc}", file=sys.stderr)
            return EXIT_BAD_INPUT
        code = ctl.run(stop=lambda: stopping["now"])
        if watchdog is not None and watchdog.tripped:
            with contextlib.suppress(OSError):  # the runner, our stdout, is likely gone
                ctl.emit("stopped", phase=ctl.phase.value, reason=watchdog.reason)
        elif stopping["now"]:
            ctl.emit("stopped", phase=ctl.phase.value)
        return code
    finally:
        mav.close()
        peer_io.close()


def cmd_sweep(args: argparse.Namespace) -> int:
    """`swarm sweep STUDY --out DIR`: every run of a study (swarm.study), then its tables and plots."""
    from swarm.study import execute
    from swarm.study import loader as study_loader

    st = study_loader.load(args.study)
    workers = args.workers or execute.default_workers()
    for note in study_loader.notes(st):
        print(f"note: {note}", file=sys.stderr)
    on = f"{workers} workers" if st.engine is study_loader.Engine.SIM else "one flight at a time"
    on = f"the cluster at {args.cluster}" if args.cluster else on
    print(
        f"study           {st.name}: {len(st.cells)} cells x {len(st.seeds)} seeds = {len(st.runs)} runs,"
        f" {st.engine.value} engine, {on}"
    )
    with lifecycle.sigterm_as_sigint():  # SIGTERM stops as Ctrl-C does: what is done is kept, and tabled
        try:
            done = execute.sweep(st, Path(args.out), workers=workers, resume=args.resume, cluster=args.cluster)
        except execute.ClusterError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return EXIT_BAD_INPUT
    print(f"runs            {done.flown} flown now, {done.already} done before; {len(done.rows)} of {done.total} done")
    print(f"tables in       {args.out}/runs.csv, runs.parquet, summary.csv")
    if done.interrupted:
        print("interrupted     swarm sweep --resume flies what is missing", file=sys.stderr)
        return 130
    print(f"plots in        {args.out}/plots/")
    return EXIT_OK


def cmd_check(args: argparse.Namespace) -> int:
    m = mission.load(args.mission)
    print(
        f"{args.mission}: valid mission {m.name!r}: {m.n} UAVs, {m.duration_s:g} s"
        f" ({m.steps} periods of {m.period_s:g} s)"
    )
    print(f"  upper border: {m.valley.upper.describe()}")
    print(f"  lower border: {m.valley.lower.describe()}")
    failed = 0
    for chk in mission.check_assumptions(m):
        verdict = {True: "holds", False: "FAILS", None: "not checked"}[chk.holds]
        failed += chk.holds is False
        print(f"  Assumption {chk.name:>2}: {verdict:11} {chk.detail}")
    if failed:
        print(
            f"warning: {failed} of the paper's assumptions fail for this mission; the paper's guarantees "
            "do not apply (its own regular valley breaks Assumption 2)"
        )
    from swarm.node import margins

    widths = mission.valley_widths(m)
    room = margins.room(m, None if widths is None else widths[2])
    verdict = {True: "holds", False: "FAILS", None: "not checked"}[room.holds]
    print(f"  Safety room:   {verdict:11} {room.detail}")
    if room.holds is False:
        print(
            "warning: at the declared margin no UAV can pass the narrowest passage keeping it; the safety filter "
            "will fly the safest it can there (result.json counts it as infeasible)"
        )
    if not args.deep:
        return EXIT_OK
    from swarm.run import conformance

    broken = 0
    for conf in conformance.deep_checks(m, seed=args.seed):
        broken += not conf.holds
        print(f"  Deep: {conf.name + ':':27} {'holds' if conf.holds else 'FAILS':6} {conf.detail}")
    if broken:
        print(f"error: {broken} conformance check(s) failed for these law parameters", file=sys.stderr)
        return EXIT_FAILED
    return EXIT_OK


def cmd_plot(args: argparse.Namespace) -> int:
    """`swarm plot RUN_DIR`: redraw a run's figure.png from what the run wrote (its trajectory.csv,
    result.json, plan.json and mission.yaml), so the figure can be made again without flying again."""
    import json

    from swarm.run import figure

    run_dir = Path(args.run)
    if (said := lifecycle.reconcile(run_dir)) is not None:
        print(said, file=sys.stderr)  # a run whose runner was killed says so, and result.json now says "killed"
    try:
        res = json.loads(readfile.read_text(run_dir / "result.json", RUN_FILE_BYTES))
    except (OSError, ValueError) as exc:
        print(f"error: {run_dir}: no readable result.json ({exc})", file=sys.stderr)
        return EXIT_BAD_INPUT
    mission_file = run_dir / "mission.yaml"
    if not mission_file.is_file():
        mission_file = Path(str(res.get("mission_file", "")))
    m = mission.load(mission_file)
    if not (run_dir / "trajectory.csv").is_file():
        print(f"error: {run_dir}: no trajectory.csv (the run ended {res.get('ended')!r})", file=sys.stderr)
        return EXIT_BAD_INPUT
    traj = results.read_trajectory_csv(readfile.require_regular(run_dir / "trajectory.csv"))
    plan_file = run_dir / "plan.json"
    plan_info = json.loads(readfile.read_text(plan_file, RUN_FILE_BYTES)) if plan_file.is_file() else None
    out = Path(args.out) if args.out else run_dir / "figure.png"
    figure.draw_run(traj, m, res, plan_info, out)
    print(f"figure in       {out}")
    return EXIT_OK


def cmd_keys_new(args: argparse.Namespace) -> int:
    """`swarm keys new FILE`: a fresh random signing key, in a file only its owner can read."""
    import os

    try:
        path = keys.write_new_key(args.file, os.urandom(signing.KEY_LEN))
    except keys.KeyFileError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    print(f"new signing key in {path} (mode 0600; it serves as a peer key file too)")
    return EXIT_OK


def cmd_keys_set(args: argparse.Namespace) -> int:
    """`swarm keys setup|off [MISSION] [--vehicle URL]...`: SETUP_SIGNING to each vehicle, then a check."""
    import time

    from swarm.mavlink import provision

    off = args.keys_command == "off"
    m = mission.load(args.mission) if args.mission else None
    urls = list(args.vehicle) or list(m.vehicles if m is not None else ())
    if not urls:
        where = f"{args.mission} has no vehicles: list (it flies the stub)" if m is not None else "no vehicles"
        print(f"error: {where}: give --vehicle URL (repeatable) or a mission with vehicles:", file=sys.stderr)
        return EXIT_BAD_INPUT
    problems = [p for p in map(provision.url_problem, urls) if p is not None]
    if problems:
        print(f"error: --vehicle {problems[0]}" if args.vehicle else f"error: vehicles: {problems[0]}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if not (math.isfinite(args.timeout) and args.timeout > 0):
        print(f"error: --timeout: expected seconds > 0, got {args.timeout:g}", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        key = keys.resolve_signing_key(args.key_file, m.secrets_file if m is not None else None)
        current_file = getattr(args, "current_key_file", None)
        current = keys.read_signing_key(current_file) if current_file else None
    except keys.KeyFileError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if key is None:
        print(
            "error: no signing key: give --key-file FILE (make one with `swarm keys new FILE`) or a mission whose "
            "secrets file names one",
            file=sys.stderr,
        )
        return EXIT_BAD_INPUT
    label = "UAV" if not args.vehicle else "vehicle"
    done = 0
    for i, url in enumerate(urls, start=1):
        outcome = provision.provision(
            url,
            None if off else key,
            current or key,
            timeout_s=args.timeout,
            clock=time.monotonic,
            unix_s=time.time,
            baud=args.baud,
        )
        print(outcome.line(f"{label} {i}"), flush=True)
        done += outcome.ok
    print(f"signing {'off' if off else 'on'} on {done} of {len(urls)} vehicles")
    return EXIT_OK if done == len(urls) else EXIT_FAILED


def _name_choices(sub: Any) -> None:
    """A missing subcommand is reported by the subcommands' names ({sim,run,...}), not by the attribute."""
    sub.metavar = "{" + ",".join(sub.choices) + "}"


def _add_keys_parser(sub: Any) -> None:
    ky = sub.add_parser("keys", help="MAVLink 2 signing keys: make a key file, set it on the vehicles, take it off")
    ksub = ky.add_subparsers(dest="keys_command", required=True)
    new = ksub.add_parser("new", help="write a new random signing key to FILE (mode 0600, never overwrites)")
    new.add_argument("file", help="the key file to create")
    new.set_defaults(func=cmd_keys_new)
    for name, what in (
        ("setup", "give each vehicle the signing key (SETUP_SIGNING; on the ground, disarmed) and check it took it"),
        ("off", "take signing off each vehicle (SETUP_SIGNING with a zero key, signed with the key it holds)"),
    ):
        kp = ksub.add_parser(name, help=what)
        kp.add_argument("mission", nargs="?", help="mission YAML file: its vehicles: URLs, its secrets file's key")
        kp.add_argument(
            "--vehicle", action="append", default=[], metavar="URL", help="a vehicle's MAVLink URL (repeatable)"
        )
        kp.add_argument(
            "--key-file",
            help=f"the signing key{' the vehicles hold' if name == 'off' else ''} (default: the mission's secrets)",
        )
        if name == "setup":
            kp.add_argument(
                "--current-key-file", help="the key the vehicles hold now, if another (to sign SETUP_SIGNING with)"
            )
        kp.add_argument("--timeout", type=POSITIVE_S, default=5.0, help="seconds per vehicle (default 5)")
        kp.add_argument("--baud", type=BAUD, default=57600, help="serial baud rate")
        kp.set_defaults(func=cmd_keys_set)
    _name_choices(ksub)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="swarm", description="Sweep-cover an unknown valley with a UAV swarm.")
    sub = p.add_subparsers(dest="command", required=True)
    s = sub.add_parser("sim", help="fly a mission in the in-process engine (ideal sensors, no processes)")
    s.add_argument("mission", help="mission YAML file")
    s.add_argument("--out", help="output directory, new or empty (default: a new runs/<mission>-<time>/)")
    s.add_argument("--force", action="store_true", help="--out may be a run directory: empty it and run there")
    s.add_argument("--no-figure", action="store_true", help="skip figure.png")
    s.add_argument("--no-recording", action="store_true", help="skip flight.rrd")
    s.add_argument("--live", action="store_true", help="also stream the recording to a Rerun viewer")
    s.set_defaults(func=cmd_sim)
    r = sub.add_parser("run", help="fly a mission as a distributed system: autopilot stub + one controller per UAV")
    r.add_argument("mission", help="mission YAML file")
    r.add_argument("--out", help="output directory, new or empty (default: a new runs/<mission>-<time>/)")
    r.add_argument("--force", action="store_true", help="--out may be a run directory: empty it and run there")
    clock = r.add_mutually_exclusive_group()
    clock.add_argument("--lockstep", action="store_true", help="the stub waits for every controller (default)")
    clock.add_argument("--speedup", type=SPEEDUP, help="run the stub on the wall clock, this many times real time")
    r.add_argument("--live", action="store_true", help="also stream the recording to a Rerun viewer")
    r.add_argument("--min-coverage", type=FRACTION, default=0.999, help="exit 1 below this coverage (default 0.999)")
    r.add_argument("--timeout", type=POSITIVE_S, help="give up after this many wall-clock seconds")
    r.add_argument(
        "--trace", action="store_true", help="controllers write controller-N.trace.jsonl (swarm controller --trace)"
    )
    r.add_argument("--no-figure", action="store_true", help="skip figure.png")
    r.add_argument("--no-recording", action="store_true", help="skip flight.rrd")
    _add_fault_flags(r)
    _add_mavlink_fault_flags(r)
    r.add_argument(
        "--cut-link", metavar="I@T+D", help="fault injection: cut UAV I's MAVLink link T s into the law, for D s"
    )
    r.add_argument(
        "--kill-controller", metavar="I@T", help="fault injection: SIGKILL UAV I's controller T s into the law"
    )
    r.add_argument(
        "--signing-key-file",
        help="MAVLink 2 signing on every autopilot link (stub and controllers; default: the mission's secrets file)",
    )
    r.add_argument(
        "--peer-key-file", help="HMAC key of the peer messages of every controller (default: the mission's secrets)"
    )
    r.add_argument(
        "--wind",
        type=GUST,
        metavar="SIGMA",
        help="wind gusts in the stub: sigma m/s per axis and control period (overrides faults.wind.sigma_m_s)",
    )
    r.add_argument(
        "--rc-switch",
        action="append",
        metavar="I@T:MODE",
        help="a pilot's RC stand-in in the stub (repeatable): UAV I to MODE (LOITER, POSHOLD, LAND, ...) or DISARM, "
        "T simulated seconds after it began to fly on setpoints (autopilot-stub --rc-switch)",
    )
    r.set_defaults(func=cmd_run)
    v = sub.add_parser("view", help="open the Rerun viewer on a run directory (or a .rrd file)")
    v.add_argument("run", help="run directory (with flight.rrd) or .rrd file")
    v.set_defaults(func=cmd_view)
    k = sub.add_parser("controller", help="one UAV's controller: fly the law over MAVLink, share state over UDP")
    k.add_argument("mission", help="mission YAML file")
    k.add_argument("--uav", type=UAV, required=True, help="which UAV (1 follows the upper border, n the lower)")
    k.add_argument("--mavlink", help="autopilot URL for pymavlink: udpin:H:P, udpout:H:P, tcp:H:P or a serial device")
    k.add_argument("--baud", type=BAUD, default=57600, help="serial baud rate")
    k.add_argument("--peer-bind", help="HOST:PORT of this UAV's peer socket (default: the mission's, or any)")
    k.add_argument("--peers", help="comma-separated HOST:PORT of the other UAVs (default: the mission's)")
    k.add_argument(
        "--peer-key-file", help="swarm key for peer message authentication (default: the mission's secrets file's)"
    )
    k.add_argument(
        "--signing-key-file",
        help="MAVLink 2 signing key (32 raw bytes or 64 hex digits): sign every frame to the autopilot, accept only "
        "validly signed ones (default: the mission's secrets file's)",
    )
    k.add_argument(
        "--insecure", action="store_true", help="fly without a peer key: any datagram on the peer port is believed"
    )
    k.add_argument("--lockstep", action="store_true", help="the autopilot is a lockstepped simulator")
    k.add_argument("--speedup", type=SPEEDUP, default=1.0, help="the simulator's speed-up on the wall clock")
    k.add_argument("--tlog", help="write the MAVLink telemetry received to this .tlog")
    k.add_argument(
        "--trace", help="write a JSON line per flown step here: belief, margins, the law's and the filter's command"
    )
    k.add_argument("--start-step", type=STEP, help="start the law at this step instead of agreeing on one")
    k.add_argument(
        "--watchdog",
        type=POSITIVE_S,
        metavar="S",
        help="stop when the parent dies or stdin is closed or silent for S seconds: how swarm run keeps its "
        "controllers from outliving it (default: off)",
    )
    k.add_argument(
        "--peer-max-age", type=POSITIVE_S, help="seconds after which a peer's state is stale (default max(2T, 1))"
    )
    _add_fault_flags(k)
    k.set_defaults(func=cmd_controller)
    pl = sub.add_parser("plot", help="draw the paper-style figure of a run directory again (figure.png)")
    pl.add_argument("run", help="run directory written by swarm sim or swarm run")
    pl.add_argument("--out", help="where to write the PNG (default: RUN/figure.png)")
    pl.set_defaults(func=cmd_plot)
    w = sub.add_parser("sweep", help="fly a study: every cell and seed of a study file, then its tables and plots")
    w.add_argument("study", help="study YAML file (type: valley-sweep-study)")
    w.add_argument("--out", required=True, help="output directory, new or empty (or the study's own, with --resume)")
    w.add_argument("--workers", type=WORKERS, help="processes to fly on (default: every core)")
    w.add_argument("--resume", action="store_true", help="go on with the study in --out: fly only what is missing")
    w.add_argument(
        "--cluster",
        metavar="ADDRESS",
        help="fly on the Dask cluster whose scheduler is at ADDRESS (tcp://HOST:PORT; --out shared by its workers)",
    )
    w.set_defaults(func=cmd_sweep)
    c = sub.add_parser("check", help="validate a mission and report the paper's assumptions 2, 6, 9, 10")
    c.add_argument("mission", help="mission YAML file")
    c.add_argument(
        "--deep",
        action="store_true",
        help="also run the conformance checks on these law parameters: two flights in the engine identical, "
        "a batch of UAVs equal to its UAVs one by one within 1e-12, the law's outputs within its limits "
        "(exit 1 if one fails)",
    )
    c.add_argument("--seed", type=SEED, default=0, help="seed of --deep's random observations (default 0)")
    c.set_defaults(func=cmd_check)
    _add_keys_parser(sub)
    _name_choices(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        code: int = args.func(args)
    except (mission.MissionError, keys.KeyFileError, rundir.RunDirError, readfile.ReadError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError:  # `swarm check ... | head`: the reader has gone, nothing to say to it
        with contextlib.suppress(OSError):
            sys.stdout = open(os.devnull, "w")  # noqa: SIM115  # no flush error at exit
        return 128 + 13  # as a shell reports a process ended by SIGPIPE
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    return code


if __name__ == "__main__":
    sys.exit(main())

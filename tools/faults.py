"""The regular mission under a table of faults, end to end (`swarm run`, lockstep, seeded).

    python tools/faults.py [--json FILE] [--seed N] [--only NAME ...]

Each row is one `swarm run` with one fault; it prints (and with --json writes as a list of rows with the
keys fault, collisions, coverage, min_separation, recovered, plus detail) what the flight achieved.
"recovered": the run completed and no collision episode began in the last quarter of the flight.
Targets: no collision at 30 % peer loss or 0.25 s delay, coverage >= 0.99 there; after a killed
controller, no collision with the stopped vehicle. Wind (the stub's gusts, one per control period): reported,
no target.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from swarm import cli, mission, runner  # noqa: E402

REGULAR = ROOT / "missions" / "regular.yaml"

# name -> swarm run arguments (None: not available yet, reported as such)
ROWS: dict[str, list[str] | None] = {
    "none": [],
    "peer loss 10%": ["--peer-loss", "0.1"],
    "peer loss 30%": ["--peer-loss", "0.3"],
    "peer loss 50%": ["--peer-loss", "0.5"],
    "peer loss 30% in 2 s bursts": ["--peer-loss", "0.3", "--peer-burst", "2"],
    "peer delay 0.25 s + 0.1 s jitter": ["--peer-delay", "0.25", "--peer-jitter", "0.1"],
    "peer delay 1 s + 0.25 s jitter": ["--peer-delay", "1", "--peer-jitter", "0.25"],
    "peer duplication 20% + reordering 20%": ["--peer-duplicate", "0.2", "--peer-reorder", "0.2"],
    "controller 3 killed at t = 100 s": ["--kill-controller", "3@100"],
    "autopilot link of UAV 3 cut for 5 s at t = 100 s": ["--cut-link", "3@100+5"],
    # MAVLink faults (a relay on every UAV's link). Loss in lockstep: per step's exchange. Delays need the
    # wall clock; its own baseline row first (the wall clock is not repeatable).
    "mavlink loss 10%": ["--mavlink-loss", "0.1"],
    "none, wall clock 5x": ["--speedup", "5"],
    "mavlink delay 0.25s, wall clock 5x": ["--mavlink-delay", "0.25", "--speedup", "5"],
    "wind gusts 0.02 m/s": ["--wind", "0.02"],
    "wind gusts 0.1 m/s": ["--wind", "0.1"],
}


def run_row(name: str, extra: list[str], seed: int, out: Path) -> dict[str, Any]:
    args = cli.build_parser().parse_args(
        ["run", str(REGULAR), "--out", str(out), "--no-figure", "--no-recording", "--fault-seed", str(seed), *extra]
    )
    m = mission.load(REGULAR)
    mav_faults, mav_uavs = cli.mavlink_faults(args, m)
    options = runner.RunOptions(
        lockstep=args.speedup is None,
        speedup=args.speedup or 1.0,
        min_coverage=0.0,
        figure=False,
        recording=False,
        timeout_s=600,
        controller_args=tuple(cli._fault_argv(args)),
        stub_args=tuple(cli._stub_argv(args)),
        kill=cli._kill(args.kill_controller),
        link_cut=cli._cut(args.cut_link),
        mavlink_faults=mav_faults,
        mavlink_fault_uavs=mav_uavs,
        fault_seed=seed,
    )
    with open("/dev/null", "w") as quiet:
        res, _ = runner.run(m, REGULAR, out, options, progress_out=quiet)
    episodes = res.get("collision_episodes", [])
    steps = int(res.get("steps", 0))
    late = [e for e in episodes if e["first_step"] >= 0.75 * steps]
    row: dict[str, Any] = {
        "fault": name,
        "collisions": res.get("collisions"),
        "coverage": res.get("coverage"),
        "min_separation": res.get("min_separation"),
        "recovered": res.get("ended") == "completed" and not late,
        "ended": res.get("ended"),
    }
    relays = [e["counts"] for e in res.get("injected", []) if e["event"] == "relay"]
    if relays and mav_faults is not None:  # what the MAVLink relays did, summed over the UAVs
        row["relays"] = {k: sum(c.get(k, 0) for c in relays) for k in ("dropped_down", "dropped_up", "answered_last")}
    if args.kill_controller:
        dead = cli._kill(args.kill_controller)
        assert dead is not None
        row["collisions_with_stopped"] = sum(1 for e in episodes if e["kind"] == "pair" and dead[0] in e["uavs"])
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", type=Path, help="also write the table here")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--only", nargs="*", help="run only the rows whose name contains one of these")
    args = ap.parse_args()
    rows = []
    print(f"{'fault':40} {'collisions':>10} {'coverage':>9} {'min sep':>8} {'recovered':>9}")
    with tempfile.TemporaryDirectory() as tmp:
        for k, (name, extra) in enumerate(ROWS.items()):
            if args.only and not any(o in name for o in args.only):
                continue
            if extra is None:
                row = {
                    "fault": name,
                    "collisions": None,
                    "coverage": None,
                    "min_separation": None,
                    "recovered": None,
                    "ended": "not available yet",
                }
            else:
                row = run_row(name, extra, args.seed, Path(tmp) / f"row-{k}")
            rows.append(row)
            cov = "-" if row["coverage"] is None else f"{100 * row['coverage']:.2f}%"
            sep = "-" if row["min_separation"] is None else f"{row['min_separation']:.3f}"
            extra_txt = ""
            if "collisions_with_stopped" in row:
                extra_txt = f"  ({row['collisions_with_stopped']} with the stopped vehicle)"
            if row["ended"] not in ("completed",):
                extra_txt += f"  [{row['ended']}]"
            print(
                f"{name:40} {row['collisions']!s:>10} {cov:>9} {sep:>8} {row['recovered']!s:>9}{extra_txt}", flush=True
            )
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2) + "\n")


if __name__ == "__main__":
    main()

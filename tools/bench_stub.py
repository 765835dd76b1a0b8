"""How fast the autopilot stub runs a swarm, and what it costs: for 6, 50 and 200 vehicles,

- **lockstep**: simulated seconds per wall second the world holds with a trivial client (one process,
  one UDP socket per vehicle, answering each step's GLOBAL_POSITION_INT with a velocity setpoint at
  once), with the position alone streamed at the period T, and with the barrier sensor too (the
  36-beam DISTANCE_SENSOR ring and ADSB_VEHICLE at T, what a swarm controller asks for);
- **real time** (``--speedup 1``): the stub's CPU, in % of one core, with the same client and streams,
  and the simulated-time rate it held (1.00 = real time).

    python tools/bench_stub.py [--sizes 6,50,200] [--seconds 5]

The valley is the regular one widened with n (as tools/bench_sim.py does); the vehicles fly straight
on at v0x. The stub runs as its own process (`python -m autopilot_stub`), exactly as a runner starts it,
and records its ground truth. For reference, one ArduPilot SITL instance takes about 6 % of a core at
1x, and 3 instances hold only 20x on 2 cores. Linux only (CPU time from /proc).
"""

from __future__ import annotations

import argparse
import os
import selectors
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from pymavlink.dialects.v20 import ardupilotmega as mavlink

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_sim import widened_spec

M = mavlink
ROOT = Path(__file__).resolve().parent.parent
REGULAR = ROOT / "missions" / "regular.yaml"
GPI = M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
CLK_TCK = os.sysconf("SC_CLK_TCK")


def widened(n: int) -> dict[str, Any]:
    """The regular mission with its valley widened so that n UAVs line up across the entrance."""
    return widened_spec(n)


def cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process so far."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


@dataclass
class Figures:
    sim_per_wall: float
    stub_cpu: float  # fraction of one core
    client_cpu: float


class Client:
    """One UDP socket per vehicle; brings every vehicle up, then answers every step at once."""

    def __init__(self, ports: list[int], period_ms: int, sensors: bool) -> None:
        self.n = len(ports)
        self.period_ms = period_ms
        self.sel = selectors.DefaultSelector()
        self.socks = []
        self.mav = M.MAVLink(None, srcSystem=255, srcComponent=190)
        self.parsers = [M.MAVLink(None) for _ in ports]
        for i, port in enumerate(ports):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
            s.connect(("127.0.0.1", port))
            s.setblocking(False)
            self.sel.register(s, selectors.EVENT_READ, i)
            self.socks.append(s)
        self.streams = [GPI, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, M.MAVLINK_MSG_ID_HEARTBEAT]
        if sensors:
            self.streams += [M.MAVLINK_MSG_ID_DISTANCE_SENSOR, M.MAVLINK_MSG_ID_ADSB_VEHICLE]
        self.in_air = [False] * self.n
        self.armed = [False] * self.n
        self.landed = [M.MAV_LANDED_STATE_ON_GROUND] * self.n
        self.sim_ms = 0
        self.answered = [-1] * self.n
        # Straight on along the valley's x (north: the regular mission's bearing is 0) at v0x.
        self.setpoints = [
            M.MAVLink_set_position_target_local_ned_message(0, i + 1, 1, 1, 2503, 0, 0, 0, 1.2, 0, 0, 0, 0, 0, 0, 0)
            for i in range(self.n)
        ]

    def send(self, i: int, msg: object) -> None:
        self.socks[i].send(msg.pack(self.mav))  # type: ignore[attr-defined]
        self.mav.seq = (self.mav.seq + 1) % 256

    def command(self, i: int, cmd: int, *p: float) -> None:
        self.send(i, M.MAVLink_command_long_message(i + 1, 1, cmd, 0, *[*p, *[0.0] * (7 - len(p))]))

    def bring_up(self, timeout_s: float = 120.0) -> None:
        for i in range(self.n):
            self.send(i, M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3))
            for msg_id in self.streams:
                self.command(i, M.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, self.period_ms * 1000)
            self.command(i, M.MAV_CMD_DO_SET_MODE, 1, 4)
        deadline = time.monotonic() + timeout_s
        retry = 0.0
        while not all(self.in_air):
            if time.monotonic() > deadline:
                raise RuntimeError(f"only {sum(self.in_air)} of {self.n} vehicles took off")
            if time.monotonic() > retry:
                retry = time.monotonic() + 0.5
                for i in range(self.n):  # from what the vehicle says, so a disarm is seen and undone
                    if not self.armed[i]:
                        self.command(i, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
                    elif self.landed[i] == M.MAV_LANDED_STATE_ON_GROUND:
                        self.command(i, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10)
            for key, _ in self.sel.select(0.05):
                i = key.data
                for data in self._drain(key.fileobj):  # type: ignore[arg-type]
                    for m in self.parsers[i].parse_buffer(data) or []:
                        kind = m.get_type()
                        if kind == "HEARTBEAT":
                            self.armed[i] = bool(m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
                        elif kind == "EXTENDED_SYS_STATE":
                            self.landed[i] = m.landed_state
                            self.in_air[i] = m.landed_state == M.MAV_LANDED_STATE_IN_AIR
                        elif kind == "GLOBAL_POSITION_INT":
                            self.sim_ms = max(self.sim_ms, m.time_boot_ms)

    @staticmethod
    def _drain(sock: socket.socket) -> list[bytes]:
        out = []
        while True:
            try:
                out.append(sock.recv(65535))
            except BlockingIOError:
                return out

    def fly(self, seconds: float) -> float:
        """Answer every step for ``seconds`` of wall time; return simulated seconds per wall second,
        between the first and the last step answered (so the period does not quantise it)."""
        first: tuple[int, float] | None = None
        last: tuple[int, float] | None = None
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            for key, _ in self.sel.select(0.05):
                i = key.data
                for data in self._drain(key.fileobj):  # type: ignore[arg-type]
                    # Walk the MAVLink 2 frames without decoding them: only the step's position matters.
                    at = 0
                    while at + 12 <= len(data) and data[at] == 0xFD:
                        length = data[at + 1]
                        if data[at + 7] == GPI and data[at + 8] == 0 and data[at + 9] == 0:
                            t = int.from_bytes(data[at + 10 : at + 14], "little")
                            if t % self.period_ms == 0 and t > self.answered[i]:
                                self.answered[i] = t
                                sp = self.setpoints[i]
                                sp.time_boot_ms = t
                                self.send(i, sp)
                                if t > self.sim_ms:
                                    self.sim_ms = t
                                    last = (t, time.monotonic())
                                    first = first or last
                        at += 12 + length
        if first is None or last is None or last[1] <= first[1]:
            return 0.0
        return (last[0] - first[0]) / 1000.0 / (last[1] - first[1])

    def close(self) -> None:
        for s in self.socks:
            s.close()
        self.sel.close()


def start_stub(mission_file: Path, out: Path, *args: str) -> tuple[subprocess.Popen[bytes], list[int]]:
    cmd = [sys.executable, "-m", "autopilot_stub", str(mission_file), "--base-port", "0", "--truth", str(out / "t.csv")]
    proc = subprocess.Popen([*cmd, *args], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    assert proc.stdout is not None
    ports = []
    for raw in proc.stdout:
        line = raw.decode().split()
        if line and line[0] == "vehicle":
            ports.append(int(line[5].rsplit(":", 1)[1]))
        if line and line[0] == "ready":
            return proc, ports
    raise RuntimeError("the stub did not start")


def run(n: int, lockstep: bool, sensors: bool, seconds: float, work: Path) -> Figures:
    mission_file = work / f"widened-{n}.yaml"
    mission_file.write_text(yaml.safe_dump(widened(n)))
    args = ["--lockstep", "--lockstep-timeout", "5"] if lockstep else ["--speedup", "1"]
    # A quick bring-up: the EKF ready at once, a fast climb (neither is what is measured).
    args += ["--param", "STUB_READY_S=0", "--param", "WPNAV_SPEED_UP=1000"]
    proc, ports = start_stub(mission_file, work, *args)
    client = Client(ports, 500, sensors)
    try:
        client.bring_up()
        client.fly(1.0)  # settle
        cpu0, own0, wall0 = cpu_s(proc.pid), time.process_time(), time.monotonic()
        rate = client.fly(seconds)
        wall = time.monotonic() - wall0
        return Figures(rate, (cpu_s(proc.pid) - cpu0) / wall, (time.process_time() - own0) / wall)
    finally:
        client.close()
        proc.terminate()
        proc.wait(timeout=30)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", default="6,50,200", help="vehicle counts (comma-separated)")
    ap.add_argument("--seconds", type=float, default=5.0, help="wall seconds measured per figure")
    args = ap.parse_args()
    sizes = [int(s) for s in args.sizes.split(",")]
    print(f"{'':>9} {'lockstep: sim s per wall s':^30} {'real time 1x: stub CPU (% of a core)':^44}")
    print(
        f"{'vehicles':>9} {'position':>14} {'+ ring, ADSB':>15} {'position':>13} {'+ ring, ADSB':>15} "
        f"{'held x':>8} {'per vehicle':>12}"
    )
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for n in sizes:
            lock = run(n, True, False, args.seconds, work)
            lock_s = run(n, True, True, args.seconds, work)
            rt = run(n, False, False, args.seconds, work)
            rt_s = run(n, False, True, args.seconds, work)
            print(
                f"{n:>9} {lock.sim_per_wall:>14.1f} {lock_s.sim_per_wall:>15.1f} {100 * rt.stub_cpu:>12.1f}% "
                f"{100 * rt_s.stub_cpu:>14.1f}% {rt_s.sim_per_wall:>8.2f} {100 * rt_s.stub_cpu / n:>11.2f}%",
                flush=True,
            )
            print(
                f"{'':>9} (stub CPU in lockstep: {100 * lock.stub_cpu:.0f}% / {100 * lock_s.stub_cpu:.0f}% of a core; "
                f"client {100 * lock.client_cpu:.0f}% / {100 * lock_s.client_cpu:.0f}%)",
                flush=True,
            )


if __name__ == "__main__":
    main()

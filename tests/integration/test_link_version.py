"""The MAVLink version is a parameter of the link, not the MAVLINK20 environment variable pymavlink reads when
it is imported: a process without the variable speaks MAVLink 2 (and signs), and nothing sets the variable."""

from __future__ import annotations

import os
import socket
import subprocess
import sys

CHILD = """
import os, sys
from swarm.mavlink import link
from swarm.mavlink import provision  # imports pymavlink too: must not set the variable either
port, version = int(sys.argv[1]), int(sys.argv[2])
conn = link.connection(f"udpout:127.0.0.1:{port}", mavlink_version=version, source_system=255)
conn.mav.heartbeat_send(link.mavlink.MAV_TYPE_GCS, link.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
print(conn.WIRE_PROTOCOL_VERSION, "MAVLINK20" in os.environ)
"""


def sent(version: int) -> tuple[bytes, str]:
    """The first datagram a fresh process sends with ``mavlink_version=version``, and what it printed."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        s.settimeout(30)
        env = {k: v for k, v in os.environ.items() if k != "MAVLINK20"}
        proc = subprocess.run(
            [sys.executable, "-c", CHILD, str(s.getsockname()[1]), str(version)],
            env=env,
            capture_output=True,
            text=True,
            timeout=60,
            check=True,
        )
        return s.recv(300), proc.stdout.strip()


def test_mavlink_2_without_the_environment_variable_and_1_when_asked() -> None:
    frame, said = sent(2)
    assert frame[0] == 0xFD and said == "2.0 False"  # MAVLink 2's magic; the variable still unset
    frame, said = sent(1)
    assert frame[0] == 0xFE and said == "1.0 False"

"""`autopilot-stub` command line (the MAVLink world arrives with issue 3)."""

from __future__ import annotations

import sys
from collections.abc import Sequence


def main(argv: Sequence[str] | None = None) -> int:
    print("autopilot-stub: the MAVLink world is not built yet", file=sys.stderr)
    return 2

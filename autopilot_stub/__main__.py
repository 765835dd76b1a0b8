"""`python -m autopilot_stub`: the same as the `autopilot-stub` console script."""

from __future__ import annotations

import sys

from autopilot_stub.cli import main

sys.exit(main())

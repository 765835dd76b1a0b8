from __future__ import annotations

from pathlib import Path

import pytest

from swarm.mission import loader as mission

ROOT = Path(__file__).resolve().parent.parent
MISSIONS = ROOT / "missions"


@pytest.fixture(scope="session")
def regular() -> mission.Mission:
    return mission.load(MISSIONS / "regular.yaml")

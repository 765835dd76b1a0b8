from __future__ import annotations

from pathlib import Path

import pytest

from swarm.mission import loader as mission

ROOT = Path(__file__).resolve().parent.parent
MISSIONS = ROOT / "missions"

# The order tests are handed to pytest-xdist's workers in (bin/test runs them on every core): the longest
# kinds first, so that the last test to start is a short one and the workers finish together. A directory's
# tests are long or short as a kind (the scenarios fly whole missions, the integration and chaos tests start
# real processes, the unit tests mostly do not), which keeps the order right as tests are added.
_ORDER = ("tests/scenarios/", "tests/integration/", "tests/chaos/", "tests/unit/")


def _rank(item: pytest.Item) -> int:
    path = item.nodeid
    return next((k for k, prefix in enumerate(_ORDER) if path.startswith(prefix)), len(_ORDER))


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    # Tests that share a module-scoped fixture (a flight made once and read by several tests) run on one
    # worker, so that the fixture is made once: an xdist group per module (`--dist loadgroup`).
    for item in items if config.pluginmanager.hasplugin("xdist") else ():
        info = getattr(item, "_fixtureinfo", None)
        defs = info.name2fixturedefs.values() if info is not None else ()
        if any(d[-1].scope == "module" for d in defs if d):
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::", 1)[0]))
    items.sort(key=_rank)  # stable: within a kind, the order of the files


@pytest.fixture(scope="session")
def regular() -> mission.Mission:
    return mission.load(MISSIONS / "regular.yaml")

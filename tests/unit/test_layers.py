"""The packages are layers: each imports only the packages below it, and no two import each other.

The order, lowest first, is ``LAYERS``. Every module of ``swarm`` and ``autopilot_stub`` is read with
``ast`` (nothing is imported, so a lazy import inside a function counts as much as one at the top) and each
import of one of our modules is checked against it: a package may import itself and the packages below it,
nothing above. A module directly in ``swarm/`` other than ``__init__``, ``__main__`` and ``cli`` has no layer
and fails too: a new module finds its place in a package. Circles between packages are looked for on their
own, over the graph of what imports what, so the check still holds if ``LAYERS`` is ever edited wrongly.
"""

from __future__ import annotations

import ast
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

from tests.conftest import ROOT

# Lowest first. A package may import those before it in this tuple, never one after it.
LAYERS = (
    "swarm.core",
    "swarm.io",
    "swarm.net",
    "swarm.mission",
    "autopilot_stub",
    "swarm.mavlink",
    "swarm.node",
    "swarm.run",
    "swarm.study",
    "swarm.cli",
)
# The package roots themselves: swarm/__init__.py (the version) and swarm/__main__.py (python -m swarm).
ROOT_MODULES = {"swarm": "swarm", "swarm.__main__": "swarm.cli"}
OURS = ("swarm", "autopilot_stub")


def module_name(path: Path, root: Path) -> str:
    """``swarm/core/law.py`` -> ``swarm.core.law``; a package's ``__init__.py`` is the package."""
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imported_modules(source: str, name: str, is_package: bool) -> set[str]:
    """The modules of ours that a module's source imports (anywhere in it, relative imports resolved)."""
    found: set[str] = set()
    package = name if is_package else name.rpartition(".")[0]
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                module = ".".join([*base, node.module] if node.module else base)
            else:
                module = node.module or ""
            # `from swarm.core import law` imports swarm.core.law; `from swarm.core.law import step` swarm.core.law.
            found.add(module)
            found.update(f"{module}.{a.name}" for a in node.names if a.name != "*")
    return {m for m in found if m.split(".")[0] in OURS}


def layer_of(module: str, layers: Sequence[str] = LAYERS) -> str | None:
    """The layer a module belongs to (the longest layer name it starts with), None if it has none."""
    if module in ROOT_MODULES:
        return ROOT_MODULES[module]
    best = None
    for layer in layers:
        if (module == layer or module.startswith(layer + ".")) and (best is None or len(layer) > len(best)):
            best = layer
    return best


def violations(graph: Mapping[str, Iterable[str]], layers: Sequence[str] = LAYERS) -> list[str]:
    """What breaks the layering in ``graph`` (module -> the modules it imports): a module with no layer, an
    import of a layer above the importer's, and every circle between layers."""
    rank = {layer: i for i, layer in enumerate(layers)}
    rank["swarm"] = -1  # swarm/__init__.py: anyone may read the version
    found: list[str] = []
    edges: dict[str, set[str]] = {}
    for module, imports in sorted(graph.items()):
        mine = layer_of(module, layers)
        if mine is None:
            found.append(f"{module}: in no layer (move it into one of {', '.join(layers)})")
            continue
        for target in sorted(imports):
            theirs = layer_of(target, layers)
            if theirs is None or theirs == "swarm" or theirs == mine:
                continue  # an unknown name is a name inside a module (from swarm.core.law import step)
            edges.setdefault(mine, set()).add(theirs)
            if rank[theirs] > rank[mine]:
                found.append(f"{module} ({mine}) imports {target} ({theirs}), a layer above it")
    found += [f"circle between packages: {' -> '.join(c)}" for c in circles(edges)]
    return found


def circles(edges: Mapping[str, Iterable[str]]) -> list[list[str]]:
    """One circle through each strongly connected group of more than one node (or a node onto itself)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    groups: list[list[str]] = []

    def visit(v: str) -> None:  # Tarjan's algorithm; a handful of nodes, recursion is fine
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(edges.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                group.append(w)
                if w == v:
                    break
            if len(group) > 1 or v in edges.get(v, ()):
                groups.append(sorted(group))

    for v in sorted(set(edges) | {w for ws in edges.values() for w in ws}):
        if v not in index:
            visit(v)
    return [[*g, g[0]] for g in groups]


def import_graph(root: Path = ROOT) -> dict[str, set[str]]:
    """Every module of ours and the modules of ours it imports."""
    graph: dict[str, set[str]] = {}
    for top in OURS:
        for path in sorted((root / top).rglob("*.py")):
            name = module_name(path, root)
            graph[name] = imported_modules(path.read_text(encoding="utf-8"), name, path.name == "__init__.py")
    return graph


def test_every_package_imports_only_the_ones_below_it() -> None:
    graph = import_graph()
    assert "swarm.core.law" in graph and "autopilot_stub.world" in graph  # the walk found the code
    assert violations(graph) == []


def test_the_stub_stands_on_the_core_io_net_and_the_mission_loader_only() -> None:
    allowed = ("swarm.core", "swarm.io", "swarm.net.keys", "swarm.net.signing", "swarm.mission", "autopilot_stub")
    used = {
        target
        for module, imports in import_graph().items()
        if module.startswith("autopilot_stub")
        for target in imports
        if not any(target == a or target.startswith(a + ".") for a in allowed)
        and target not in ("swarm", "swarm.net")  # the packages themselves: `from swarm.net import keys`
    }
    assert used == set()
    # Its sensor ranges come from the mission, not from the law's roles.
    world = (ROOT / "autopilot_stub" / "world.py").read_text(encoding="utf-8")
    assert "roles" not in world


def test_the_checker_finds_an_import_upwards_a_circle_and_a_module_without_a_layer() -> None:
    clean = {
        "swarm.core.law": {"swarm.core.geometry", "swarm.core.geometry.wrap"},
        "swarm.io.results": {"swarm.core.metrics", "swarm"},
        "swarm.mission.loader": {"swarm.net.faults", "swarm.io.readfile"},
        "autopilot_stub.world": {"swarm.mission.loader", "swarm.core.law"},
        "swarm.run.sim": {"swarm.node.planned", "autopilot_stub.sensors"},
    }
    assert violations(clean) == []
    planted = {**clean, "swarm.core.metrics": {"swarm.mission.loader"}}  # the circle issue 12 found
    found = violations(planted)
    assert "swarm.core.metrics (swarm.core) imports swarm.mission.loader (swarm.mission), a layer above it" in found
    assert any(f.startswith("circle between packages: ") and "swarm.core" in f for f in found)
    stub_up = {**clean, "autopilot_stub.world": {"swarm.node.controller"}}
    assert violations(stub_up) == [
        "autopilot_stub.world (autopilot_stub) imports swarm.node.controller (swarm.node), a layer above it"
    ]
    loose = {**clean, "swarm.events": {"swarm.core.law"}}
    assert violations(loose) == [
        "swarm.events: in no layer (move it into one of " + ", ".join(LAYERS) + ")",
    ]


def test_a_circle_is_found_even_when_the_layers_are_listed_wrongly() -> None:
    # Two packages importing each other break the order one way or the other; the circle is named as well.
    graph = {"swarm.net.peers": {"swarm.io.results"}, "swarm.io.results": {"swarm.net.peers"}}
    found = violations(graph)
    assert "circle between packages: swarm.io -> swarm.net -> swarm.io" in found
    assert circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c", "a"]]
    assert circles({"a": {"b"}, "b": set()}) == []


def test_imports_are_read_from_the_source_lazy_and_relative_ones_included() -> None:
    source = (
        "from swarm.core import law, geometry as g\n"
        "import numpy\n"
        "def f():\n"
        "    from swarm.run import runner\n"
        "from .sibling import thing\n"
    )
    found = imported_modules(source, "swarm.node.controller", is_package=False)
    assert {"swarm.core.law", "swarm.core.geometry", "swarm.run.runner", "swarm.node.sibling"} <= found
    assert violations({"swarm.node.controller": found}) == [
        "swarm.node.controller (swarm.node) imports swarm.run (swarm.run), a layer above it",
        "swarm.node.controller (swarm.node) imports swarm.run.runner (swarm.run), a layer above it",
    ]

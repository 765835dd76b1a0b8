"""Every public function of the pure core has a docstring: the API reference (docs/api/) is made from them.

Public: a name without a leading underscore, defined in the module itself (an imported function is documented
where it is defined). CORE_MODULES is every module of the swarm.core package, found at the start.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import types

import pytest

import swarm.core

# The pure core: every module of swarm.core (the law, geometry, border expressions, the heading frame, the
# plan, the border guard, the measures of a flight, the safety filter, ...).
CORE_MODULES = tuple(sorted(f"swarm.core.{m.name}" for m in pkgutil.iter_modules(swarm.core.__path__)))


def undocumented(module: types.ModuleType) -> list[str]:
    """The public functions defined in `module` whose docstring is missing or blank."""
    return sorted(
        name
        for name, value in vars(module).items()
        if not name.startswith("_")
        and inspect.isfunction(value)
        and value.__module__ == module.__name__
        and not (value.__doc__ or "").strip()
    )


@pytest.mark.parametrize("name", CORE_MODULES)
def test_every_public_function_of_the_core_has_a_docstring(name: str) -> None:
    module = importlib.import_module(name)
    assert undocumented(module) == [], f"{name}: public functions without a docstring"


def test_the_check_finds_a_function_without_one_and_leaves_the_rest_alone() -> None:
    elsewhere = types.ModuleType("elsewhere")
    exec("def imported() -> None:\n    pass\n", elsewhere.__dict__)
    module = types.ModuleType("probe")
    source = '''
def documented() -> None:
    """Here for a reason."""

def bare() -> None:
    pass

def blank() -> None:
    """   """

def _private() -> None:
    pass

class Thing:
    def method(self) -> None:
        pass
'''
    exec(compile(source, "probe.py", "exec"), module.__dict__)
    module.imported = elsewhere.imported
    # imported is checked where it is defined, _private is private, Thing is a class.
    assert undocumented(module) == ["bare", "blank"]

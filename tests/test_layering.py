"""The package's layers: math (no pydrake) <- systems <- the application (composition, station, simulation, CLI).

drake_afc/validation.py and drake_afc/kernel_cache.py (the numba cache's plumbing) are the bottom layer (they import
nothing of the package, nor pydrake); drake_afc/math/** imports neither pydrake nor drake_afc.systems nor the
application; drake_afc/systems/** imports nothing of the application. Imports inside functions count too.
"""

import ast
import importlib
import inspect
from pathlib import Path

import pytest
from pydrake.systems.framework import LeafSystem

PACKAGE = Path(__file__).resolve().parents[1] / "drake_afc"
BOTTOM = ("validation", "kernel_cache")
APPLICATION = sorted(p.stem for p in PACKAGE.glob("*.py") if p.stem not in ("__init__", *BOTTOM))


def _imports(path: Path) -> set[str]:
    """Every module ``path`` imports (absolute names; ``from a import b`` gives a.b as well as a)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, f"{path}: relative import"
            names.add(node.module)
            names.update(f"{node.module}.{alias.name}" for alias in node.names)
    return names


def _modules(sub: str) -> list[Path]:
    return sorted((PACKAGE / sub).glob("**/*.py"))


def _application(name: str) -> bool:
    return name == "drake_afc" or any(name == f"drake_afc.{m}" or name.startswith(f"drake_afc.{m}.")
                                      for m in APPLICATION)


def test_the_layers_exist():
    assert _modules("math") and _modules("systems") and {"diagram", "station"} <= set(APPLICATION)


@pytest.mark.parametrize("path", _modules("math"), ids=lambda p: p.name)
def test_math_is_pydrake_free_and_imports_only_math(path):
    bad = sorted(n for n in _imports(path)
                 if n.split(".")[0] == "pydrake" or n.startswith("drake_afc.systems") or _application(n))
    assert not bad, f"{path.name} imports {bad}"


@pytest.mark.parametrize("path", _modules("systems"), ids=lambda p: p.name)
def test_systems_import_no_application_module(path):
    bad = sorted(n for n in _imports(path) if _application(n))
    assert not bad, f"{path.name} imports {bad}"


@pytest.mark.parametrize("name", BOTTOM)
def test_the_bottom_layer_imports_nothing_of_the_package(name):
    bad = sorted(n for n in _imports(PACKAGE / f"{name}.py") if n.split(".")[0] in ("drake_afc", "pydrake"))
    assert not bad, f"{name}.py imports {bad}"


@pytest.mark.parametrize("path", _modules("systems"), ids=lambda p: p.name)
def test_systems_define_at_most_one_leaf_system_per_module(path):
    module = importlib.import_module(f"drake_afc.systems.{path.stem}")
    defined = [name for name, obj in inspect.getmembers(module, inspect.isclass)
               if issubclass(obj, LeafSystem) and obj.__module__ == module.__name__]
    assert len(defined) <= 1, f"{path.name} defines {defined}"

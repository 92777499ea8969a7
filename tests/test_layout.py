"""The package layout: which package may import which, and no alias packages."""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest


def test_the_removed_alias_packages_stay_removed():
    """``agents.imve_dqn`` and ``agents.maddpg`` were aliases of ``agents.upper`` / ``agents.lower``
    for a layout no release had; a zip that names a class under them still loads through the safe
    loader's own map (``tests/test_safe_load.py::test_a_zip_saved_under_the_old_module_paths_loads``)."""
    for old in ("agents.imve_dqn", "agents.maddpg"):
        with pytest.raises(ModuleNotFoundError):
            importlib.import_module(old)


ROOT = Path(__file__).resolve().parents[1]
#: package -> the packages of this repository it may import (besides itself)
ALLOWED = {
    "swarm_gym": set(),
    "agents.common": {"swarm_gym"},
    "agents.upper": {"swarm_gym", "agents.common"},
    "agents.lower": {"swarm_gym", "agents.common"},
    "agents.inference": {"swarm_gym", "agents.common"},
    "agents.hrl": {"swarm_gym", "agents.common", "agents.upper", "agents.lower", "agents.inference"},
    "agents.deploy": {"swarm_gym", "agents.common", "agents.upper", "agents.lower", "agents.inference", "agents.hrl"},
    "agents.itm": {"swarm_gym", "agents.common", "agents.upper", "agents.lower", "agents.inference", "agents.hrl",
                   "agents.deploy"},
    "agents.baselines": {"swarm_gym", "agents.common", "agents.upper", "agents.lower", "agents.inference",
                         "agents.hrl", "agents.deploy", "agents.itm"},
    "agents.evaluation": {"swarm_gym", "agents.common", "agents.upper", "agents.lower", "agents.inference",
                          "agents.hrl", "agents.deploy", "agents.itm", "agents.baselines"},
    "agents.reproduce": {"swarm_gym", "agents.common", "agents.upper", "agents.lower", "agents.inference",
                         "agents.hrl", "agents.deploy", "agents.itm", "agents.baselines", "agents.evaluation"},
    "agents.zoo": {"swarm_gym", "agents.common", "agents.upper", "agents.lower", "agents.inference", "agents.hrl",
                   "agents.deploy", "agents.itm"},
    "agents.tune": {"swarm_gym", "agents.common", "agents.upper", "agents.lower", "agents.inference", "agents.hrl",
                    "agents.deploy", "agents.itm", "agents.baselines", "agents.evaluation"},
    "agents.cli": {"swarm_gym", "agents.common", "agents.upper", "agents.lower", "agents.inference", "agents.hrl",
                   "agents.deploy", "agents.itm", "agents.baselines", "agents.evaluation", "agents.reproduce",
                   "agents.zoo", "agents.tune"},
}


def _package(module: str) -> str | None:
    """The entry of ALLOWED that ``module`` belongs to (None: outside the layering, e.g. numpy)."""
    parts = module.split(".")
    for n in (2, 1):
        if ".".join(parts[:n]) in ALLOWED:
            return ".".join(parts[:n])
    return "tests/bench" if parts[0] in ("tests", "bench") else None


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
    return out


def test_benchmarks_never_import_the_tests():
    """Tests import benchmarks (and ``bench.reference``), never the other way: no circle between them."""
    bad = [f"{path.relative_to(ROOT)} imports {module}" for path in sorted((ROOT / "bench").rglob("*.py"))
           for module in _imports(path) if module == "tests" or module.startswith("tests.")]
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_imports_point_one_way(package):
    folder = ROOT.joinpath(*package.split("."))
    assert folder.is_dir(), folder
    bad = []
    for path in sorted(folder.rglob("*.py")):
        for module in _imports(path):
            target = _package(module)
            if target is not None and target != package and target not in ALLOWED[package]:
                bad.append(f"{path.relative_to(ROOT)} imports {module}")
    assert not bad, "\n".join(bad)


def _modules(package: str) -> dict[str, Path]:
    """The modules of ``package`` (subpackages included), by dotted name."""
    folder = ROOT.joinpath(*package.split("."))
    out = {}
    for path in sorted(folder.rglob("*.py")):
        parts = path.relative_to(ROOT).with_suffix("").parts
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


def _module_imports(path: Path, known: dict[str, Path]) -> set[str]:
    """The modules of ``known`` that ``path`` imports anywhere in it: at the top, inside a function,
    or under ``if TYPE_CHECKING:`` (``from PACKAGE import MODULE`` imports MODULE, not the package's
    ``__init__``; ``from PACKAGE import NAME`` imports the ``__init__``)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names if alias.name in known)
        elif isinstance(node, ast.ImportFrom) and node.module in known and node.level == 0:
            out.update(f"{node.module}.{alias.name}" if f"{node.module}.{alias.name}" in known else node.module
                       for alias in node.names)
    return out


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import circle of ``graph`` (module -> the modules it imports), as a path; None if none."""
    done: set[str] = set()

    def visit(module: str, path: list[str]) -> list[str] | None:
        if module in path:
            return path[path.index(module):] + [module]
        if module in done:
            return None
        for target in sorted(graph[module]):
            found = visit(target, [*path, module])
            if found:
                return found
        done.add(module)
        return None

    for module in sorted(graph):
        found = visit(module, [])
        if found:
            return found
    return None


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_no_import_circle_inside_a_package(package):
    """The modules of a package import one another one way, counting the imports inside functions
    and those under ``if TYPE_CHECKING:`` (a circle there is a design one, even where it runs)."""
    known = _modules(package)
    graph = {m: _module_imports(path, known) - {m, package} for m, path in known.items()}
    cycle = _cycle(graph)
    assert cycle is None, " -> ".join(cycle)


@pytest.mark.parametrize("package", ["agents.hrl", "agents.deploy"])
def test_the_runtime_and_deployment_import_no_training(package):
    """The policy that plays (``agents.hrl``) and the files and bundle that ship it (``agents.deploy``)
    need nothing of the integration training method (``agents.itm``)."""
    bad = [f"{path.relative_to(ROOT)} imports {module}" for path in _modules(package).values()
           for module in _imports(path) if module == "agents.itm" or module.startswith("agents.itm.")]
    assert not bad, "\n".join(bad)

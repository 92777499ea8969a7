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
                    "agents.deploy", "agents.itm", "agents.evaluation"},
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

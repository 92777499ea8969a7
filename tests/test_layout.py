"""The package layout: the deprecated ``agents.imve_dqn`` / ``agents.maddpg`` names still resolve."""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest


@pytest.mark.parametrize("old, new", [
    ("agents.imve_dqn.imve_dqn", "agents.upper.imve_dqn"),
    ("agents.imve_dqn.policies", "agents.upper.policies"),
    ("agents.imve_dqn.buffers", "agents.upper.buffers"),
    ("agents.maddpg.maddpg", "agents.lower.maddpg"),
    ("agents.maddpg.policies", "agents.lower.policies"),
    ("agents.maddpg.buffers", "agents.lower.buffers"),
    ("agents.maddpg.pretrain", "agents.lower.pretrain"),
])
def test_old_module_names_are_the_new_modules(old, new):
    assert importlib.import_module(old) is importlib.import_module(new)


def test_old_package_names_export_the_algorithms():
    from agents.imve_dqn import IMVEDQN, SwarmQPolicy
    from agents.lower import MADDPG as NEW_MADDPG
    from agents.maddpg import MADDPG, MADDPGPolicy
    from agents.upper import IMVEDQN as NEW_IMVEDQN

    assert MADDPG is NEW_MADDPG and IMVEDQN is NEW_IMVEDQN
    assert MADDPGPolicy.__module__ == "agents.lower.policies" and SwarmQPolicy.__module__ == "agents.upper.policies"


def test_class_named_under_an_old_module_path_resolves():
    """SB3 zips name the policy class by module path; one saved before the move names the old one,
    which resolves (as pickle's ``find_class`` would, by import and attribute) to the same class. The
    safe loader maps the old paths itself (``tests/test_safe_load.py``)."""
    import importlib

    from agents.lower.policies import MADDPGPolicy

    assert importlib.import_module("agents.maddpg.policies").MADDPGPolicy is MADDPGPolicy


ROOT = Path(__file__).resolve().parents[1]
#: package -> the packages of this repository it may import (besides itself)
ALLOWED = {
    "swarm_gym": set(),
    "agents.common": {"swarm_gym"},
    "agents.upper": {"swarm_gym", "agents.common"},
    "agents.lower": {"swarm_gym", "agents.common"},
    "agents.inference": {"swarm_gym", "agents.common"},
    "agents.hrl": {"swarm_gym", "agents.common", "agents.upper", "agents.lower", "agents.inference"},
    "agents.baselines": {"swarm_gym", "agents.common", "agents.upper", "agents.lower", "agents.inference",
                         "agents.hrl"},
    "agents.evaluation": {"swarm_gym", "agents.common", "agents.upper", "agents.lower", "agents.inference",
                          "agents.hrl", "agents.baselines"},
    "agents.reproduce": {"swarm_gym", "agents.common", "agents.upper", "agents.lower", "agents.inference",
                         "agents.hrl", "agents.baselines", "agents.evaluation"},
    "agents.zoo": {"swarm_gym", "agents.common", "agents.upper", "agents.lower", "agents.inference", "agents.hrl"},
    "agents.tune": {"swarm_gym", "agents.common", "agents.upper", "agents.lower", "agents.inference", "agents.hrl",
                    "agents.evaluation"},
    "agents.cli": {"swarm_gym", "agents.common", "agents.upper", "agents.lower", "agents.inference", "agents.hrl",
                   "agents.baselines", "agents.evaluation", "agents.reproduce", "agents.zoo", "agents.tune"},
}


def _package(module: str) -> str | None:
    """The entry of ALLOWED that ``module`` belongs to (None: outside the layering, e.g. numpy)."""
    parts = module.split(".")
    for n in (2, 1):
        if ".".join(parts[:n]) in ALLOWED:
            return ".".join(parts[:n])
    if ".".join(parts[:2]) in ("agents.imve_dqn", "agents.maddpg"):
        return "deprecated alias"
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

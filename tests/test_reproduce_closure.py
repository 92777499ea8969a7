"""agents/reproduce/closure.py: the modules of agents and swarm_gym that a module imports or names."""

from __future__ import annotations

from pathlib import Path

from agents.reproduce.closure import import_closure, imported_names, module_file

ROOT = Path(__file__).resolve().parents[1]


def test_imports_relative_imports_and_module_names_count() -> None:
    source = '''
import numpy as np
import swarm_gym.engine
from agents.itm import config
from . import keys
from .jobs import Job


def f():
    from agents.upper.ensemble import GaussianEnsemble   # inside a function
    return "agents.lower.maddpg", "agents.reproduce.eval_jobs:eval_job", "not.agents", "agents thing"
'''
    names = imported_names(source, "agents.reproduce.tasks", is_package=False)
    assert {"swarm_gym.engine", "agents.itm", "agents.itm.config", "agents.reproduce", "agents.reproduce.keys",
            "agents.reproduce.jobs", "agents.upper.ensemble", "agents.lower.maddpg",
            "agents.reproduce.eval_jobs"} <= names
    assert not any(n.startswith(("numpy", "not")) or " " in n for n in names)
    # a package's relative import is relative to the package itself
    assert "agents.itm.config" in imported_names("from .config import ITMConfig", "agents.itm", is_package=True)


def test_closure_follows_imports_and_parent_packages_and_stops_where_told() -> None:
    assert module_file("agents.itm", ROOT) == ROOT / "agents/itm/__init__.py"
    assert module_file("agents.itm.config", ROOT) == ROOT / "agents/itm/config.py"
    assert module_file("agents.itm.nothing", ROOT) is None
    reached = import_closure(["agents.itm.config"], ROOT)
    assert {"agents", "agents.itm", "agents.itm.config", "agents.upper.hyperparameters"} <= set(reached)
    assert "agents.itm.cross" not in reached
    stopped = import_closure(["agents.reproduce.jobs"], ROOT, expand=lambda p: p.name != "__init__.py")
    assert "agents.reproduce" in stopped and "agents.reproduce.tables" not in stopped   # the package is not followed

"""What an install brings: the base requirements cover what every training run imports, each
missing optional package is a one-line error naming its extra. The install itself, into a fresh
virtual environment and used from outside the checkout, is tests/test_install.py (make test-install)."""

from __future__ import annotations

import ast
import configparser
import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("swarm_gym", "agents", "zoo_configs")


def package_files() -> set[str]:
    """The files of the packages as an install must hold them: git's files (tracked, or new and not
    ignored) where there is a checkout, else every non-cache file under the package folders."""
    try:
        out = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", *PACKAGES], cwd=ROOT,
                             capture_output=True, text=True, check=True)
        files = set(out.stdout.split())
    except (OSError, subprocess.CalledProcessError):
        files = {str(p.relative_to(ROOT)) for pkg in PACKAGES for p in (ROOT / pkg).rglob("*")
                 if p.is_file() and "__pycache__" not in p.parts}
    assert "swarm_gym/fitted_presets.json" in files
    return files


def setup_cfg() -> configparser.ConfigParser:
    cfg = configparser.ConfigParser()
    cfg.read(ROOT / "setup.cfg")
    return cfg


def requirement_names(text: str) -> set[str]:
    """The distribution names of a setup.cfg requirement list (comments and versions dropped)."""
    lines = (line.split("#")[0].strip() for line in text.splitlines())
    return {re.split(r"[<>=!~\[; ]", line)[0].lower() for line in lines if line and not line.startswith("%")}


def test_the_base_install_brings_what_every_training_run_logs_with():
    """A training run writes TensorBoard logs (SB3's logger through torch.utils.tensorboard), so
    tensorboard is a base requirement, not a test extra's."""
    base = requirement_names(setup_cfg()["options"]["install_requires"])
    assert {"tensorboard", "torch", "stable-baselines3", "gymnasium", "pyyaml"} <= base


def _require_calls() -> list[tuple[str, list[str], str | None]]:
    """(file, modules, extra) of every ``require(NEEDED_FOR, *MODULES, extra=...)`` call in agents/."""
    calls = []
    for path in sorted((ROOT / "agents").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "require":
                modules = [a.value for a in node.args[1:] if isinstance(a, ast.Constant)]
                extra = next((k.value.value for k in node.keywords if k.arg == "extra"), None)
                calls.append((path.name, modules, extra))
    return calls


def test_every_extra_the_code_names_brings_its_packages():
    """Each ``require(..., extra=NAME)`` names an extra of setup.cfg that holds the packages it
    checks; each one without an extra checks packages of the base install."""
    from agents.common.extras import DISTRIBUTIONS

    cfg = setup_cfg()
    extras = {name: requirement_names(text) for name, text in cfg["options.extras_require"].items()}
    base = requirement_names(cfg["options"]["install_requires"])
    calls = _require_calls()
    assert {(f, extra) for f, _, extra in calls} >= {("export.py", "deploy"), ("bundle.py", "deploy"),
                                                      ("extras.py", None)}
    for where, modules, extra in calls:
        for module in modules:
            package = DISTRIBUTIONS.get(module, module.split(".")[0])
            assert package in (extras[extra] if extra else base), (where, module, extra)


def test_a_missing_package_is_one_line_naming_its_extra():
    from agents.common.extras import MissingPackageError, require

    with pytest.raises(MissingPackageError) as exc:
        require("the thing", "json", "no_such_package_of_swarm_hrl", "no_such_other.module", extra="deploy")
    message = str(exc.value)
    assert "\n" not in message and isinstance(exc.value, ValueError) and isinstance(exc.value, ImportError)
    assert message.startswith("the thing needs no_such_package_of_swarm_hrl and no_such_other, the 'deploy' extra, "
                              "which are not installed: pip install -c constraints.txt '.[deploy]' in the swarm-hrl "
                              "checkout (No module named 'no_such_package_of_swarm_hrl'; ")
    with pytest.raises(MissingPackageError, match="^the thing needs no_such_package_of_swarm_hrl, a dependency of "
                                                  "swarm-hrl, which is not installed: pip install "
                                                  "no_such_package_of_swarm_hrl "):
        require("the thing", "no_such_package_of_swarm_hrl")
    require("the thing", "json", "csv", extra="deploy")                 # installed: nothing happens


def test_the_packaged_configs_ship_with_the_package():
    cfg = setup_cfg()
    assert "zoo_configs" in cfg["options.packages.find"]["include"].split()
    assert cfg["options.package_data"]["zoo_configs"].split() == ["*.yml"]
    assert {f for f in package_files() if f.startswith("zoo_configs/")} == {
        "zoo_configs/__init__.py", "zoo_configs/imvedqn.yml", "zoo_configs/itm.yml", "zoo_configs/maddpg.yml"}


def test_the_fitted_presets_ship_with_the_package():
    """The presets' table is data, not code: setup.cfg installs it, and it is the only data file of
    swarm_gym (an install that lacked it would have presets without their fitted values)."""
    from swarm_gym.fitted import FITTED_PATH

    cfg = setup_cfg()
    assert cfg["options.package_data"]["swarm_gym"].split() == [FITTED_PATH.name]
    data = {f for f in package_files() if f.startswith("swarm_gym/") and not f.endswith(".py")}
    assert data == {f"swarm_gym/{FITTED_PATH.name}"}
    assert not [f for f in package_files() if f.endswith("_fitted.py")]          # the generated module is gone

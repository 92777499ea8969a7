"""A user's install, as README's 'Install' gives it: ``pip install -c constraints.txt CHECKOUT``
(non-editable) into a fresh virtual environment, then the commands run from a folder outside the
checkout. First the base package alone: a tiny ``train`` (TensorBoard logs included) from the
packaged ``itm.yml`` named by its file name, and ``export`` refused in one line naming the
``deploy`` extra; then ``.[deploy,zoo]``: ``export``, ``eval`` of the run and of its bundle (the
same table on the same instances), ``render`` and the rl-zoo3 launcher with ``--conf-file
imvedqn.yml``.

Minutes of pip and training: ``make test-install`` (``-m install``), a step of ``.ci/run`` after
the default suite, which leaves these tests out.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.test_packaging import PACKAGES, package_files

pytestmark = pytest.mark.install

ROOT = Path(__file__).resolve().parents[1]
#: tests/test_itm.py's TINY budgets, as ``train --set`` options over the packaged itm.yml
TINY_SET = ["e_pu=20", "e_pl=1", "e_c=2", "lower_envs=2", "checkpoint_every=1", "n_instances=10", "n_worlds=1",
            "lower_warm_start_steps=20", "lower_warm_start_updates=20", "overrides.max_steps=40",
            "upper_kwargs.learning_starts=20", "upper_kwargs.batch_size=16", "upper_kwargs.buffer_size=5000",
            "upper_kwargs.imve_starts=2", "upper_kwargs.ensemble_gradient_steps=0",
            'upper_kwargs.policy_kwargs={"net_arch": [16]}', "ensemble.n_members=3", "ensemble.hidden_sizes=[16, 16]",
            "imitation_iterations=1", "imitation_games=2", "imitation_updates=20", "cross_guard_instances=0"]
N_EVAL = 4
TIMEOUT = 1800
#: where torch comes from (README's first pip line; the Makefile exports it): empty, pip's default index
TORCH_INDEX = os.environ.get("TORCH_INDEX", "https://download.pytorch.org/whl/cpu")


class Venv:
    """A fresh virtual environment, and a folder outside the checkout to run its commands in."""

    def __init__(self, root: Path) -> None:
        self.root, self.work = root / "venv", root / "work"
        self.work.mkdir()
        self.env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")}
        self.env.update(OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
        res = self.run(getattr(sys, "_base_executable", sys.executable), "-m", "venv", self.root)
        assert res.returncode == 0, res.stderr

    @property
    def python(self) -> Path:
        return self.root / "bin" / "python"

    def run(self, *cmd: object) -> subprocess.CompletedProcess:
        return subprocess.run([str(c) for c in cmd], cwd=self.work, env=self.env, capture_output=True, text=True,
                              timeout=TIMEOUT)

    def pip(self, *args: object) -> None:
        res = self.run(self.python, "-m", "pip", *args)
        assert res.returncode == 0, res.stderr[-3000:]

    def cli(self, *args: object) -> subprocess.CompletedProcess:
        return self.run(self.root / "bin" / "swarm-hrl", *args)

    def has(self, module: str) -> bool:
        return self.run(self.python, "-c", f"import {module}").returncode == 0


def error_line(res: subprocess.CompletedProcess, command: str) -> str:
    """The one line that a refused command printed (exit status 2, no traceback)."""
    assert res.returncode == 2, res.stderr[-3000:]
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"swarm-hrl {command}: error: "), res.stderr[-3000:]
    return lines[0]


@pytest.fixture(scope="module")
def checkout(tmp_path_factory) -> Path:
    """A copy of this tree as a clone of it holds it (git's files), built from there, not here."""
    src = tmp_path_factory.mktemp("clone") / "swarm-hrl"
    try:
        out = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT, capture_output=True,
                             text=True, check=True)
        files = [f for f in out.stdout.splitlines() if (ROOT / f).is_file()]
    except (OSError, subprocess.CalledProcessError):           # a tree without git: the packages and the build
        files = sorted({*package_files(), "setup.cfg", "pyproject.toml", "README.md", "constraints.txt"})
    for f in files:
        (src / f).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / f, src / f)
    return src


@pytest.fixture(scope="module")
def venv(checkout, tmp_path_factory) -> Venv:
    """The base package, installed non-editable with the checkout's constraints, torch first from
    :data:`TORCH_INDEX` (the CPU build)."""
    v = Venv(tmp_path_factory.mktemp("install"))
    index = ["--index-url", TORCH_INDEX] if TORCH_INDEX else []
    v.pip("install", "-q", "-c", checkout / "constraints.txt", "--no-deps", *index, "torch")
    v.pip("install", "-q", "-c", checkout / "constraints.txt", checkout)
    return v


@pytest.fixture(scope="module")
def run_dir(venv) -> Path:
    """A tiny ``swarm-hrl train`` of the base install, its config the packaged itm.yml by name."""
    out = venv.work / "runs" / "itm"
    res = venv.cli("train", "--config", "itm.yml", "--out", out, "--seed", "0", "--no-progress",
                   *[a for s in TINY_SET for a in ("--set", s)])
    assert res.returncode == 0, res.stderr[-3000:]
    return out


@pytest.fixture(scope="module")
def full(venv, checkout) -> Venv:
    """The same environment with the deploy and zoo extras."""
    venv.pip("install", "-q", "-c", checkout / "constraints.txt", f"{checkout}[deploy,zoo]")
    return venv


def test_the_base_install_holds_the_packages_and_their_configs(venv):
    res = venv.run(venv.python, "-c", "import importlib.metadata as m, agents, zoo_configs; "
                                      "print(agents.__file__); print(*m.files('swarm-hrl'), sep='\\n')")
    assert res.returncode == 0, res.stderr[-3000:]
    where, *installed = res.stdout.splitlines()
    assert Path(where).is_relative_to(venv.root)                      # the installed copy, not the checkout
    missing = sorted(package_files() - set(installed))
    assert not missing, f"not installed: {missing}"
    assert not [f for f in installed if f.split("/")[0] in ("tests", "bench")]
    assert {f.split("/")[0] for f in installed if f.endswith(".py")} == set(PACKAGES)
    assert venv.has("torch.utils.tensorboard")                        # a base requirement
    res = venv.cli("--help")
    assert res.returncode == 0, res.stderr[-3000:]
    for command in ("demo", "train", "eval", "export", "render", "tune", "zoo"):
        assert command in res.stdout


def test_train_outside_the_checkout_writes_the_run_and_its_tensorboard_logs(run_dir):
    for name in ("upper.zip", "lower.zip", "config.json", "state.json"):
        assert (run_dir / name).is_file(), name
    for phase in ("upper_pretrain", "lower_pretrain", "cross"):
        assert list((run_dir / "tb" / phase).rglob("events.out.tfevents.*")), phase
    config = json.loads((run_dir / "config.json").read_text())
    assert config["features"] == "extended" and config["e_c"] == 2     # itm.yml, then --set


def test_export_without_the_deploy_extra_is_one_line_naming_it(venv, run_dir):
    assert not venv.has("onnx") and not venv.has("safetensors")       # the base install has neither
    bundle = venv.work / "bundle"
    line = error_line(venv.cli("export", run_dir, "--out", bundle), "export")
    assert line.startswith("swarm-hrl export: error: a bundle with ONNX graphs needs safetensors and onnx, the "
                           "'deploy' extra, which are not installed: pip install -c constraints.txt '.[deploy]'")
    line = error_line(venv.cli("export", run_dir, "--out", bundle, "--no-onnx"), "export")
    assert line.startswith("swarm-hrl export: error: a bundle needs safetensors, the 'deploy' extra, which is not "
                           "installed: pip install -c constraints.txt '.[deploy]'")
    assert not bundle.exists()


def test_train_without_tensorboard_stops_before_it_writes(venv, checkout):
    venv.pip("uninstall", "-q", "-y", "tensorboard")
    try:
        out = venv.work / "runs" / "no_tb"
        res = venv.cli("train", "--config", "itm.yml", "--out", out, "--no-progress",
                       *[a for s in TINY_SET for a in ("--set", s)])
        line = error_line(res, "train")
        assert "training (its TensorBoard logs) needs tensorboard, a dependency of swarm-hrl" in line
        assert not out.exists()                                       # nothing that blocks the rerun
    finally:
        venv.pip("install", "-q", "-c", checkout / "constraints.txt", "tensorboard")


def _table(path: Path) -> dict[str, str]:
    with open(path, newline="") as f:
        (row,) = list(csv.DictReader(f))
    return row


def test_export_eval_and_render_of_the_run_and_its_bundle(full, run_dir):
    bundle = full.work / "bundle"
    res = full.cli("export", run_dir, "--out", bundle)
    assert res.returncode == 0, res.stderr[-3000:]
    assert {"manifest.json", "upper.safetensors", "lower.safetensors", "upper.onnx", "lower.onnx"} <= {
        p.name for p in bundle.iterdir()}
    common = ["eval", "--policies", "uq_hrl", "--n-instances", N_EVAL]
    res = full.cli(*common, "--upper", run_dir / "upper.zip", "--lower", run_dir / "lower.zip", "--out", "eval_run")
    assert res.returncode == 0, res.stderr[-3000:]
    res = full.cli(*common, "--upper", bundle, "--lower", bundle, "--out", "eval_bundle")
    assert res.returncode == 0, res.stderr[-3000:]
    a, b = _table(full.work / "eval_run.csv"), _table(full.work / "eval_bundle.csv")
    assert a["n"] == b["n"] == str(N_EVAL)
    for key in ("wr", "captures_mean", "arrivals_mean", "steps_mean", "re_mean"):
        assert a[key] == b[key], key
    res = full.cli("render", bundle, "--out", "episode.gif", "--frame-every", "30", "--no-progress")
    assert res.returncode == 0, res.stderr[-3000:]
    gif = full.work / "episode.gif"
    assert gif.read_bytes()[:6] == b"GIF89a" and gif.with_suffix(".png").is_file()


def test_the_zoo_launcher_finds_a_packaged_conf_file_by_name(full):
    logs = full.work / "logs"
    res = full.run(full.python, "-m", "agents.zoo", "train", "--algo", "imvedqn", "--env", "SwarmAlloc-v0",
                   "--gym-packages", "swarm_gym", "--conf-file", "imvedqn.yml", "-n", "40", "--eval-freq", "-1",
                   "-f", logs, "--seed", "3", "--num-threads", "1", "--verbose", "0")
    assert res.returncode == 0, res.stderr[-3000:]
    (loaded,) = [line for line in res.stdout.splitlines() if line.startswith("Loading hyperparameters from: ")]
    assert Path(loaded.split(": ", 1)[1]).is_relative_to(full.root)  # the packaged file in the venv
    assert (logs / "imvedqn" / "SwarmAlloc-v0_1" / "SwarmAlloc-v0.zip").is_file()

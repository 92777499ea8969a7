"""A user's install: the wheel built from this tree holds every file of the packages, and a
non-editable install of it into a fresh virtual environment works outside the source tree."""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("swarm_gym", "agents")


def package_files() -> set[str]:
    """The files of the packages as the wheel must hold them: git's tracked files where there is a
    checkout, else every non-cache file under the package folders."""
    try:
        out = subprocess.run(["git", "ls-files", *PACKAGES], cwd=ROOT, capture_output=True, text=True, check=True)
        files = set(out.stdout.split())
    except (OSError, subprocess.CalledProcessError):
        files = {str(p.relative_to(ROOT)) for pkg in PACKAGES for p in (ROOT / pkg).rglob("*")
                 if p.is_file() and "__pycache__" not in p.parts}
    assert any(f.endswith("_fitted.py") for f in files)
    return files


@pytest.mark.slow
def test_a_wheel_installed_into_a_fresh_venv_works(tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["OMP_NUM_THREADS"] = "1"
    run = lambda *cmd, **kw: subprocess.run([str(c) for c in cmd], cwd=tmp_path, env=env,  # noqa: E731
                                            capture_output=True, text=True, timeout=1200, **kw)

    res = run(sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", ROOT, "-w", tmp_path / "dist")
    assert res.returncode == 0, res.stderr[-3000:]
    (wheel,) = (tmp_path / "dist").glob("swarm_hrl-*.whl")
    with zipfile.ZipFile(wheel) as zf:
        names = set(zf.namelist())
    missing = sorted(package_files() - names)
    assert not missing, f"not in the wheel: {missing}"
    assert not [n for n in names if n.startswith(("tests/", "bench/"))]

    venv = tmp_path / "venv"
    res = run(getattr(sys, "_base_executable", sys.executable), "-m", "venv", venv)
    assert res.returncode == 0, res.stderr
    py, cli = venv / "bin" / "python", venv / "bin" / "swarm-hrl"
    res = run(py, "-m", "pip", "install", "-q", "-c", ROOT / "constraints.txt", wheel)
    assert res.returncode == 0, res.stderr[-3000:]

    res = run(cli, "--help")
    assert res.returncode == 0, res.stderr[-3000:]
    for command in ("demo", "train", "eval", "tune", "zoo", "render"):
        assert command in res.stdout
    res = run(py, "-c", "import gymnasium as gym, swarm_gym, agents; env = gym.make('SwarmAlloc-v0'); "
                        "obs, _ = env.reset(seed=0); gym.make('swarm_gym:SwarmPath-v0').reset(seed=0); "
                        "print(obs['candidates'].shape, agents.__file__)")
    assert res.returncode == 0, res.stderr[-3000:]
    shape, where = res.stdout.split(") ")
    assert shape == "(10, 19" and Path(where.strip()).is_relative_to(venv)      # the installed copy
    res = run(cli, "demo", "--no-train", "--n-instances", "2", "--out", tmp_path / "demo", "--no-progress")
    assert res.returncode == 0, res.stderr[-3000:]
    assert (tmp_path / "demo" / "episode.gif").is_file() and (tmp_path / "demo" / "results.md").is_file()

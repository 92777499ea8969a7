"""A cross-training checkpoint killed at any of its writes loses nothing (agents/itm/generations.py).

The run is stopped early (an exact checkpoint), resumed in a child process that is killed with
``os._exit`` just before one of the writes of its next checkpoint (every file opened for writing,
every rename, fsync, folder made or removed), and resumed again. It must end with the models,
replay buffers, counters and TensorBoard scalars of the run that was never stopped (the points that
the killed process logged after its last checkpoint appear twice), and leave no temporary folder
behind.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from agents.itm.generations import checkpoint_dir
from tests.test_resume_exact import FAST, _assert_same_runs

#: one stop after 1 episode, no periodic checkpoint after it (a kill after one of those would resume
#: from a checkpoint inside a step, which continues with fresh draws: agents/itm/resume.py)
CFG = {**FAST, "e_c": 3, "n_worlds": 2, "checkpoint_every": 100}
SEED, UNTIL = 5, 1

#: the child: resume ``out`` to the end, dying just before write number ``kill_at`` of a checkpoint
#: (0: never; it then prints every write it counted)
CHILD = r"""
import builtins, io, json, os, shutil, sys
import torch
torch.set_num_threads(1)
from agents.itm.run import ITMRun, train_itm

out, kill_at, cfg = sys.argv[1], int(sys.argv[2]), json.loads(sys.argv[3])
writes, inside = [], [False]

def counted(name, fn, is_write=lambda *a, **k: True):
    def wrapper(*args, **kwargs):
        if inside[0] and is_write(*args, **kwargs):
            path = str(args[0])
            writes.append(f"{name} {os.path.basename(os.path.dirname(path))}/{os.path.basename(path)}")
            if len(writes) == kill_at:
                os._exit(137)
        return fn(*args, **kwargs)
    return wrapper

def opens_for_writing(file, mode="r", *args, **kwargs):
    return any(c in mode for c in "wax+")

for mod, name in ((os, "replace"), (os, "rename"), (os, "mkdir"), (shutil, "rmtree")):
    setattr(mod, name, counted(name, getattr(mod, name)))
fsync = os.fsync
os.fsync = lambda fd: (counted("fsync", lambda fd: None)(fd), fsync(fd))[1]
opener = counted("open", builtins.open, opens_for_writing)
builtins.open = io.open = opener
checkpoint = ITMRun.checkpoint

def watched(self, *args, **kwargs):
    inside[0] = True
    try:
        return checkpoint(self, *args, **kwargs)
    finally:
        inside[0] = False

ITMRun.checkpoint = watched
train_itm("V10", "quick", seed=int(os.environ["TORN_SEED"]), out=out, resume=True, **cfg)
print(json.dumps(writes))
"""


def _child(out: Path, kill_at: int) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path(__file__).resolve().parents[1]),
                                                        os.environ.get("PYTHONPATH", "")]), "TORN_SEED": str(SEED)}
    return subprocess.run([sys.executable, "-c", CHILD, str(out), str(kill_at), json.dumps(CFG)],
                          capture_output=True, text=True, env=env, timeout=600)


@pytest.fixture(scope="module")
def stopped(tmp_path_factory):
    """(the uninterrupted run and its folder, a pristine copy of the stopped run's folder, the
    writes of the checkpoint that the resume makes)."""
    from agents.itm.run import train_itm

    root = tmp_path_factory.mktemp("torn")
    whole = train_itm("V10", "quick", seed=SEED, out=root / "whole", **CFG)
    train_itm("V10", "quick", seed=SEED, out=root / "stopped", until_episodes=UNTIL, **CFG)
    shutil.copytree(root / "stopped", root / "count")
    done = _child(root / "count", 0)
    assert done.returncode == 0, done.stderr[-2000:]
    writes = json.loads(done.stdout.strip().splitlines()[-1])
    return whole, root, writes


def _kill_and_resume(stopped, kill_at: int, tmp_path) -> None:
    from agents.itm.run import train_itm

    whole, root, writes = stopped
    out = tmp_path / "run"
    shutil.copytree(root / "stopped", out)
    killed = _child(out, kill_at)
    assert killed.returncode == 137, (writes[kill_at - 1], killed.stderr[-2000:])
    parts = train_itm("V10", "quick", seed=SEED, out=out, resume=True, **CFG)
    _assert_same_runs(whole, parts, (root / "whole", out), CFG["e_c"], killed=True)
    assert [p.name for p in (out / "cross").iterdir()] == [checkpoint_dir(out).name]   # nothing left over


def _points(writes: list[str]) -> dict[str, int]:
    """Kill points by what they interrupt (1-based write numbers)."""
    folder = next(i for i, w in enumerate(writes, 1) if w.startswith("replace cross/.gen-"))   # the folder's rename
    state = next(i for i, w in enumerate(writes, 1) if w.startswith("replace ") and "/.state." in w)  # the switch
    return {"first write": 1, "the folder's rename": folder, "the state switch": state, "after it": state + 1}


def test_the_checkpoint_writes_a_folder_then_switches_state_json(stopped):
    writes = stopped[2]
    points = _points(writes)
    assert 1 < points["the folder's rename"] < points["the state switch"] < len(writes)
    # every file of the checkpoint is opened inside the temporary folder, before its rename
    opened = [w for w in writes[:points["the folder's rename"]] if w.startswith("open ")]
    assert len(opened) >= 5 and all(w.split()[1].startswith(".gen-") for w in opened), opened
    assert writes[points["the state switch"]].startswith("rmtree cross/gen-")     # the old folder goes after it


@pytest.mark.parametrize("where", ["the folder's rename", "after it"])
def test_killed_at_a_checkpoint_resumes_to_the_uninterrupted_run(stopped, where, tmp_path):
    _kill_and_resume(stopped, _points(stopped[2])[where], tmp_path)


@pytest.mark.slow
def test_killed_at_every_write_of_a_checkpoint_resumes_to_the_uninterrupted_run(stopped, tmp_path):
    for kill_at in range(1, len(stopped[2]) + 1):
        _kill_and_resume(stopped, kill_at, tmp_path / str(kill_at))

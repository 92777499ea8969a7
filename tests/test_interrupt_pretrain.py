"""Processes: SIGINT to ``swarm-hrl train`` during pre-training (in turn, or the two layers at once
in two processes) stops it within a few steps, exit 130, no orphaned child, no temporary files;
``--resume`` then completes the run."""

from __future__ import annotations

import json
import signal
import subprocess
import time
from pathlib import Path

import pytest
import yaml

from agents.common.interrupt import INTERRUPTED_EXIT
from tests.test_interrupt import ENV, _fields, _train

# pre-trainings long enough to be interrupted in (tens of seconds on a busy 2-core machine)
PRETRAIN = {"e_pu": 60, "e_pl": 1, "e_c": 2}


def _children(pid: int) -> list[int]:
    """Process ids whose parent is ``pid`` (from /proc)."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _wait_for(what, proc, timeout=600):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if proc.poll() is not None:
            raise AssertionError(f"train ended before the pre-training was under way: {proc.communicate()}")
        found = what()
        if found:
            return found
        time.sleep(0.1)
    raise AssertionError("the pre-training did not start in time")


@pytest.mark.slow
@pytest.mark.parametrize("parallel", [True, False], ids=["parallel", "in-turn"])
def test_sigint_during_pretraining_stops_then_resume_completes(tmp_path, parallel):
    cfg = tmp_path / "tiny.yml"
    cfg.write_text(yaml.safe_dump({**_fields(), **PRETRAIN, "parallel_pretrain": parallel}))
    out = tmp_path / "run"
    proc = subprocess.Popen(_train("--config", cfg, "--out", out), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=ENV)
    tb = out / "tb"
    if parallel:           # both pre-trainings under way: the upper one's child process and the lower one here
        child = _wait_for(lambda: _children(proc.pid) and (tb / "upper_pretrain").is_dir()
                          and (tb / "lower_pretrain").is_dir() and _children(proc.pid), proc)
        assert len(child) == 1
    else:                  # in turn: interrupt the lower phase (the upper one finished)
        _wait_for(lambda: (tb / "lower_pretrain").is_dir(), proc)
        child = []
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)                     # a hang guard, not a timing
    assert proc.returncode == INTERRUPTED_EXIT, err
    assert "Traceback" not in err
    last = err.strip().splitlines()[-1]
    assert last.startswith("interrupted: ") and "pre-training" in last and "continue with --resume" in last
    assert not any(_alive(c) for c in child)                   # the child ended with its parent
    state = json.loads((out / "state.json").read_text())
    assert state["phase"] == ("upper" if parallel else "lower") and state["cross_episodes"] == 0
    assert "cross" not in state["wall_seconds"]
    assert not (out / "lower_pretrain" / "model.zip").exists()  # an interrupted phase writes no model
    assert sorted(p.name for p in out.rglob(".*")) == []        # no temporary files

    done = subprocess.run(_train("--config", cfg, "--out", out, "--resume"), capture_output=True, text=True,
                          env=ENV, timeout=900)
    assert done.returncode == 0, done.stderr
    final = json.loads((out / "state.json").read_text())
    assert final["phase"] == "done" and final["cross_episodes"] == PRETRAIN["e_c"]
    for name in ("upper_pretrain/model.zip", "lower_pretrain/model.zip", "upper.zip", "lower.zip"):
        assert (out / name).is_file(), name
    # the rerun phase's TensorBoard folder holds one run, as an uninterrupted run's does
    assert len(list((tb / "lower_pretrain").iterdir())) == 1


@pytest.mark.slow
def test_resume_keeps_a_finished_upper_pretraining(tmp_path):
    """Parallel pre-training stopped after the upper child has finished (its ``done.json`` written)
    but in the lower phase: ``--resume`` reruns only the lower phase and keeps the upper model."""
    cfg = tmp_path / "tiny.yml"
    cfg.write_text(yaml.safe_dump({**_fields(), "e_pu": 2, "e_pl": 20, "e_c": 1, "parallel_pretrain": True}))
    out = tmp_path / "run"
    proc = subprocess.Popen(_train("--config", cfg, "--out", out), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=ENV)
    # the child has ended (a zombie until the parent reaps it, after its lower phase)
    _wait_for(lambda: (out / "upper_pretrain" / "done.json").is_file()
              and not any(_alive(c) for c in _children(proc.pid)), proc)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)                     # a hang guard, not a timing
    assert proc.returncode == INTERRUPTED_EXIT, err
    assert "pre-training of the lower layer (the upper one finished and is kept)" in err.strip().splitlines()[-1]
    assert json.loads((out / "state.json").read_text())["phase"] == "upper"
    assert not (out / "lower_pretrain" / "model.zip").exists()
    model = (out / "upper_pretrain" / "model.zip").read_bytes()
    seconds = json.loads((out / "upper_pretrain" / "done.json").read_text())["seconds"]

    done = subprocess.run(_train("--config", cfg, "--out", out, "--resume"), capture_output=True, text=True,
                          env=ENV, timeout=900)
    assert done.returncode == 0, done.stderr
    assert (out / "upper_pretrain" / "model.zip").read_bytes() == model       # not retrained
    final = json.loads((out / "state.json").read_text())
    assert final["phase"] == "done" and final["wall_seconds"]["upper"] == pytest.approx(seconds)
    assert len(list((out / "tb" / "upper_pretrain").iterdir())) == 1         # the one run, kept
    assert len(list((out / "tb" / "lower_pretrain").iterdir())) == 1         # the rerun only


def test_a_changed_upper_model_is_not_kept(tmp_path):
    """``done.json`` names its model by sha256: a model that differs from it (or no record) is not
    a finished phase 1, so a resumed run retrains it."""
    from agents.itm.pretraining import finished_upper_seconds, mark_upper_done

    (tmp_path / "upper_pretrain").mkdir()
    model = tmp_path / "upper_pretrain" / "model.zip"
    model.write_bytes(b"a model")
    assert finished_upper_seconds(tmp_path) is None
    mark_upper_done(tmp_path, 12.5)
    assert finished_upper_seconds(tmp_path) == 12.5
    model.write_bytes(b"another model")
    assert finished_upper_seconds(tmp_path) is None
    (tmp_path / "upper_pretrain" / "done.json").write_text("{not json")
    assert finished_upper_seconds(tmp_path) is None

"""Processes: SIGINT to ``swarm-hrl train`` stops it cleanly with a valid checkpoint; ``--resume`` finishes."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch as th
import yaml

from agents.common.buffer_files import load_buffer
from agents.common.interrupt import INTERRUPTED_EXIT, request_stop, stop_on_signal, stop_requested
from agents.itm.generations import checkpoint_dir
from tests.test_itm import TINY
from tests.test_tb_helpers import tensorboard_scalars

E_C = 4
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}


def _fields(**more):
    # tuples as lists, as YAML gives them; a lower batch that the cross-training reaches
    return {**json.loads(json.dumps(TINY)), "e_c": E_C, "lower_batch_size": 32, **more}


def _train(*args):
    return [sys.executable, "-m", "agents.cli", "train", *map(str, args), "--seed", "3", "--no-progress"]


def _wait_for_checkpoint(proc, state, timeout=600):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if proc.poll() is not None:
            raise AssertionError(f"train ended before its first checkpoint: {proc.communicate()}")
        if state.exists() and json.loads(state.read_text()).get("cross_episodes", 0) >= 1:
            return
        time.sleep(0.1)
    raise AssertionError("no checkpoint in time")


def test_stop_flag_is_only_set_inside_the_block():
    with stop_on_signal():
        assert not stop_requested()
        os.kill(os.getpid(), signal.SIGINT)                   # the handler, not KeyboardInterrupt
        time.sleep(0.01)
        assert stop_requested()
    assert not stop_requested()
    request_stop()
    assert not stop_requested()                               # outside the block nothing stops


_ORPHAN_CHILD = """
import sys, time
from agents.common.interrupt import stop_on_signal, stop_requested, stop_when_orphaned
with stop_on_signal():
    stop_when_orphaned(every=0.05)
    open(sys.argv[1] + ".ready", "w").close()
    while not stop_requested():
        time.sleep(0.05)
open(sys.argv[1], "w").write("stopped")
"""
_ORPHAN_PARENT = """
import subprocess, sys, time
subprocess.Popen([sys.executable, "-c", sys.argv[1], sys.argv[2]])
time.sleep(600)
"""


def test_a_child_stops_when_its_parent_is_killed_outright(tmp_path):
    """The upper pre-training's second process (ITMConfig.parallel_pretrain) must not outlive a
    parent killed with SIGKILL, which cannot forward a signal to it."""
    marker = tmp_path / "child"
    parent = subprocess.Popen([sys.executable, "-c", _ORPHAN_PARENT, _ORPHAN_CHILD, str(marker)], env=ENV)
    try:
        for _ in range(1200):
            if marker.with_suffix(".ready").exists():
                break
            time.sleep(0.05)
        assert marker.with_suffix(".ready").exists() and not marker.exists()     # the child runs
        parent.kill()
        parent.wait()
        for _ in range(1200):
            if marker.exists():
                break
            time.sleep(0.05)
    finally:
        parent.kill()
    assert marker.read_text() == "stopped"


@pytest.mark.slow
@pytest.mark.parametrize("n_worlds", [1, 3])
def test_sigint_after_the_first_checkpoint_then_resume(tmp_path, n_worlds):
    from agents.deploy.model_files import load_layer
    from agents.itm.run import train_itm
    from tests.test_resume_exact import _buffers, _params

    fields = _fields(n_worlds=n_worlds)
    cfg = tmp_path / "tiny.yml"
    cfg.write_text(yaml.safe_dump(fields))
    out = tmp_path / "run"
    proc = subprocess.Popen(_train("--config", cfg, "--out", out), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=ENV)
    _wait_for_checkpoint(proc, out / "state.json")
    proc.send_signal(signal.SIGINT)
    time.sleep(0.2)
    proc.send_signal(signal.SIGINT)                          # a second Ctrl-C while it stops and saves
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == INTERRUPTED_EXIT, err
    assert "Traceback" not in err and "continue with --resume" in err
    state = json.loads((out / "state.json").read_text())
    k = state["cross_episodes"]
    assert state["phase"] == "cross" and 1 <= k < E_C and state["resume_sha256"]   # an exact-resume checkpoint
    assert sorted(p.name for p in out.rglob(".*")) == []                       # no temporary files
    for kind in ("upper", "lower"):                                            # the checkpoint loads
        assert load_layer(checkpoint_dir(out) / f"{kind}.zip", kind).num_timesteps > 0

    done = subprocess.run(_train("--config", cfg, "--out", out, "--resume"), capture_output=True, text=True,
                          env=ENV, timeout=600)
    assert done.returncode == 0, done.stderr
    final = json.loads((out / "state.json").read_text())
    assert final["phase"] == "done" and final["cross_episodes"] == E_C

    # an uninterrupted run of the same configuration: the same counters (episodes, upper decisions,
    # lower steps), the same replay buffers and models, the same TensorBoard steps
    ref_out = tmp_path / "ref"
    ref = train_itm("V10", "quick", seed=3, out=ref_out, **fields).state.to_json()
    drop = ("wall_seconds", "buffer_sha256", "cross_generation")
    assert {a: b for a, b in final.items() if a not in drop} == {a: b for a, b in ref.items() if a not in drop}
    assert final["cross_generation"] == ref["cross_generation"] + 1     # the checkpoint written at the stop
    for kind in ("upper", "lower"):                 # our own runs' files, read as the resume reads them
        models = [load_layer(p / f"{kind}.zip", kind) for p in (out, ref_out)]
        for model, p in zip(models, (out, ref_out), strict=True):
            load_buffer(model.replay_buffer, checkpoint_dir(p) / f"{kind}_buffer.npz")
        a, b = _buffers(models[0]), _buffers(models[1])
        assert a.keys() == b.keys() and int(a["pos"][0]) > 0
        for key in a:
            np.testing.assert_array_equal(a[key], b[key], err_msg=f"{kind} replay buffer {key}")
        pa, pb = _params(models[0]), _params(models[1])
        assert pa.keys() == pb.keys() and all(th.equal(pa[k], pb[k]) for k in pa), kind
        if kind == "upper":                                      # every counted decision is in the buffer
            assert models[0].replay_buffer.size() * n_worlds == final["upper_timesteps"]
    steps = {p: [s for s, _ in tensorboard_scalars(p / "tb" / "cross")["hrl/episode_return"]] for p in (out, ref_out)}
    assert len(steps[out]) == E_C and steps[out] == steps[ref_out]


def test_a_signal_during_the_save_does_not_interrupt_it(itm_run, tmp_path, monkeypatch):
    """SIGINT raised from inside the checkpoint's writes (twice): the save completes and loads."""
    import shutil

    import stable_baselines3.common.save_util as save_util
    import torch as th

    from agents.deploy.model_files import load_layer
    from agents.itm.config import ITMConfig
    from agents.itm.run import ITMRun
    from agents.upper.callbacks import EnsembleCallback

    run_dir = tmp_path / "itm"
    shutil.copytree(itm_run, run_dir)
    run = ITMRun(ITMConfig(**json.loads((run_dir / "config.json").read_text())), run_dir)
    assert run.load_state()
    run.upper = load_layer(checkpoint_dir(run_dir) / "upper.zip", "upper")
    run.lower = load_layer(checkpoint_dir(run_dir) / "lower.zip", "lower")
    run.ens_cb = EnsembleCallback()
    run.upper.num_timesteps += 7
    real, calls = th.save, {"n": 0}

    def save(obj, f, *args, **kwargs):                 # a Ctrl-C arrives in the middle of each of two writes
        calls["n"] += 1
        if calls["n"] in (1, 2):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.01)
        return real(obj, f, *args, **kwargs)

    monkeypatch.setattr(save_util.th, "save", save)
    with stop_on_signal():
        run.checkpoint()
        assert stop_requested()
    monkeypatch.undo()
    assert sorted(p.name for p in run_dir.rglob(".*")) == []
    assert load_layer(checkpoint_dir(run_dir) / "upper.zip", "upper").num_timesteps == run.upper.num_timesteps
    assert json.loads((run_dir / "state.json").read_text())["upper_timesteps"] == run.upper.num_timesteps

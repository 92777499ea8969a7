"""Faults mid-write: a full disk (ENOSPC) while a checkpoint or a bundle is written loses nothing."""

from __future__ import annotations

import errno
import json
import shutil

import pytest
import torch as th

from agents.deploy.bundle import read_bundle
from agents.deploy.model_files import load_layer
from agents.itm.config import ITMConfig
from agents.itm.generations import checkpoint_dir
from agents.itm.run import ITMRun
from agents.upper.callbacks import EnsembleCallback


def _full_disk_after(monkeypatch, module, n_ok: int):
    """Fault injection: ``module.save`` (torch's) writes half its bytes, then the disk is full, from
    the (n_ok + 1)-th call on."""
    real = th.save
    calls = {"n": 0}

    def save(obj, f, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] <= n_ok:
            return real(obj, f, *args, **kwargs)
        f.write(b"\x00" * 64)                          # a partial write, then the error
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(module, "save", save)
    return calls


def _temporaries(folder):
    return sorted(p.name for p in folder.rglob(".*"))


@pytest.mark.parametrize("n_ok", [0, 3])            # the first weights file fails, or a later entry of the zip
def test_enospc_during_a_checkpoint_keeps_the_previous_one(itm_run, tmp_path, monkeypatch, n_ok):
    import stable_baselines3.common.save_util as save_util

    run_dir = tmp_path / "itm"
    shutil.copytree(itm_run, run_dir)
    before = {p.name: p.read_bytes() for p in checkpoint_dir(run_dir).iterdir()}
    state_before = (run_dir / "state.json").read_text()
    config = ITMConfig(**{k: v for k, v in json.loads((run_dir / "config.json").read_text()).items()})
    run = ITMRun(config, run_dir)
    assert run.load_state()
    run.upper = load_layer(checkpoint_dir(run_dir) / "upper.zip", "upper")
    run.lower = load_layer(checkpoint_dir(run_dir) / "lower.zip", "lower")
    run.ens_cb = EnsembleCallback()
    run.upper.num_timesteps += 100                     # the new checkpoint would differ
    _full_disk_after(monkeypatch, save_util.th, n_ok)
    with pytest.raises(OSError) as exc:
        run.checkpoint()
    assert exc.value.errno == errno.ENOSPC
    monkeypatch.undo()
    assert _temporaries(run_dir) == []                                   # no temporary file left
    assert (run_dir / "state.json").read_text() == state_before         # the state still names the old one
    after = {p.name: p.read_bytes() for p in checkpoint_dir(run_dir).iterdir()}
    assert after["upper.zip"] == before["upper.zip"]                     # the zip that failed is the old one
    for kind in ("upper", "lower"):                                      # and every zip loads
        load_layer(checkpoint_dir(run_dir) / f"{kind}.zip", kind)


def test_enospc_while_writing_a_bundle_keeps_the_old_bundle(itm_bundle, tmp_path, monkeypatch):
    import builtins

    from agents.deploy import bundle as bundle_mod

    b = tmp_path / "bundle"
    shutil.copytree(itm_bundle, b)
    loaded = read_bundle(b)
    real_open = builtins.open
    state = {"n": 0}

    class FullDisk:
        def __init__(self, fh):
            self.fh = fh

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.fh.close()

        def write(self, data):
            state["n"] += 1
            if state["n"] == 3:
                self.fh.write(data[: len(data) // 2])
                raise OSError(errno.ENOSPC, "No space left on device")
            return self.fh.write(data)

        def __getattr__(self, name):
            return getattr(self.fh, name)

    def faulty_open(file, mode="r", *args, **kwargs):
        fh = real_open(file, mode, *args, **kwargs)
        return FullDisk(fh) if "w" in mode else fh

    monkeypatch.setattr(bundle_mod, "open", faulty_open, raising=False)
    nets = {k: (loaded.arrays[k], loaded.spec[k]) for k in loaded.spec}
    with pytest.raises(OSError):
        bundle_mod.write_bundle(b, nets, {**loaded.config, "scenario": "V20"})
    monkeypatch.undo()
    assert _temporaries(tmp_path) == []
    assert read_bundle(b).config["scenario"] == "V10"                   # the old bundle, whole


def test_lower_pretraining_checkpoints_are_whole_files(tmp_path):
    from agents.lower.pretrain import pretrain_lower

    pretrain_lower("V10", episodes=1, n_envs=2, seed=0, out_dir=tmp_path, net_arch=[16], warm_start=None,
                   anchor=None, checkpoint_freq=40, model_kwargs=dict(batch_size=32), verbose=0)
    zips = sorted((tmp_path / "checkpoints").glob("maddpg_*_steps.zip"))
    assert len(zips) >= 2 and _temporaries(tmp_path) == []
    steps = [load_layer(z, "lower").num_timesteps for z in zips]
    assert all(s > 0 for s in steps)


def test_atomic_files_get_the_mode_of_a_plain_open(tmp_path):
    """Not mkstemp's 0600: result tables and job folders are shared (0666 less the umask)."""
    import os

    from swarm_gym.io import _UMASK, atomic_write_text

    plain = tmp_path / "plain.txt"
    plain.write_text("x")
    atomic_write_text(tmp_path / "table.md", "| a |\n")
    assert os.stat(tmp_path / "table.md").st_mode & 0o777 == os.stat(plain).st_mode & 0o777 == 0o666 & ~_UMASK

"""The deployment bundle: export, ONNX agreement, SwarmCommander, and damaged or edited files."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
import torch as th

from agents.common.errors import (
    BundleCorruptError,
    BundleError,
    BundleHashError,
    BundleMetadataError,
    BundleMissingError,
)
from agents.deploy.bundle import MANIFEST, read_bundle, sha256
from agents.deploy.commander import SwarmCommander, truncated_h
from agents.deploy.model_files import load_layer
from agents.upper.truncation import TruncationConfig
from swarm_gym.engine import ONGOING, SwarmEngine


@pytest.fixture(scope="module")
def layers(itm_run):
    return load_layer(itm_run / "upper.zip", "upper"), load_layer(itm_run / "lower.zip", "lower")


def _session(bundle, name):
    import onnxruntime as ort  # the deploy extra (installed by make venv with the tests)

    return ort.InferenceSession(str(bundle / name), providers=["CPUExecutionProvider"])


def _upper_inputs(rng, upper, n=1000, n_j=7):
    """Random candidate rows of the upper model's width (the run's row set)."""
    f = upper.observation_space["candidates"].shape[-1]
    cand = rng.normal(size=(n, n_j, f)).astype(np.float32)
    mask = (rng.uniform(size=(n, n_j)) > 0.3).astype(np.float32)
    mask[:, 0] = 1.0
    return cand, mask


def test_bundle_holds_every_network_and_its_config(itm_bundle):
    b = read_bundle(itm_bundle)
    assert set(b.forwards) == {"upper", "lower", "ensemble"}
    assert b.config["scenario"] == "V10" and b.config["h_from_ensemble"] is True
    manifest = json.loads((itm_bundle / MANIFEST).read_text())
    assert set(manifest["files"]) == {p.name for p in itm_bundle.iterdir()} - {MANIFEST}
    assert {"upper.onnx", "lower.onnx", "ensemble.onnx"} <= set(manifest["files"])


def test_onnx_and_torch_agree_on_1000_random_observations(itm_bundle, layers):
    upper, lower = layers
    rng = np.random.default_rng(0)
    cand, mask = _upper_inputs(rng, upper)
    got = _session(itm_bundle, "upper.onnx").run(None, {"candidates": cand, "action_mask": mask})[0]
    with th.no_grad():
        ref = upper.policy.q_net({"candidates": th.as_tensor(cand), "action_mask": th.as_tensor(mask)}).numpy()
    finite = np.isfinite(ref)
    assert np.array_equal(finite, np.isfinite(got)) and (~finite).any()
    np.testing.assert_allclose(got[finite], ref[finite], rtol=0, atol=1e-5)

    obs = rng.normal(size=(1000, 12, lower.policy.obs_dim)).astype(np.float32)   # another swarm size than trained
    groups = lower.policy.groups_for(12).astype(np.int64)
    got = _session(itm_bundle, "lower.onnx").run(None, {"obs": obs, "groups": groups})[0]
    with th.no_grad():
        ref = lower.policy.actor(th.as_tensor(obs), th.as_tensor(groups)).numpy()
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-5)

    act = rng.integers(0, 7, 1000)
    mask[np.arange(1000), act] = 1.0
    got = _session(itm_bundle, "ensemble.onnx").run(None, {"candidates": cand, "action_mask": mask, "actions": act})[0]
    with th.no_grad():
        ref = upper.upper_model.uncertainty(th.as_tensor(cand), th.as_tensor(mask), th.as_tensor(act)).numpy()
    # V-hat of an untrained ensemble on random rows reaches 1e9: agreement is relative, 1e-5
    np.testing.assert_allclose(got, ref, rtol=1e-5, atol=1e-5)


def test_bundle_forwards_equal_the_modules(itm_bundle, layers):
    upper, lower = layers
    b = read_bundle(itm_bundle)
    cand, mask = _upper_inputs(np.random.default_rng(1), upper, n=200)
    with th.no_grad():
        ref = upper.policy.q_net({"candidates": th.as_tensor(cand), "action_mask": th.as_tensor(mask)}).numpy()
    np.testing.assert_allclose(b.forward("upper").q_values(cand, mask), ref, rtol=0, atol=1e-5)
    obs = np.random.default_rng(2).normal(size=(50, 10, lower.policy.obs_dim)).astype(np.float32)
    np.testing.assert_allclose(b.forward("lower")(obs), lower.predict(obs, deterministic=True)[0], atol=1e-5)


def test_truncation_rule_of_the_commander_is_eq_21():
    v = np.array([0.0, 0.3, 1.2, 7.0, np.inf])
    cfg = TruncationConfig(omega3=4.0, h_base=19.0, h_min=13, h_max=19)
    np.testing.assert_array_equal(truncated_h(v, **vars(cfg)), cfg.h(v))


def _record_episode(policy, scenario, seed):
    """Play one episode with the in-library policy; return the per-step states and its commands."""
    eng = SwarmEngine(scenario, n_worlds=1)
    eng.seed([seed])
    eng.reset()
    policy.reset(eng)
    frames = []
    while eng.outcome[0] == ONGOING:
        state = {k: getattr(eng, k)[0].copy() for k in ("p_pos", "e_pos", "o_pos", "p_vel", "e_vel", "o_vel",
                                                         "p_active", "e_active", "e_captured", "e_arrived")}
        vel, alloc = policy.step(eng)
        frames.append((state, vel[0].copy(), alloc[0].copy(), policy.horizon[0]))
        eng.step(vel)
    return frames


def test_commander_reproduces_the_library_policy_on_a_recorded_episode(itm_run, itm_bundle):
    from agents.cli.main import uq_hrl_policy

    commander = SwarmCommander.load(itm_bundle)
    frames = _record_episode(uq_hrl_policy(itm_run), commander.scenario, seed=7)
    assert len(frames) > 10
    for t, (s, vel, alloc, h) in enumerate(frames):
        v2, a2 = commander.act(s["p_pos"], s["e_pos"], s["o_pos"], s["p_vel"], s["e_vel"], s["o_vel"],
                               s["p_active"], s["e_active"], s["e_captured"], s["e_arrived"])
        np.testing.assert_array_equal(a2, alloc, err_msg=f"allocation at step {t}")
        np.testing.assert_allclose(v2, vel, rtol=0, atol=1e-6, err_msg=f"velocities at step {t}")
        assert commander.policy.horizon[0] == h


def test_commander_rejects_bad_input_naming_it(itm_bundle):
    c = SwarmCommander.load(itm_bundle)
    n_i, n_j, n_k = c.scenario.n_pursuers, c.scenario.n_evaders, c.scenario.n_obstacles
    with pytest.raises(ValueError, match="evader_positions must have shape"):
        c.act(np.zeros((n_i, 2)), np.zeros((n_j + 1, 2)), np.zeros((n_k, 2)))
    bad = np.zeros((n_i, 2))
    bad[0, 0] = np.nan
    with pytest.raises(ValueError, match="pursuer_positions contains NaN"):
        c.act(bad, np.zeros((n_j, 2)), np.zeros((n_k, 2)))


def test_commander_imports_and_acts_without_sb3_or_torch(itm_bundle):
    code = (
        "import sys\n"
        "for m in ('torch', 'stable_baselines3', 'sb3_contrib'):\n"
        "    sys.modules[m] = None\n"                     # any import of them raises ImportError
        "import numpy as np\n"
        "from agents.deploy.commander import SwarmCommander\n"
        f"c = SwarmCommander.load({str(itm_bundle)!r})\n"
        "s = c.scenario\n"
        "rng = np.random.default_rng(0)\n"
        "v, a = c.act(rng.uniform(-5, 5, (s.n_pursuers, 2)), rng.uniform(-5, 5, (s.n_evaders, 2)),"
        " rng.uniform(-5, 5, (s.n_obstacles, 2)))\n"
        "assert v.shape == (s.n_pursuers, 2) and a.shape == (s.n_pursuers,) and np.isfinite(v).all()\n"
        "print('ok', sorted(m for m in sys.modules if m.startswith(('torch', 'stable_baselines3'))))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                         env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok ['stable_baselines3', 'torch']"       # only the blocked None entries


# ---- damaged and edited bundles ------------------------------------------------------------
def _copy(src, tmp_path):
    import shutil

    dst = tmp_path / "b"
    shutil.copytree(src, dst)
    return dst


def _rehash(b, name):
    """Update the manifest after editing ``name`` (an edit by someone who knows the format)."""
    m = json.loads((b / MANIFEST).read_text())
    data = (b / name).read_bytes()
    m["files"][name] = {"sha256": sha256(data), "bytes": len(data)}
    (b / MANIFEST).write_text(json.dumps(m))


def _truncate(b):
    p = b / "upper.safetensors"
    p.write_bytes(p.read_bytes()[:100])


def _empty(b):
    (b / "lower.safetensors").write_bytes(b"")


def _random(b):
    p = b / "upper.safetensors"
    p.write_bytes(np.random.default_rng(0).bytes(p.stat().st_size))


def _flip_byte(b):
    p = b / "lower.safetensors"
    data = bytearray(p.read_bytes())
    data[-5] ^= 0xFF
    p.write_bytes(bytes(data))


def _edit_config(b):
    p = b / "config.json"
    p.write_text(p.read_text().replace('"V10"', '"V20"'))


def _random_rehashed(b):
    _random(b)
    _rehash(b, "upper.safetensors")


def _spec_rehashed(b):
    p = b / "spec.json"
    spec = json.loads(p.read_text())
    spec["upper"]["pooling"] = "none"            # the arrays no longer fit
    p.write_text(json.dumps(spec))
    _rehash(b, "spec.json")


def _manifest_format(b):
    m = json.loads((b / MANIFEST).read_text())
    m["format"] = "something-else"
    (b / MANIFEST).write_text(json.dumps(m))


def _manifest_garbage(b):
    (b / MANIFEST).write_bytes(b"\x00\xff not json")


def _missing_file(b):
    (b / "ensemble.safetensors").unlink()


def _no_manifest(b):
    (b / MANIFEST).unlink()


@pytest.mark.parametrize("damage, error", [
    (_truncate, BundleCorruptError), (_empty, BundleCorruptError), (_random, BundleHashError),
    (_flip_byte, BundleHashError), (_edit_config, BundleHashError), (_random_rehashed, BundleCorruptError),
    (_spec_rehashed, BundleMetadataError), (_manifest_format, BundleMetadataError),
    (_manifest_garbage, BundleCorruptError), (_missing_file, BundleMissingError), (_no_manifest, BundleMissingError),
])
def test_damaged_or_edited_bundle_raises_a_typed_error(itm_bundle, tmp_path, damage, error):
    b = _copy(itm_bundle, tmp_path)
    damage(b)
    with pytest.raises(error) as exc:
        SwarmCommander.load(b)
    assert isinstance(exc.value, BundleError) and "\n" not in str(exc.value)


def test_damaged_bundle_is_a_one_line_cli_error(itm_bundle, tmp_path):
    b = _copy(itm_bundle, tmp_path)
    _flip_byte(b)
    out = subprocess.run([sys.executable, "-m", "agents.cli", "eval", "--scenario", "V10", "--n-instances", "1",
                          "--policies", "uq_hrl", "--upper", str(b), "--lower", str(b)],
                         capture_output=True, text=True, timeout=300, env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert out.returncode == 2
    assert "Traceback" not in out.stderr
    errors = [ln for ln in out.stderr.splitlines() if "error:" in ln]
    assert len(errors) == 1 and "sha256" in errors[0], out.stderr


def test_eval_accepts_a_bundle(itm_bundle, capsys):
    from agents.cli.main import main

    assert main(["eval", "--scenario", "V10", "--n-instances", "2", "--policies", "uq_hrl",
                 "--upper", str(itm_bundle), "--lower", str(itm_bundle)]) == 0
    assert "uq_hrl" in capsys.readouterr().out


def test_export_cli_writes_a_bundle(itm_run, tmp_path, capsys):
    from agents.cli.main import main

    assert main(["export", str(itm_run), "--out", str(tmp_path / "b"), "--no-onnx"]) == 0
    assert "wrote bundle" in capsys.readouterr().out
    assert set(read_bundle(tmp_path / "b").forwards) == {"upper", "lower", "ensemble"}
    assert not list(tmp_path.glob(".b.*"))                          # no staging folder left
    with pytest.raises(SystemExit) as exc:                          # not a run: one line, exit 2
        main(["export", str(tmp_path), "--out", str(tmp_path / "c")])
    assert exc.value.code == 2


def test_demo_no_train_evaluates_a_bundle(itm_bundle, tmp_path, capsys):
    import shutil

    from agents.cli.main import main

    shutil.copytree(itm_bundle, tmp_path / "demo" / "itm")            # OUT/itm holds a bundle, not a run
    assert main(["demo", "--out", str(tmp_path / "demo"), "--no-train", "--n-instances", "2", "--no-progress"]) == 0
    assert "| UQ-HRL |" in (tmp_path / "demo" / "results.md").read_text()
    assert "episode of UQ-HRL" in capsys.readouterr().out


def test_export_of_a_fixed_h_run_has_no_ensemble(itm_run, tmp_path):
    import shutil

    from agents.deploy.export import export_run

    run = tmp_path / "h16"
    shutil.copytree(itm_run, run)
    cfg = json.loads((run / "config.json").read_text())
    (run / "config.json").write_text(json.dumps({**cfg, "fixed_h": 16}))        # the H16 ablation's config
    b = read_bundle(export_run(run, tmp_path / "b", onnx=False))
    assert set(b.forwards) == {"upper", "lower"} and b.config["h_from_ensemble"] is False
    c = SwarmCommander(b)
    s = c.scenario
    rng = np.random.default_rng(0)
    c.act(rng.uniform(-5, 5, (s.n_pursuers, 2)), rng.uniform(-5, 5, (s.n_evaders, 2)),
          rng.uniform(-5, 5, (s.n_obstacles, 2)))
    assert (c.policy.horizon == 16).all()

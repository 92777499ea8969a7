"""The lower ONNX graph's ``groups`` input is what the docs say: int64 (N,), each pursuer slot's
actor weight set, from ``share_actor`` and ``n_ability_levels`` in the bundle's ``spec.json``."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch as th

from agents.common.sharing import actor_groups
from agents.deploy.model_files import load_layer

ort = pytest.importorskip("onnxruntime")        # the deploy extra (installed by make venv with the tests)


def _documented_groups(spec: dict, n: int) -> np.ndarray:
    """docs/usage.md, "Deploy": level -> i % n_ability_levels, all -> 0, per_agent -> i."""
    rule = {"level": lambda i: i % spec["n_ability_levels"], "all": lambda i: 0, "per_agent": lambda i: i}
    return np.array([rule[spec["share_actor"]](i) for i in range(n)], dtype=np.int64)


def test_the_groups_input_is_each_pursuers_weight_set(itm_bundle, itm_run):
    spec = json.loads((itm_bundle / "spec.json").read_text())["lower"]
    session = ort.InferenceSession(str(itm_bundle / "lower.onnx"), providers=["CPUExecutionProvider"])
    inputs = {i.name: i for i in session.get_inputs()}
    assert list(inputs) == ["obs", "groups"]
    assert inputs["groups"].type == "tensor(int64)" and len(inputs["groups"].shape) == 1
    assert inputs["obs"].type == "tensor(float)" and len(inputs["obs"].shape) == 3

    lower = load_layer(itm_run / "lower.zip", "lower")
    assert spec["share_actor"] == "level"                   # the run's (and the default)
    rng = np.random.default_rng(1)
    for n in (10, 13):                                       # the trained size and another
        groups = _documented_groups(spec, n)
        np.testing.assert_array_equal(groups, actor_groups(spec["share_actor"], n, spec["n_ability_levels"], n))
        np.testing.assert_array_equal(groups, lower.policy.groups_for(n))
        obs = rng.normal(size=(50, n, spec["obs_dim"])).astype(np.float32)
        got = session.run(None, {"obs": obs, "groups": groups})[0]
        with th.no_grad():
            ref = lower.policy.actor(th.as_tensor(obs), th.as_tensor(groups)).numpy()
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-5)
    obs = np.zeros((1, 10, spec["obs_dim"]), np.float32)
    with pytest.raises(Exception, match="(?i)indices|out of|bounds"):           # no such weight set
        session.run(None, {"obs": obs, "groups": np.full(10, spec["n_ability_levels"], np.int64)})

"""Seeded CPU training is reproducible: two runs with one seed give identical parameters."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch as th

import swarm_gym  # noqa: F401  (registers the envs)
from agents.upper import IMVEDQN


def _state(module) -> dict[str, np.ndarray]:
    return {k: v.detach().cpu().numpy().copy() for k, v in module.state_dict().items()}


def _assert_same(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> None:
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def test_seeded_imvedqn_learn_is_reproducible():
    runs = []
    for _ in range(2):
        model = IMVEDQN("SwarmQPolicy", gym.make("SwarmAlloc-v0"), use_ensemble=True, imve_starts=1,
                        ensemble_gradient_steps=1, ensemble_kwargs=dict(n_members=3, hidden_sizes=(16,)),
                        policy_kwargs=dict(net_arch=[16]), learning_starts=20, batch_size=16, seed=11)
        model.learn(total_timesteps=120)
        runs.append((_state(model.policy), _state(model.upper_model), model.replay_buffer.rewards.copy()))
    assert runs[0][2][:100].any()                            # it collected real rewards
    for a, b in zip(runs[0], runs[1], strict=True):
        _assert_same(a, b) if isinstance(a, dict) else np.testing.assert_array_equal(a, b)
    other = IMVEDQN("SwarmQPolicy", gym.make("SwarmAlloc-v0"), policy_kwargs=dict(net_arch=[16]), seed=12)
    assert any(not np.array_equal(v, runs[0][0][k]) for k, v in _state(other.policy).items())   # seeds matter


@pytest.mark.slow
def test_seeded_tiny_itm_is_reproducible(itm_trained, tmp_path):
    from agents.deploy.model_files import load_layer
    from agents.itm.run import train_itm
    from tests.test_itm import TINY

    first, out = itm_trained
    second = train_itm("V10", "quick", seed=0, out=tmp_path / "again", **TINY)
    assert second.state.buffer_sha256 == first.state.buffer_sha256
    for kind in ("upper", "lower"):
        _assert_same(_state(load_layer(out / f"{kind}.zip", kind).policy),
                     _state(load_layer(tmp_path / "again" / f"{kind}.zip", kind).policy))
    _assert_same(_state(first.upper.upper_model), _state(second.upper.upper_model))
    assert th.equal(next(first.lower.policy.parameters()), next(second.lower.policy.parameters()))

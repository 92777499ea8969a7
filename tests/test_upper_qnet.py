"""The upper Q-network's two-part scorer layer against the concatenated forward it replaced
(bench/reference/concat_qnet.py): the same Q, gradients and seeded training run."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch as th

import swarm_gym  # noqa: F401  (registers the envs)
from agents.upper import IMVEDQN
from agents.upper.policies import ACTION_MASK, CANDIDATES, SwarmQNetwork
from bench.reference.concat_qnet import ConcatQNetwork, ConcatQPolicy
from swarm_gym.observe import ALLOC_FEATURE_DIM

UPPER = dict(policy_kwargs=dict(net_arch=[16]), learning_starts=40, batch_size=16, seed=0)


def _obs(n: int, j: int, rng: np.random.Generator) -> dict[str, th.Tensor]:
    mask = rng.random((n, j)) < 0.6
    mask[0] = False                                      # a world without valid candidates
    mask[1] = True
    cand = rng.uniform(-2, 2, (n, j, ALLOC_FEATURE_DIM)).astype(np.float32)
    return {CANDIDATES: th.as_tensor(cand), ACTION_MASK: th.as_tensor(mask.astype(np.float32))}


@pytest.mark.parametrize("pooling", ["meanmax", "none"])
@pytest.mark.parametrize("n_j", [1, 10, 23])
def test_two_part_scorer_equals_the_concatenated_forward(pooling: str, n_j: int) -> None:
    """Same weights, same Q (to float rounding) and the same gradients, at any number of candidates."""
    env = gym.make("SwarmAlloc-v0")
    kw = dict(observation_space=env.observation_space, action_space=env.action_space, net_arch=[32, 24],
              pooling=pooling)
    th.manual_seed(0)
    net, ref = SwarmQNetwork(**kw), ConcatQNetwork(**kw)
    ref.load_state_dict(net.state_dict())
    obs = _obs(9, n_j, np.random.default_rng(n_j))
    q, mask = net.q_values(obs)
    q_ref, mask_ref = ref.q_values(obs)
    assert th.equal(mask, mask_ref) and th.equal(th.isinf(q), ~mask)
    th.testing.assert_close(q, q_ref, rtol=1e-5, atol=1e-6)
    w = th.as_tensor(np.random.default_rng(1).normal(size=q.shape).astype(np.float32))
    (q.masked_fill(~mask, 0) * w).sum().backward()
    (q_ref.masked_fill(~mask, 0) * w).sum().backward()
    for (name, p), p_ref in zip(net.named_parameters(), ref.parameters(), strict=True):
        th.testing.assert_close(p.grad, p_ref.grad, rtol=1e-4, atol=1e-6, msg=name)


def test_learn_with_a_seed_matches_the_concatenated_network() -> None:
    """The same seeded run takes the same actions and ends at the same weights (to float rounding)."""
    runs = {}
    for name, policy in (("now", "SwarmQPolicy"), ("before", ConcatQPolicy)):
        model = IMVEDQN(policy, gym.make("SwarmAlloc-v0", scenario="V10"), use_ensemble=True,
                        ensemble_kwargs=dict(n_members=2, hidden_sizes=(16,)), imve_starts=5, **UPPER)
        model.learn(70)
        runs[name] = model
    now, before = runs["now"], runs["before"]
    n = now.replay_buffer.size()
    np.testing.assert_array_equal(now.replay_buffer.actions[:n], before.replay_buffer.actions[:n])
    for p, p_ref in zip(now.q_net.parameters(), before.q_net.parameters(), strict=True):
        th.testing.assert_close(p, p_ref, rtol=1e-4, atol=1e-5)

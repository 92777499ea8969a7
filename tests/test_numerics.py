"""Numbers: a diverged ensemble never poisons the Q-network; a NaN in data or losses stops training, named."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch as th

import swarm_gym  # noqa: F401  (registers the envs)
from agents.common.numerics import NonFiniteError, check_finite
from agents.lower import MADDPG
from agents.upper import IMVEDQN
from swarm_gym.envs.path import SwarmPathEnv

SMALL = dict(policy_kwargs=dict(net_arch=[16]), learning_starts=20, batch_size=16, seed=0)


@pytest.fixture(scope="module")
def imve_model():
    model = IMVEDQN("SwarmQPolicy", gym.make("SwarmAlloc-v0"), use_ensemble=True, imve_starts=1,
                    ensemble_gradient_steps=1, ensemble_kwargs=dict(n_members=3, hidden_sizes=(16,)), **SMALL)
    model.learn(total_timesteps=60)
    assert model.ensemble_updates >= 1
    model.ensemble_gradient_steps = 0          # the ensemble is frozen from here on (as damaged below)
    return model


def _q_params(model):
    return {k: v.detach().clone() for k, v in model.policy.state_dict().items()}


def _nan_member(ens):
    ens.head.bias.data[1] = float("nan")                          # one member diverged


def _inf_variance(ens):
    ens.max_logvar.data[:] = 1e4                                  # exp(logvar) overflows
    ens.head.bias.data[..., ens.output_dim:] = 1e4


def _zero_variance(ens):
    for p in (*ens.body.parameters(), *ens.head.parameters()):    # identical members, the lowest variance
        p.data[:] = p.data[0:1]
    ens.min_logvar.data[:] = -80.0
    ens.head.bias.data[..., ens.output_dim:] = -1e3


@pytest.mark.parametrize("damage, skipped", [(_nan_member, True), (_inf_variance, None), (_zero_variance, False)])
def test_a_damaged_ensemble_never_poisons_the_q_network(imve_model, damage, skipped):
    import copy

    model = copy.deepcopy(imve_model)
    damage(model.upper_model.ensemble)
    before = _q_params(model)
    skipped_before = getattr(model, "imve_skipped", 0)
    model.train(gradient_steps=4, batch_size=16)
    after = _q_params(model)
    assert all(th.isfinite(v).all() for v in after.values())
    assert any(not th.equal(before[k], after[k]) for k in before)       # it still learned (the TD part)
    n_skipped = model.imve_skipped - skipped_before
    if skipped is True:
        assert n_skipped > 0                                            # counted, and logged
        assert model.logger.name_to_value["train/imve_skipped"] == model.imve_skipped
    elif skipped is False:
        assert n_skipped == 0
    obs = model.replay_buffer.sample(8).observations
    with th.no_grad():
        v = model.upper_model.uncertainty(obs["candidates"].float(), obs["action_mask"].float(),
                                          th.zeros(8, dtype=th.long))
    assert not skipped or th.isnan(v).any()                             # the damage was real


class NaNAfter(gym.ObservationWrapper):
    """Fault injection on the real env: from step ``k`` on, one observation entry is NaN."""

    def __init__(self, env, k, key=None):
        super().__init__(env)
        self.k, self.key, self.t = k, key, 0

    def step(self, action):
        self.t += 1
        return super().step(action)

    def observation(self, obs):
        if self.t < self.k:
            return obs
        obs = {k: v.copy() for k, v in obs.items()} if self.key else obs.copy()
        (obs[self.key] if self.key else obs).flat[3] = np.nan
        return obs


def test_nan_observation_stops_imvedqn_naming_it():
    env = NaNAfter(gym.make("SwarmAlloc-v0"), k=7, key="candidates")
    model = IMVEDQN("SwarmQPolicy", env, **SMALL)
    with pytest.raises(NonFiniteError, match=r"IMVEDQN: the environment's step 7: observation\['candidates'\]"):
        model.learn(total_timesteps=50)


def test_nan_observation_stops_maddpg_naming_it():
    env = NaNAfter(SwarmPathEnv("V10", n_pursuers=3, n_evaders=3, n_obstacles=1, max_steps=20), k=5)
    model = MADDPG("MlpPolicy", env, seed=0, learning_starts=32, batch_size=32, buffer_size=2000,
                   policy_kwargs=dict(net_arch=[16]))
    with pytest.raises(NonFiniteError, match=r"MADDPG: the environment's step 5: observation is not finite"):
        model.learn(total_timesteps=40)


def test_nan_loss_stops_maddpg_naming_the_loss():
    env = SwarmPathEnv("V10", n_pursuers=3, n_evaders=3, n_obstacles=1, max_steps=20)
    model = MADDPG("MlpPolicy", env, seed=0, learning_starts=32, batch_size=32, buffer_size=2000,
                   policy_kwargs=dict(net_arch=[16]))
    model.learn(total_timesteps=40)
    model.critic_target.parameters().__next__().data[:] = float("nan")     # a diverged target network
    with pytest.raises(NonFiniteError, match="MADDPG.train: critic_loss is not finite"):
        model.train(gradient_steps=1, batch_size=32)


def test_check_finite_names_the_entry():
    with pytest.raises(NonFiniteError, match=r"here: b\['x'\] is not finite \(nan at index \(1,\)\)"):
        check_finite("here", a=np.ones(3), b={"x": np.array([0.0, np.nan])})
    check_finite("here", a=np.ones(3), n=np.arange(3))

"""A game still open at the time limit T_l is decided there by rule 5, so that step is terminal.

Rule 5 (paper Sec. III-A): when time runs out, the pursuers win if at most half the evaders
arrived. The step that reaches T_l therefore has an outcome, and no replay buffer may bootstrap
through it: every env built on the engine reports ``terminated=True, truncated=False`` there
(``info["TimeLimit.truncated"]`` False in the VecEnvs), with the rule-5 outcome in ``info``, and
the buffers that train the two layers (SB3's through IMVEDQN and MADDPG, the cross-trainer's)
store ``done = 1`` without a time-out there.

The worlds here are too short for anything to happen (5-20 steps: the sides start 30 m apart),
so every game reaches T_l with no evader arrived, and rule 5 gives it to the pursuers.
"""

from __future__ import annotations

import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv

from agents.itm.cross import LowerCrossTrainer
from agents.lower import MADDPG
from agents.upper import IMVEDQN
from agents.upper.buffers import OptionDictReplayBuffer
from swarm_gym.engine import PURSUERS_WIN
from swarm_gym.envs import SwarmHRLEnv, SwarmPathEnv, SwarmPathVecEnv
from swarm_gym.envs.hrl_vec import SwarmHRLVecEnv
from swarm_gym.envs.pursuit import SwarmPursuitVecEnv
from swarm_gym.pettingzoo import SwarmPathParallelEnv

T_L = 5


def still(n_worlds: int | None = None, n_pursuers: int = 10) -> np.ndarray:
    """Zero-speed lower actions (eq. 8: a0 = -1 is speed 0)."""
    a = np.tile(np.array([-1.0, 0.0], dtype=np.float32), (n_pursuers, 1))
    return a if n_worlds is None else np.tile(a, (n_worlds, 1, 1))


def first_allowed(obs: dict[str, np.ndarray]) -> np.ndarray:
    return np.argmax(obs["action_mask"], axis=-1)


def test_swarm_path_ends_terminated_at_the_time_limit() -> None:
    env = SwarmPathEnv("V10", max_steps=T_L)
    env.reset(seed=0)
    for t in range(1, T_L + 1):
        _, _, terminated, truncated, info = env.step(still())
        assert not truncated
        assert terminated == (t == T_L), t
    assert info["outcome"] == PURSUERS_WIN and info["arrivals"] == 0 and info["is_success"] is True


@pytest.mark.parametrize("make", [lambda: SwarmPathVecEnv(3, "V10", seed=1, max_steps=T_L),
                                  lambda: SwarmPursuitVecEnv(3, "V10", seed=1, max_steps=T_L)],
                         ids=["SwarmPathVecEnv", "SwarmPursuitVecEnv"])
def test_lower_vecenvs_report_no_time_limit_truncation(make) -> None:
    vec = make()
    vec.reset()
    for _ in range(T_L):
        _, _, dones, infos = vec.step(still(3))
    assert dones.all()
    for info in infos:
        assert info["TimeLimit.truncated"] is False
        assert info["episode_outcome"] == PURSUERS_WIN and info["outcome"] == PURSUERS_WIN


def test_pettingzoo_view_terminates_every_pursuer_at_the_time_limit() -> None:
    env = SwarmPathParallelEnv("V10", max_steps=T_L)
    env.reset(seed=0)
    for _ in range(T_L):
        _, _, terminations, truncations, infos = env.step({a: still(n_pursuers=1)[0] for a in env.agents})
    assert all(terminations.values()) and not any(truncations.values())
    assert {i["outcome"] for i in infos.values()} == {PURSUERS_WIN} and env.agents == []


def test_swarm_hrl_ends_terminated_at_the_time_limit() -> None:
    env = SwarmHRLEnv("V10", max_steps=20, interaction_step=8)
    obs, _ = env.reset(seed=0)
    terminated = truncated = False
    while not (terminated or truncated):
        obs, _, terminated, truncated, info = env.step(int(first_allowed(obs)))
    assert terminated and not truncated
    assert info["t"] == 20 and info["outcome"] == PURSUERS_WIN and info["is_success"] is True


def test_imvedqn_buffer_stores_done_without_timeout_at_the_time_limit() -> None:
    """SB3's collection (IMVEDQN on the batched options wrapper, the upper layer's cross-training
    env) stores the decision that reaches T_l as done, not as a time-out: its target does not
    bootstrap (eq. 5's (1 - done))."""
    env = SwarmHRLVecEnv(2, "V10", seed=0, max_steps=20, interaction_step=8)
    model = IMVEDQN("SwarmQPolicy", env, learning_starts=10**6, buffer_size=500, seed=0,
                    replay_buffer_class=OptionDictReplayBuffer, policy_kwargs=dict(net_arch=[8]))
    model.learn(total_timesteps=120)
    rb = model.replay_buffer
    n = rb.pos
    dones, timeouts = rb.dones[:n], rb.timeouts[:n]
    assert dones.sum() >= 4                              # several episodes, in both worlds
    assert not timeouts.any()
    last_option = np.array([[rb.discounts[k, b] < 1.0 for b in range(2)] for k in range(n)])
    assert np.all(last_option[dones.astype(bool)])      # each done row ran the option that reached T_l


def test_maddpg_buffer_stores_done_without_timeout_at_the_time_limit() -> None:
    env = SwarmPathVecEnv(2, "V10", seed=0, max_steps=T_L)
    model = MADDPG("MlpPolicy", env, learning_starts=10**6, buffer_size=100, seed=0,
                   policy_kwargs=dict(share_actor="level", net_arch=[8]))
    model.learn(total_timesteps=2 * T_L)
    rb = model.replay_buffer
    np.testing.assert_array_equal(rb.dones[T_L - 1], [1.0, 1.0])
    assert not rb.dones[:T_L - 1].any() and not rb.timeouts[:T_L].any()
    sample = rb._get_samples(np.array([T_L - 1]))
    assert float(sample.dones.sum()) == sample.dones.numel()     # no bootstrap from the terminal step


def _trainer() -> LowerCrossTrainer:
    model = MADDPG("MlpPolicy", SwarmPathVecEnv(1, "V10", seed=0), seed=0, batch_size=10**6,
                   policy_kwargs=dict(share_actor="level", net_arch=[8]))
    return LowerCrossTrainer(model, noise_std=0.0, seed=0)


@pytest.mark.parametrize("batched", [False, True], ids=["SwarmHRL-v0", "SwarmHRLVecEnv"])
def test_cross_trainer_stores_done_without_timeout_at_the_time_limit(batched: bool) -> None:
    """The lower layer's cross-training buffer (agents/itm/cross.py), fed by either options wrapper."""
    trainer = _trainer()
    kwargs = dict(lower_policy=trainer, lower_step_callback=trainer, max_steps=20, interaction_step=8)
    env = (SwarmHRLVecEnv(1, "V10", seed=0, **kwargs) if batched
           else DummyVecEnv([lambda: SwarmHRLEnv("V10", **kwargs)]))
    obs = env.reset()
    done = np.zeros(1, dtype=bool)
    while not done.any():
        obs, _, done, infos = env.step(first_allowed(obs))
    assert infos[0]["TimeLimit.truncated"] is False and infos[0]["outcome"] == PURSUERS_WIN
    rb = trainer.model.replay_buffer
    assert rb.pos == 20                                  # one row per lower step, up to T_l
    assert rb.dones[19, 0] == 1.0 and not rb.dones[:19].any() and not rb.timeouts[:20].any()

"""SwarmHRLVecEnv: the options wrapper for B worlds equals B SwarmHRL-v0 envs, step for step."""

from __future__ import annotations

import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv

from swarm_gym.envs import SwarmHRLEnv
from swarm_gym.envs.hrl_vec import SwarmHRLVecEnv
from swarm_gym.policies import LeadPursuit

INFO_KEYS = ("effectiveness", "pursuer", "decisions_left", "interaction_step", "captures", "arrivals", "collisions",
             "outcome", "t", "option_steps", "r_allo_local", "round_path_reward", "round_captures", "round_r_allo",
             "is_success", "TimeLimit.truncated")


def assert_same_info(a: dict, b: dict, where: str) -> None:
    for key in INFO_KEYS:
        assert (key in a) == (key in b), f"{where}: {key} in one info only"
        if key in a:
            assert a[key] == b[key], f"{where}: info[{key!r}] {a[key]!r} != {b[key]!r}"
    np.testing.assert_array_equal(a["allocation"], b["allocation"], err_msg=where)
    if "terminal_observation" in a or "terminal_observation" in b:
        for key in ("candidates", "action_mask"):
            np.testing.assert_array_equal(a["terminal_observation"][key], b["terminal_observation"][key],
                                          err_msg=where)


EQ22 = {"outcome_reward": 2.0, "path_weight": 0.5}
#: the outcome reward of cross-training: captures minus arrivals, options that end on a lost target
OUTCOME = {"outcome_reward": 5.0, "path_weight": 0.0, "allo_weight": 0.0, "arrival_penalty": 1.0, "end_on_loss": True}


@pytest.mark.parametrize("n_envs, hs, reward", [(1, [16], EQ22), (3, [16, 5, 9], EQ22), (1, [16], OUTCOME),
                                                (3, [16, 5, 9], OUTCOME)])
def test_batched_options_equal_single_envs(n_envs: int, hs: list[int], reward: dict) -> None:
    """Same seeds, same actions, per-world H: equal observations, rewards, dones and infos,
    through options, captures, episode ends and auto-resets."""
    kwargs = {"scenario": "V10", "max_steps": 90, **reward}
    batched = SwarmHRLVecEnv(n_envs, lower_policy=LeadPursuit(), seed=7, **kwargs)
    singles = DummyVecEnv([lambda: SwarmHRLEnv(lower_policy=LeadPursuit(), **kwargs) for _ in range(n_envs)])
    singles.seed(7)
    for b, h in enumerate(hs):
        batched.env_method("set_interaction_step", h, indices=[b])
        singles.env_method("set_interaction_step", h, indices=[b])
    assert batched.env_method("get_interaction_step") == hs
    obs_b, obs_s = batched.reset(), singles.reset()
    rng = np.random.default_rng(0)
    n_done = n_options = 0
    for step in range(700):
        for key in ("candidates", "action_mask"):
            np.testing.assert_array_equal(obs_b[key], obs_s[key], err_msg=f"obs {key} at {step}")
        mask = obs_b["action_mask"].astype(bool)
        actions = np.array([rng.choice(np.flatnonzero(m)) for m in mask])
        obs_b, r_b, d_b, info_b = batched.step(actions)
        obs_s, r_s, d_s, info_s = singles.step(actions)
        np.testing.assert_array_equal(r_b, r_s.astype(np.float32), err_msg=f"rewards at {step}")
        np.testing.assert_array_equal(d_b, d_s, err_msg=f"dones at {step}")
        for b in range(n_envs):
            assert_same_info(info_b[b], info_s[b], f"world {b}, step {step}")
        n_done += int(d_b.sum())
        n_options += sum(i["option_steps"] > 0 for i in info_b)
    assert n_done >= n_envs and n_options > 10 * n_envs        # episodes ended and restarted


def test_lower_hook_gets_batched_transitions_and_bad_actions_raise() -> None:
    seen = []
    env = SwarmHRLVecEnv(4, scenario="V10", seed=0, lower_step_callback=seen.append)
    obs = env.reset()
    for _ in range(10):                                  # one round: every world allocates its 10 pursuers
        obs, *_ = env.step(np.argmax(obs["action_mask"], axis=1))
    assert len(seen) == 16                               # H = 16 lower steps, all four worlds together
    first = seen[0]
    assert first["obs"].shape == (4, 10, 16) and first["action"].shape == (4, 10, 2)
    assert first["agent_rewards"].shape == (4, 10) and list(first["worlds"]) == [0, 1, 2, 3]
    with pytest.raises(ValueError, match="integer evader indices"):
        env.step(np.zeros(3, dtype=np.int64))
    obs = env.reset()
    env.engine.e_active[2, 3] = False
    with pytest.raises(ValueError, match="world 2 selects an evader"):
        env.step(np.full(4, 3))
    with pytest.raises(ValueError, match="positive integer"):
        env.env_method("set_interaction_step", 0, indices=[1])

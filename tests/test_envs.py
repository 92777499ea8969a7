"""The three registered environments: API checks, batched/single equivalence, bad input."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from stable_baselines3.common.vec_env import DummyVecEnv

import swarm_gym
from swarm_gym.envs import SwarmAllocEnv, SwarmHRLEnv, SwarmPathEnv, SwarmPathVecEnv
from swarm_gym.observe import ALLOC_FEATURE_DIM

ENV_IDS = ["SwarmAlloc-v0", "SwarmPath-v0", "SwarmHRL-v0"]


@pytest.mark.parametrize("env_id", ENV_IDS)
@pytest.mark.parametrize("scenario", ["V10", "V35-O8"])
def test_check_env_passes_with_warnings_as_errors(env_id, scenario):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # The one advisory we accept: SB3 recommends flat vectors "or a custom policy"; our
        # observations are (agents, features) on purpose and our policies are custom.
        warnings.filterwarnings("ignore", message=".*unconventional shape.*custom policy", category=UserWarning)
        env = gym.make(env_id, scenario=scenario)
        gym_check_env(env.unwrapped, skip_render_check=True)
        sb3_check_env(env.unwrapped, warn=True)
        env.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_registered_under_module_prefix(env_id):
    env = gym.make(f"swarm_gym:{env_id}")
    assert env.unwrapped.config.n_pursuers == 10
    env.close()


def test_spaces_follow_the_scenario():
    env = SwarmPathEnv("V20", n_obstacles=8)
    assert env.observation_space.shape == (20, 16) and env.action_space.shape == (20, 2)
    assert env.engine.n_obstacles == 8
    env = SwarmPathEnv("V10", ability_obs=True)
    assert env.observation_space.shape == (10, 18)
    env = SwarmAllocEnv("V15", n_evaders=12)
    assert env.observation_space["candidates"].shape == (12, ALLOC_FEATURE_DIM)
    assert env.action_space.n == 12


def test_overrides_reach_the_world():
    env = SwarmPathEnv("V10", max_steps=7)
    env.reset(seed=0)
    steps = 0
    while True:
        _, _, term, trunc, info = env.step(np.zeros((10, 2), dtype=np.float32))
        steps += 1
        if term or trunc:
            break
    assert steps <= 7 and (term or (trunc and steps == 7))
    assert "is_success" in info


def _rollout_path(env, seed, n_steps, actions):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for t in range(n_steps):
        obs, r, term, trunc, info = env.step(actions[t])
        out.append(obs)
        if term or trunc:
            break
    return out


def test_batched_vecenv_matches_single_envs():
    n_envs, seed, n_steps = 4, 123, 120
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(n_steps, n_envs, 10, 2)).astype(np.float32)
    vec = SwarmPathVecEnv(n_envs, "V10", seed=seed)
    dummy = DummyVecEnv([lambda: SwarmPathEnv("V10") for _ in range(n_envs)])
    dummy.seed(seed)
    o_vec, o_dum = vec.reset(), dummy.reset()
    np.testing.assert_array_equal(o_vec, o_dum)
    for t in range(n_steps):
        o_vec, r_vec, d_vec, i_vec = vec.step(actions[t])
        o_dum, r_dum, d_dum, i_dum = dummy.step(actions[t])
        np.testing.assert_array_equal(o_vec, o_dum)
        np.testing.assert_allclose(r_vec, r_dum, rtol=1e-6)
        np.testing.assert_array_equal(d_vec, d_dum)
        for a, b in zip(i_vec, i_dum, strict=True):
            np.testing.assert_array_equal(a["agent_rewards"], b["agent_rewards"])
            assert a["captures"] == b["captures"] and a["collisions"] == b["collisions"]
    np.testing.assert_array_equal(vec.engine.p_pos[2], dummy.envs[2].unwrapped.engine.p_pos[0])


def test_vecenv_auto_reset_semantics():
    vec = SwarmPathVecEnv(3, "V10", seed=1, max_steps=5)
    vec.reset()
    for _ in range(5):
        obs, _, dones, infos = vec.step(np.zeros((3, 10, 2), dtype=np.float32))
    assert dones.all()
    for info in infos:
        assert info["TimeLimit.truncated"] is False and info["outcome"] != 0    # T_l is terminal (rule 5)
        assert info["terminal_observation"].shape == (10, 16)
    assert (vec.engine.t == 0).all()                       # the worlds were reset
    assert vec.env_method("get_interaction_step") == [16, 16, 16]
    vec.env_method("set_interaction_step", 7)
    assert vec.env_method("get_interaction_step", indices=[0]) == [7]


def test_agent_rewards_sum_to_team_reward_and_frozen_get_zero():
    env = SwarmPathEnv("V10")
    env.reset(seed=3)
    eng = env.engine
    # put evader 0 inside pursuer 0's capture radius
    eng.e_pos[0, 0] = eng.p_pos[0, 0] + np.array([0.1, 0.0])
    _, r, _, _, info = env.step(np.zeros((10, 2), dtype=np.float32))
    assert info["step_captures"] >= 1 and not info["agent_active"][0]
    assert r == pytest.approx(float(info["agent_rewards"].sum()), rel=1e-5)
    _, _, _, _, info = env.step(np.ones((10, 2), dtype=np.float32))
    assert info["agent_rewards"][0] == 0.0


@pytest.mark.parametrize("bad", [np.zeros((10, 3)), np.zeros((9, 2)), np.zeros(20)])
def test_wrong_action_shape_raises(bad):
    env = SwarmPathEnv("V10")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(bad)


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_non_finite_action_raises(value):
    env = SwarmPathEnv("V10")
    env.reset(seed=0)
    a = np.zeros((10, 2), dtype=np.float32)
    a[3, 1] = value
    with pytest.raises(ValueError, match="NaN or inf"):
        env.step(a)
    vec = SwarmPathVecEnv(2, "V10", seed=0)
    vec.reset()
    with pytest.raises(ValueError, match="NaN or inf"):
        vec.step(np.stack([a, a]))


def test_out_of_range_box_action_behaves_as_clipped():
    a = np.random.default_rng(0).uniform(-3, 3, size=(30, 10, 2)).astype(np.float32)
    e1, e2 = SwarmPathEnv("V10"), SwarmPathEnv("V10")
    o1, _ = e1.reset(seed=5)
    o2, _ = e2.reset(seed=5)
    for t in range(30):
        o1, r1, *_ = e1.step(a[t])
        o2, r2, *_ = e2.step(np.clip(a[t], -1, 1))
        np.testing.assert_array_equal(o1, o2)
        assert r1 == r2


@pytest.mark.parametrize("env_cls", [SwarmAllocEnv, SwarmHRLEnv])
def test_discrete_action_out_of_range_or_masked_raises(env_cls):
    env = env_cls("V10")
    env.reset(seed=0)
    for bad in (10, -1, 99):
        with pytest.raises(ValueError, match="out of range"):
            env.step(bad)
    with pytest.raises(ValueError, match="single integer"):
        env.step(np.array([1, 2]))
    env.engine.e_active[0, 4] = False
    with pytest.raises(ValueError, match="no longer in play"):
        env.step(4)


def test_invalid_scenario_values_raise():
    with pytest.raises(ValueError, match="n_pursuers"):
        gym.make("SwarmPath-v0", n_pursuers=0)
    with pytest.raises(ValueError, match="unknown ScenarioConfig field"):
        SwarmAllocEnv("V10", n_robots=3)
    with pytest.raises(ValueError, match="unknown scenario"):
        SwarmAllocEnv("V11")


def test_alloc_round_rewards_sum_to_static_reward():
    env = SwarmAllocEnv("V10")
    obs, _ = env.reset(seed=0)
    total, n = 0.0, 0
    while True:
        j = int(np.argmax(obs["candidates"][:, -2] * obs["action_mask"]))   # greedy on the gain column
        obs, r, term, trunc, info = env.step(j)
        total += r
        n += 1
        if term:
            break
    w1 = env.config.w1
    e_final = info["effectiveness"]
    # sum of w1 * r_allo,1 telescopes to w1 * E_final, plus (1 - w1) * E_final / I once
    assert n == 10
    assert total == pytest.approx(w1 * e_final + (1 - w1) * e_final / 10, rel=1e-9)
    assert info["allocation"].sum() == 10


def test_alloc_masks_inactive_evaders_in_observation():
    env = SwarmAllocEnv("V10")
    env.reset(seed=0)
    env.engine.e_active[0, [1, 5]] = False
    obs = env.round.observation()
    assert obs["action_mask"].tolist() == [1, 0, 1, 1, 1, 0, 1, 1, 1, 1]
    assert not obs["candidates"][[1, 5]].any()
    assert env.action_masks().tolist() == obs["action_mask"].astype(bool).tolist()


def test_hrl_round_reward_is_eq22_of_a_recorded_round():
    recorded = []
    env = SwarmHRLEnv("V10", interaction_step=5, lower_step_callback=recorded.append)
    obs, _ = env.reset(seed=4)
    static, locals_ = [], []
    for _ in range(10):
        j = int(np.flatnonzero(obs["action_mask"])[0])
        obs, r, term, trunc, info = env.step(j)
        static.append(r)
        locals_.append(info["r_allo_local"])
    assert info["option_steps"] == 5 and len(recorded) == 5
    path_sum = sum(float(x["agent_rewards"].sum()) for x in recorded)
    by_hand = 5 * info["round_r_allo"] + path_sum + info["round_captures"]
    assert r == pytest.approx(by_hand, rel=1e-9)
    # earlier decisions get the static part w1 * r_allo,1 (eq. 44) only
    np.testing.assert_allclose(static[:-1], env.config.w1 * np.array(locals_[:-1]), rtol=1e-12)
    assert info["t"] == 5


def test_hrl_path_weight_and_outcome_reward_hand_checked():
    """path_weight scales eq. 22's path term; outcome_reward is paid once, at the episode's end,
    with the sign of the outcome; bad values are refused by name."""
    def play(**kw):
        recorded = []
        env = SwarmHRLEnv("V10", interaction_step=40, lower_step_callback=recorded.append, max_steps=80, **kw)
        obs, _ = env.reset(seed=4)
        rounds, done = [], False
        while not done:
            n_before = len(recorded)
            obs, r, term, trunc, info = env.step(int(np.flatnonzero(obs["action_mask"])[0]))
            if info["option_steps"]:
                path = sum(float(x["agent_rewards"].sum()) for x in recorded[n_before:])
                rounds.append((r, info, path))
            done = term or trunc
        return rounds, info

    base, info = play()
    weighted, info_w = play(path_weight=0.25, outcome_reward=7.0)
    assert len(base) == len(weighted) >= 2
    sign = 1.0 if info_w["is_success"] else -1.0
    for k, ((r0, i0, path0), (r1, i1, path1)) in enumerate(zip(base, weighted, strict=True)):
        assert path1 == pytest.approx(path0, rel=1e-12)  # the world is the same, only the reward changes
        by_hand = i1["option_steps"] * i1["round_r_allo"] + 0.25 * path1 + i1["round_captures"]
        if k == len(base) - 1:
            by_hand += sign * 7.0
        assert r1 == pytest.approx(by_hand, rel=1e-9)
        assert r0 == pytest.approx(i0["option_steps"] * i0["round_r_allo"] + path0 + i0["round_captures"], rel=1e-9)
    for bad in (dict(path_weight=-1.0), dict(outcome_reward=float("nan")), dict(path_weight=True)):
        with pytest.raises(ValueError, match=next(iter(bad))):
            SwarmHRLEnv("V10", **bad)


def test_hrl_interaction_step_reaches_inner_env_through_env_method():
    vec = DummyVecEnv([lambda: gym.make("SwarmHRL-v0") for _ in range(2)])
    vec.env_method("set_interaction_step", 11)
    assert vec.env_method("get_interaction_step") == [11, 11]
    with pytest.raises(ValueError, match="interaction_step"):
        vec.env_method("set_interaction_step", 0, indices=[0])


def test_hrl_accepts_sb3_style_lower_policy():
    class Predictor:
        calls = 0

        def predict(self, obs, deterministic=True):
            Predictor.calls += 1
            return np.zeros((obs.shape[0], 2), dtype=np.float32), None

    env = SwarmHRLEnv("V10", lower_policy=Predictor(), interaction_step=3)
    obs, _ = env.reset(seed=0)
    for _ in range(10):
        obs, *_ = env.step(int(np.flatnonzero(obs["action_mask"])[0]))
    assert Predictor.calls == 3


def test_pettingzoo_parallel_api():
    from pettingzoo.test import parallel_api_test

    from swarm_gym.pettingzoo import SwarmPathParallelEnv

    parallel_api_test(SwarmPathParallelEnv("V10", max_steps=60), num_cycles=80)


def test_pettingzoo_frozen_agents_leave_and_never_return():
    from swarm_gym.pettingzoo import SwarmPathParallelEnv

    env = SwarmPathParallelEnv("V10")
    env.reset(seed=2)
    env.core.engine.e_pos[0, 0] = env.core.engine.p_pos[0, 3] + np.array([0.05, 0.0])
    _, _, term, _, _ = env.step({a: np.zeros(2, dtype=np.float32) for a in env.agents})
    assert term["pursuer_3"] and "pursuer_3" not in env.agents
    for _ in range(20):
        if not env.agents:
            break
        env.step({a: np.zeros(2, dtype=np.float32) for a in env.agents})
        assert "pursuer_3" not in env.agents


def test_swarm_gym_does_not_import_agents():
    import subprocess
    import sys

    code = ("import sys, swarm_gym, swarm_gym.envs, swarm_gym.pettingzoo; "
            "print(any(m.split('.')[0] == 'agents' for m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"
    assert swarm_gym.__version__


def test_alloc_random_start_draws_mid_game_rounds():
    env = SwarmAllocEnv("V10", random_start=150)
    ts = []
    for seed in range(12):
        env.reset(seed=seed)
        ts.append(int(env.engine.t[0]))
        assert env.engine.outcome[0] == 0 and env.round.order.size == env.engine.p_active[0].sum()
    assert max(ts) > 20 and len(set(ts)) > 3
    env.reset(seed=3)
    first = env.engine.state_dict()
    env.reset(seed=3)
    assert all(np.array_equal(first[k], v) for k, v in env.engine.state_dict().items())   # seeded
    with pytest.raises(ValueError, match="random_start"):
        SwarmAllocEnv("V10", random_start=-1)


@pytest.mark.parametrize("env_id", ["SwarmAlloc-v0", "SwarmHRL-v0"])
def test_allocation_envs_share_their_base(env_id):
    from swarm_gym.envs.alloc import AllocationEnv

    env = gym.make(env_id, scenario="V10").unwrapped
    assert isinstance(env, AllocationEnv)
    with pytest.raises(ValueError, match="render_mode must be one of"):
        type(env)(scenario="V10", render_mode="ascii")
    with pytest.raises(RuntimeError, match="reset"):
        env.action_masks()
    obs, info = env.reset(seed=3)
    assert np.array_equal(env.action_masks(), obs["action_mask"].astype(bool))
    assert {"effectiveness", "allocation", "pursuer"} <= info.keys()

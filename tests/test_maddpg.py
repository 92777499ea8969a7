"""MADDPG (eqs. 14-15): buffer, targets, batched networks, SB3 behaviour, learning on 1 vs 1."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

from agents.lower import MADDPG, CentralCritic, MultiAgentReplayBuffer
from swarm_gym.envs.path import SwarmPathEnv, SwarmPathVecEnv

th.set_num_threads(1)

SMALL = dict(n_pursuers=3, n_evaders=3, n_obstacles=1, max_steps=20)
TINY_KW = dict(learning_starts=32, batch_size=32, buffer_size=2000, policy_kwargs=dict(net_arch=[16]))


def small_vec(n_envs: int = 2, seed: int = 0, **kw) -> SwarmPathVecEnv:
    return SwarmPathVecEnv(n_envs, scenario="V10", seed=seed, **{**SMALL, **kw})


def params(model: MADDPG) -> dict[str, np.ndarray]:
    return {k: v.detach().cpu().numpy().copy() for k, v in model.policy.state_dict().items()}


# ------------------------------------------------------------------------------------------
# replay buffer
def test_buffer_stores_per_agent_rewards_and_masks() -> None:
    n_i, n_envs = 3, 2
    obs_space = spaces.Box(-1, 1, (n_i, 4), np.float32)
    act_space = spaces.Box(-1, 1, (n_i, 2), np.float32)
    buf = MultiAgentReplayBuffer(10, obs_space, act_space, device="cpu", n_envs=n_envs)
    obs = np.zeros((n_envs, n_i, 4), np.float32)
    act = np.zeros((n_envs, n_i, 2), np.float32)
    infos = [{"agent_rewards": np.array([1.0, 2.0, 3.0]), "agent_active": np.array([True, False, True])},
             {"agent_rewards": np.array([-1.0, -2.0, -3.0]), "agent_active": np.array([True, True, True])}]
    buf.add(obs, obs, act, np.array([6.0, -6.0]), np.array([False, False]), infos)
    # step 2: pursuer 1 of env 0 is frozen; its reward must not count
    infos2 = [{"agent_rewards": np.array([1.0, 5.0, 1.0]), "agent_active": np.array([True, False, True])},
              {"agent_rewards": np.array([0.5, 0.5, 0.5]), "agent_active": np.array([True, True, True])}]
    buf.add(obs, obs, act, np.array([7.0, 1.5]), np.array([False, False]), infos2)
    np.testing.assert_array_equal(buf.agent_rewards[0], [[1, 2, 3], [-1, -2, -3]])
    np.testing.assert_array_equal(buf.next_active[0], [[1, 0, 1], [1, 1, 1]])
    np.testing.assert_array_equal(buf.active[1], [[1, 0, 1], [1, 1, 1]])
    np.testing.assert_array_equal(buf.agent_rewards[1], [[1, 0, 1], [0.5, 0.5, 0.5]])
    s = buf.sample(5)
    assert s.observations.shape == (5, n_i, 4)
    assert s.actions.shape == (5, n_i, 2)
    assert s.agent_rewards.shape == (5, n_i)
    assert s.active.shape == s.next_active.shape == (5, n_i)
    assert s.dones.shape == (5, 1)


def test_buffer_rejects_bad_agent_rewards() -> None:
    buf = MultiAgentReplayBuffer(4, spaces.Box(-1, 1, (2, 3)), spaces.Box(-1, 1, (2, 2)), device="cpu")
    obs, act = np.zeros((1, 2, 3)), np.zeros((1, 2, 2))
    with pytest.raises(ValueError, match="agent_rewards"):
        buf.add(obs, obs, act, np.zeros(1), np.zeros(1), [{"agent_rewards": np.zeros(3)}])
    with pytest.raises(ValueError, match="agent_rewards"):
        buf.add(obs, obs, act, np.zeros(1), np.zeros(1), [{"agent_rewards": np.array([np.nan, 0.0])}])
    with pytest.raises(ValueError, match="observation_space"):
        MultiAgentReplayBuffer(4, spaces.Box(-1, 1, (6,)), spaces.Box(-1, 1, (2, 2)), device="cpu")


def test_terminal_and_truncated_targets_hand_checked() -> None:
    """y^i = R^i + gamma * Q'^i for a truncation; y^i = R^i after a termination or, for the
    pursuer that captured, after a capture."""
    env = DummyVecEnv([lambda: SwarmPathEnv("V10", **SMALL)])
    model = MADDPG("MlpPolicy", env, gamma=0.9, seed=0, **TINY_KW)
    last = model.critic_target.layers[-1]
    with th.no_grad():  # Q'^i(z', a') = 2.0 everywhere
        last.weight.zero_()
        last.bias.fill_(2.0)
    obs = np.zeros((1, 3, 16), np.float32)
    act = np.zeros((1, 3, 2), np.float32)
    r = np.array([1.0, -1.0, 0.5])
    everyone = np.array([True, True, True])
    buf = model.replay_buffer
    # 0: time-limit truncation, 1: termination, 2: pursuer 1 captures (leaves play), episode goes on
    buf.add(obs, obs, act, np.array([r.sum()]), np.array([True]),
            [{"agent_rewards": r, "agent_active": everyone, "TimeLimit.truncated": True}])
    buf.add(obs, obs, act, np.array([r.sum()]), np.array([True]),
            [{"agent_rewards": r, "agent_active": everyone, "TimeLimit.truncated": False}])
    buf.add(obs, obs, act, np.array([r.sum()]), np.array([False]),
            [{"agent_rewards": r, "agent_active": np.array([True, False, True])}])
    # 3: pursuer 1 is frozen: no reward, no loss
    buf.add(obs, obs, act, np.array([1.5]), np.array([False]),
            [{"agent_rewards": r, "agent_active": np.array([True, False, True])}])
    data = buf._get_samples(np.arange(4))
    y = model.critic_targets(data).numpy()
    np.testing.assert_allclose(y[0], [1.0 + 1.8, -1.0 + 1.8, 0.5 + 1.8], rtol=1e-6)
    np.testing.assert_allclose(y[1], [1.0, -1.0, 0.5], rtol=1e-6)
    np.testing.assert_allclose(y[2], [1.0 + 1.8, -1.0, 0.5 + 1.8], rtol=1e-6)
    np.testing.assert_allclose(y[3], [1.0 + 1.8, 0.0, 0.5 + 1.8], rtol=1e-6)
    np.testing.assert_array_equal(data.active.numpy(), [[1, 1, 1], [1, 1, 1], [1, 1, 1], [1, 0, 1]])


@pytest.mark.parametrize("features", ["raw", "polar"])
def test_critic_own_action_matches_reference(features: str) -> None:
    """The batched actor-loss critic equals replacing each agent's slot one at a time."""
    th.manual_seed(0)
    n_i, d, a, b = 4, 5, 2, 7
    critic = CentralCritic(n_i, d, a, [8, 8], action_features=features)
    obs, act, own = th.randn(b, n_i, d), th.rand(b, n_i, a) * 2 - 1, th.rand(b, n_i, a) * 2 - 1
    fast = critic.q_own_action(obs, act, own)
    for i in range(n_i):
        mixed = act.clone()
        mixed[:, i] = own[:, i]
        th.testing.assert_close(fast[:, i], critic(obs, mixed)[:, i], rtol=1e-5, atol=1e-5)
    # gradients reach only agent i's own action through critic i
    own.requires_grad_(True)
    critic.q_own_action(obs, act, own)[:, 0].sum().backward()
    assert own.grad is not None and own.grad[:, 1:].abs().max() == 0 and own.grad[:, 0].abs().max() > 0


# ------------------------------------------------------------------------------------------
# SB3 behaviour
def test_save_load_round_trip_and_continue(tmp_path) -> None:
    env = small_vec()
    model = MADDPG("MlpPolicy", env, seed=1, **TINY_KW)
    model.learn(80)
    obs = env.reset()
    before_act, _ = model.predict(obs, deterministic=True)
    path = tmp_path / "maddpg.zip"
    model.save(path)
    loaded = MADDPG.load(path, env=env)
    after_act, _ = loaded.predict(obs, deterministic=True)
    np.testing.assert_array_equal(before_act, after_act)
    p0, p1 = params(model), params(loaded)
    assert p0.keys() == p1.keys()
    for k in p0:
        np.testing.assert_array_equal(p0[k], p1[k], err_msg=k)
    assert loaded.policy.share_actor == model.policy.share_actor
    assert loaded.tau == 0.01 and loaded.batch_size == 32
    loaded.learn(64, reset_num_timesteps=False)
    assert loaded.num_timesteps > model.num_timesteps
    changed = any(not np.array_equal(p1[k], v) for k, v in params(loaded).items())
    assert changed


def test_predict_single_batch_and_other_swarm_size() -> None:
    env = small_vec(n_envs=2, ability_obs=True)
    model = MADDPG("MlpPolicy", env, seed=0, policy_kwargs=dict(net_arch=[16], share_actor="all"),
                   learning_starts=10, batch_size=16)
    obs = env.reset()
    single, _ = model.predict(obs[0], deterministic=True)
    batch, _ = model.predict(obs, deterministic=True)
    assert single.shape == (3, 2) and batch.shape == (2, 3, 2)
    np.testing.assert_allclose(single, batch[0], rtol=1e-6)
    # a shared actor acts on a bigger swarm without retraining
    big = SwarmPathVecEnv(2, scenario="V35", ability_obs=True, seed=0)
    act, _ = model.predict(big.reset(), deterministic=True)
    assert act.shape == (2, 35, 2) and np.all(np.abs(act) <= 1)
    with pytest.raises(ValueError, match="observation"):
        model.predict(np.zeros((3, 7), np.float32))


def test_level_sharing_groups_and_per_agent_refuses_other_size() -> None:
    env = SwarmPathVecEnv(1, scenario="V10", seed=0, max_steps=5)
    level = MADDPG("MlpPolicy", env, seed=0, policy_kwargs=dict(net_arch=[16], share_actor="level"))
    obs = SwarmPathVecEnv(1, scenario="V20", seed=3).reset()[0]
    act, _ = level.predict(obs, deterministic=True)
    # pursuers of the same ability level with identical observations act identically
    same = obs.copy()
    same[5] = same[0]
    a2, _ = level.predict(same, deterministic=True)
    np.testing.assert_allclose(a2[5], a2[0], rtol=1e-6)
    assert level.actor.layers[0].weight.shape[0] == 5
    per_agent = MADDPG("MlpPolicy", env, seed=0, policy_kwargs=dict(net_arch=[16], share_actor="per_agent"))
    assert per_agent.actor.layers[0].weight.shape[0] == 10
    with pytest.raises(ValueError, match="per_agent"):
        per_agent.predict(obs, deterministic=True)
    assert act.shape == (20, 2)


@pytest.mark.parametrize("vec", ["dummy", "subproc", "native"])
def test_learns_with_every_vec_env(vec: str, tmp_path) -> None:
    if vec == "native":
        env = small_vec(n_envs=2)
    else:
        env = make_vec_env(SwarmPathEnv, n_envs=2, seed=0, env_kwargs=dict(scenario="V10", **SMALL),
                           vec_env_cls=DummyVecEnv if vec == "dummy" else SubprocVecEnv)
    model = MADDPG("MlpPolicy", env, seed=0, tensorboard_log=str(tmp_path), **TINY_KW)
    model.learn(100, progress_bar=(vec == "native"), log_interval=1)
    assert model.num_timesteps >= 100 and model._n_updates > 0
    env.close()


def test_tensorboard_scalars(tmp_path) -> None:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    model = MADDPG("MlpPolicy", small_vec(n_envs=2), seed=0, tensorboard_log=str(tmp_path), **TINY_KW)
    model.learn(120, log_interval=1)
    runs = sorted(tmp_path.iterdir())
    assert runs and runs[0].name.startswith("MADDPG")
    acc = EventAccumulator(str(runs[0]))
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    for tag in ("train/actor_loss", "train/critic_loss", "rollout/agent_reward_mean", "rollout/ep_captures_mean",
                "rollout/ep_collisions_mean"):
        assert tag in tags, tag


def test_seeded_runs_identical_after_200_steps() -> None:
    runs = []
    for _ in range(2):
        model = MADDPG("MlpPolicy", small_vec(n_envs=1, seed=5), seed=7, **TINY_KW)
        model.learn(200)
        runs.append(params(model))
    for k in runs[0]:
        np.testing.assert_array_equal(runs[0][k], runs[1][k], err_msg=k)


def test_bad_arguments_raise() -> None:
    env = small_vec()
    with pytest.raises(ValueError, match="action_noise"):
        MADDPG("MlpPolicy", env, action_noise=NormalActionNoise(np.zeros(3), np.ones(3)))  # rl-zoo's shape
    with pytest.raises(ValueError, match="share_actor"):
        MADDPG("MlpPolicy", env, policy_kwargs=dict(share_actor="team"))
    with pytest.raises(ValueError, match="noise_std"):
        MADDPG("MlpPolicy", env, noise_std=-1.0)
    ok = MADDPG("MlpPolicy", env, action_noise=NormalActionNoise(np.zeros((3, 2)), 0.1 * np.ones((3, 2))),
                **TINY_KW)
    ok.learn(40)


def test_noise_std_decays() -> None:
    model = MADDPG("MlpPolicy", small_vec(n_envs=1), noise_std=0.4, noise_std_final=0.1, noise_decay_fraction=0.5,
                   **TINY_KW)
    model._current_progress_remaining = 1.0
    assert model.current_noise_std() == pytest.approx(0.4)
    model._current_progress_remaining = 0.75
    assert model.current_noise_std() == pytest.approx(0.25)
    model._current_progress_remaining = 0.2
    assert model.current_noise_std() == pytest.approx(0.1)


def test_polar_head_actions_and_round_trip(tmp_path) -> None:
    """The polar head gives actions in [-1, 1]; headings -pi and +pi are one critic input."""
    env = small_vec()
    model = MADDPG("MlpPolicy", env, seed=0, policy_kwargs=dict(net_arch=[16], action_head="polar"), **{
        k: v for k, v in TINY_KW.items() if k != "policy_kwargs"})
    model.learn(64)
    obs = env.reset()
    act, _ = model.predict(obs, deterministic=True)
    assert act.shape == (2, 3, 2) and np.all(np.abs(act) <= 1)
    west = th.tensor([[[0.5, 1.0]]]), th.tensor([[[0.5, -1.0]]])
    from agents.lower.heads import polar_features

    th.testing.assert_close(polar_features(west[0]), polar_features(west[1]), atol=1e-6, rtol=0)
    model.save(tmp_path / "polar.zip")
    loaded = MADDPG.load(tmp_path / "polar.zip")
    assert loaded.policy.action_head == "polar"
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], act)
    with pytest.raises(ValueError, match="action_head"):
        MADDPG("MlpPolicy", env, policy_kwargs=dict(action_head="square"))


def test_actor_warmup_keeps_actor_fixed() -> None:
    model = MADDPG("MlpPolicy", small_vec(), seed=0, actor_warmup_updates=10_000, **TINY_KW)
    before = {k: v.clone() for k, v in model.actor.state_dict().items()}
    model.learn(80)
    assert model._n_updates > 0
    for k, v in model.actor.state_dict().items():
        th.testing.assert_close(v, before[k], rtol=0, atol=0)


def test_behaviour_clone_and_anchor() -> None:
    """The warm start fits straight-line pursuit (polar head) and the anchored actor loss trains."""
    from agents.lower.heads import polar_features
    from agents.lower.pretrain import behaviour_clone
    from swarm_gym.policies import StraightLinePursuit

    env = small_vec(n_envs=2)
    teacher = StraightLinePursuit()
    model = MADDPG("MlpPolicy", env, seed=0, anchor_policy=teacher, actor_warmup_updates=5,
                   policy_kwargs=dict(net_arch=[32], action_head="polar"),
                   **{k: v for k, v in TINY_KW.items() if k != "policy_kwargs"})
    obs = env.reset()
    feat = lambda a: polar_features(th.as_tensor(a, dtype=th.float32))  # noqa: E731
    err_before = float(((feat(model.predict(obs, deterministic=True)[0]) - feat(teacher(obs))) ** 2).sum(-1).mean())
    behaviour_clone(model, teacher, env, steps=40, fit_updates=400, batch_size=64)
    assert model.replay_buffer.pos == 40
    test_obs = small_vec(n_envs=2, seed=99).reset()
    act, _ = model.predict(test_obs, deterministic=True)
    err_after = float(((feat(act) - feat(teacher(test_obs))) ** 2).sum(-1).mean())
    assert err_after < 0.25 * err_before, (err_before, err_after)
    model.learning_starts = 0
    model.learn(40, reset_num_timesteps=False)
    assert model._n_updates > 5
    with pytest.raises(ValueError, match="anchor_policy"):
        MADDPG("MlpPolicy", env, anchor_policy=3)


# ------------------------------------------------------------------------------------------
# residual head, reward scale, paired comparison (ours, for beating straight-line pursuit)
def test_residual_head_starts_as_pursuit_and_bounds_the_correction(tmp_path) -> None:
    """A fresh residual actor is straight-line pursuit; a trained one stays within its bounds,
    round-trips through save/load and acts on another swarm size (shared actors)."""
    from agents.lower.heads import polar_features, residual_action
    from swarm_gym.policies import StraightLinePursuit

    env = small_vec()
    model = MADDPG("MlpPolicy", env, seed=0, reward_scale=0.05, correction_penalty=0.1, learning_starts=32,
                   batch_size=32, buffer_size=2000, policy_kwargs=dict(net_arch=[16], action_head="residual"))
    obs = env.reset()
    feat = lambda a: polar_features(th.as_tensor(a, dtype=th.float32))  # noqa: E731
    pursuit = StraightLinePursuit()
    th.testing.assert_close(feat(model.predict(obs, deterministic=True)[0]), feat(pursuit(obs)), atol=1e-5, rtol=0)
    model.learn(96)
    act, _ = model.predict(obs, deterministic=True)
    assert act.shape == (2, 3, 2) and np.all(np.abs(act) <= 1)
    # the heading differs from pursuit's by at most heading_scale * pi (0.5 pi: the target is never behind)
    cos_turn = (feat(act)[..., 1:] * feat(pursuit(obs))[..., 1:]).sum(-1)
    has = np.any(obs[..., 2:4] != 0, axis=-1)
    assert th.all(cos_turn[th.as_tensor(has)] >= -1e-5)
    # hand-checked head: target due north, correction (0.5, 0.5) -> a0 = 0.5, heading north + pi/4
    o = th.zeros(1, 2, 16)
    o[0, 0, 3] = 0.2
    a = residual_action(o, th.tensor([[[0.5, 0.5], [0.3, 0.3]]]), 1.0, 0.5)
    th.testing.assert_close(a, th.tensor([[[0.5, 0.75], [-1.0, 0.0]]]))  # row 1 has no target: (-1, 0)
    model.save(tmp_path / "residual.zip")
    loaded = MADDPG.load(tmp_path / "residual.zip")
    assert loaded.policy.action_head == "residual" and loaded.reward_scale == 0.05
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], act)
    big = SwarmPathVecEnv(1, scenario="V10", seed=1, n_pursuers=7, n_evaders=7, n_obstacles=1, max_steps=20).reset()
    assert loaded.predict(big[0], deterministic=True)[0].shape == (7, 2)
    with pytest.raises(ValueError, match="residual_scale"):
        MADDPG("MlpPolicy", env, policy_kwargs=dict(action_head="residual", residual_scale=(1.0, -1.0)))
    with pytest.raises(ValueError, match="reward_scale"):
        MADDPG("MlpPolicy", env, reward_scale=0.0)
    with pytest.raises(ValueError, match="correction_penalty"):
        MADDPG("MlpPolicy", env, correction_penalty=float("nan"))


def test_reward_scale_multiplies_the_reward_term_of_the_target() -> None:
    """y = s * R + gamma * (1 - d) m' Q'; the bootstrap term does not depend on s."""
    env = small_vec()
    models = [MADDPG("MlpPolicy", env, seed=0, reward_scale=s, **TINY_KW) for s in (1.0, 0.1)]
    models[0].learn(40)
    data = models[0].replay_buffer.sample(16)
    models[1].policy.load_state_dict(models[0].policy.state_dict())
    y1, y01 = (m.critic_targets(data) for m in models)
    th.testing.assert_close(y1 - y01, 0.9 * data.agent_rewards, rtol=1e-5, atol=1e-4)


def test_paired_difference_hand_checked() -> None:
    from agents.evaluation.stats import paired_difference

    m, se = paired_difference(np.array([3.0, 5.0, 4.0]), np.array([1.0, 2.0, 3.0]))
    # d = (2, 3, 1): mean 2, sample std 1, se 1 / sqrt(3)
    assert m == pytest.approx(2.0) and se == pytest.approx(1.0 / np.sqrt(3.0))
    with pytest.raises(ValueError, match="paired"):
        paired_difference(np.array([1.0]), np.array([2.0]))


def test_pretrain_lower_defaults_write_a_loadable_size_free_model(tmp_path) -> None:
    """The defaults the ITM uses (residual head, pursuit rollouts first, scaled rewards) write a
    model that MADDPG.load restores and that acts on another swarm size; the paper's setting runs too."""
    from agents.lower.pretrain import PAPER_MODEL_KWARGS, pretrain_lower

    tiny = dict(learning_starts=16, batch_size=32, buffer_size=2000)
    model = pretrain_lower("V10", episodes=1, n_envs=2, seed=0, out_dir=tmp_path / "ours", net_arch=[16],
                           warm_start_steps=20, model_kwargs=tiny, **SMALL)
    assert model.policy.action_head == "residual" and model.reward_scale == 0.05
    assert model._n_updates > 0
    for name in ("model.zip", "learning_curve.png", "learning_curve.csv", "config.json"):
        assert (tmp_path / "ours" / name).is_file()
    loaded = MADDPG.load(tmp_path / "ours" / "model.zip", device="cpu")
    obs = SwarmPathVecEnv(2, scenario="V10", seed=5, n_pursuers=6, n_evaders=6, n_obstacles=1).reset()
    act, _ = loaded.predict(obs, deterministic=True)
    assert act.shape == (2, 6, 2) and np.all(np.abs(act) <= 1)
    paper = pretrain_lower("V10", episodes=1, n_envs=2, seed=0, out_dir=tmp_path / "paper", net_arch=[16],
                           action_head="tanh", warm_start=None, model_kwargs={**PAPER_MODEL_KWARGS, **tiny}, **SMALL)
    assert paper.policy.action_head == "tanh" and paper.reward_scale == 1.0


# ------------------------------------------------------------------------------------------
# n-step returns
def _n_step_model(n_steps: int, buffer_size: int = 10) -> MADDPG:
    """A 3-pursuer model whose target critic is Q'^i = 2 everywhere, gamma 0.9."""
    env = DummyVecEnv([lambda: SwarmPathEnv("V10", **SMALL)])
    model = MADDPG("MlpPolicy", env, gamma=0.9, seed=0, **{**TINY_KW, "buffer_size": buffer_size},
                   replay_buffer_kwargs=dict(n_steps=n_steps, gamma=0.9))
    last = model.critic_target.layers[-1]
    with th.no_grad():
        last.weight.zero_()
        last.bias.fill_(2.0)
    return model


def test_n_step_targets_hand_checked_truncation_capture_termination() -> None:
    """n = 3, gamma 0.9: step 0 normal, 1 pursuer 1 captures, 2 time-limit truncation, 3 new
    episode, 4 termination, 5 new episode (the newest transition). A sum stops at the episode's
    end (truncation: bootstrap with gamma^m; termination: none), at a capture (that pursuer: no
    bootstrap) and at the write position."""
    model = _n_step_model(3)
    buf = model.replay_buffer
    act = np.zeros((1, 3, 2), np.float32)
    r = np.array([[1.0, 2.0, 3.0], [10.0, 20.0, 30.0], [100.0, 200.0, 300.0],
                  [-1.0, -2.0, -3.0], [-10.0, -20.0, -30.0], [5.0, 6.0, 7.0]])
    everyone, captured = np.array([True, True, True]), np.array([True, False, True])
    steps = [(False, False, everyone), (False, False, captured), (True, True, captured),
             (False, False, everyone), (True, False, everyone), (False, False, everyone)]
    for k, (done, truncated, active) in enumerate(steps):
        obs = np.full((1, 3, 16), k, np.float32)
        buf.add(obs, obs + 0.5, act, np.array([r[k].sum()]), np.array([done]),
                [{"agent_rewards": r[k], "agent_active": active, "TimeLimit.truncated": truncated}])
    data = buf._get_samples(np.arange(6))
    y = model.critic_targets(data).numpy()
    g = 0.9
    expected = np.array([
        # t=0: 3 steps; pursuer 1 is frozen after step 1 (its step-2 reward is masked), no bootstrap
        [r[0, 0] + g * r[1, 0] + g**2 * r[2, 0] + g**3 * 2, r[0, 1] + g * r[1, 1],
         r[0, 2] + g * r[1, 2] + g**2 * r[2, 2] + g**3 * 2],
        # t=1: the truncation at step 2 ends the sum and bootstraps with gamma^2
        [r[1, 0] + g * r[2, 0] + g**2 * 2, r[1, 1], r[1, 2] + g * r[2, 2] + g**2 * 2],
        # t=2: the truncation itself; pursuer 1 is out of play
        [r[2, 0] + g * 2, 0.0, r[2, 2] + g * 2],
        # t=3: the termination at step 4 ends the sum without bootstrap
        r[3] + g * r[4],
        r[4],
        # t=5: nothing written after it yet
        r[5] + g * 2,
    ])
    np.testing.assert_allclose(y, expected, rtol=1e-6)
    # the bootstrap observation is the next observation of the sum's last step
    np.testing.assert_array_equal(data.next_observations[:, 0, 0].numpy(), [2.5, 2.5, 2.5, 4.5, 4.5, 5.5])
    np.testing.assert_array_equal(data.observations[:, 0, 0].numpy(), np.arange(6))
    np.testing.assert_array_equal(data.next_active.numpy()[:, 1], [0, 0, 0, 1, 1, 1])
    np.testing.assert_array_equal(data.dones.numpy()[:, 0], [0, 0, 0, 1, 1, 0])


def test_n_step_sum_wraps_the_circular_buffer_but_stops_at_the_write_position() -> None:
    """Buffer of 4 after 6 steps (no episode end): slots hold steps [4, 5, 2, 3], write position 2."""
    model = _n_step_model(3, buffer_size=4)
    buf = model.replay_buffer
    act = np.zeros((1, 3, 2), np.float32)
    for k in range(6):
        obs = np.full((1, 3, 16), k, np.float32)
        rk = np.full(3, float(k + 1))
        buf.add(obs, obs + 0.5, act, np.array([rk.sum()]), np.array([False]), [{"agent_rewards": rk}])
    assert buf.full and buf.pos == 2
    data = buf._get_samples(np.arange(4))
    y = model.critic_targets(data).numpy()[:, 0]
    g = 0.9
    # slot 0 = step 4: steps 4, 5 (step 5 is the newest); slot 1 = step 5 alone;
    # slot 2 = step 2: steps 2, 3, 4 across the end of the array; slot 3 = step 3: steps 3, 4, 5
    np.testing.assert_allclose(y, [5 + g * 6 + g**2 * 2, 6 + g * 2, 3 + g * 4 + g**2 * 5 + g**3 * 2,
                                   4 + g * 5 + g**2 * 6 + g**3 * 2], rtol=1e-6)
    np.testing.assert_array_equal(data.next_observations[:, 0, 0].numpy(), [5.5, 5.5, 4.5, 5.5])


def test_n_step_code_with_one_step_equals_the_one_step_targets() -> None:
    """n = 1 keeps the 1-step samples (no discounts), and the n-step sampler run with n = 1 gives the
    same targets y^i = R^i + gamma (1 - d) m' Q'^i on a real rollout with captures and episode ends."""
    env = small_vec(n_envs=2, max_steps=8)
    model = MADDPG("MlpPolicy", env, seed=0, replay_buffer_kwargs=dict(n_steps=1), **TINY_KW)
    model.learn(120)
    buf = model.replay_buffer
    assert buf.n_steps == 1 and buf.dones.sum() > 0
    batch = np.arange(buf.pos)
    np.random.seed(3)  # noqa: NPY002
    one = buf._get_samples(batch)
    assert one.discounts is None
    np.random.seed(3)  # noqa: NPY002
    env_indices = np.random.randint(0, high=buf.n_envs, size=(len(batch),))  # noqa: NPY002
    buf.gamma = model.gamma
    n1 = buf._get_n_step_samples(batch, env_indices, None)
    th.testing.assert_close(model.critic_targets(n1), model.critic_targets(one))
    th.testing.assert_close(n1.discounts, model.gamma * (1 - one.dones) * one.next_active)


def test_n_step_training_runs_and_pretrain_passes_n_steps(tmp_path) -> None:
    from agents.lower.pretrain import pretrain_lower

    with pytest.raises(ValueError, match="n_steps"):
        MultiAgentReplayBuffer(4, spaces.Box(-1, 1, (2, 3)), spaces.Box(-1, 1, (2, 2)), device="cpu", n_steps=0)
    tiny = dict(learning_starts=16, batch_size=32, buffer_size=2000, n_steps=4, gamma=0.95)
    model = pretrain_lower("V10", episodes=1, n_envs=2, seed=0, out_dir=tmp_path, net_arch=[16],
                           warm_start_steps=20, model_kwargs=tiny, **SMALL)
    assert model.replay_buffer.n_steps == 4 and model.replay_buffer.gamma == 0.95
    data = model.replay_buffer.sample(64)
    assert data.discounts is not None and data.discounts.shape == (64, 3)
    # every factor is gamma^m (m = 1..4) or 0
    allowed = th.tensor([0.0] + [0.95 ** m for m in range(1, 5)])
    assert th.isclose(data.discounts.reshape(-1, 1), allowed).any(dim=1).all()
    assert th.isfinite(model.critic_targets(data)).all() and model._n_updates > 0


def test_lead_pursuit_hand_checked() -> None:
    """Target 10 m east moving north at 1 m/s: lead time min(0.8 * 10 / 1, 3) = 3 s, so the pursuer
    heads at (10, 3); no target: zero speed, like straight-line pursuit."""
    from agents.lower.pretrain import LeadPursuit

    obs = np.zeros((2, 16), np.float32)
    obs[0, 2:4] = (1.0, 0.0)     # relative position / POS_SCALE
    obs[0, 10:12] = (0.0, 1.0)   # target velocity, m/s
    act = LeadPursuit()(obs)
    np.testing.assert_allclose(act[0], [1.0, np.arctan2(3.0, 10.0) / np.pi], rtol=1e-6)
    np.testing.assert_array_equal(act[1], [-1.0, 0.0])
    # a still target: straight at it
    obs[0, 10:12] = 0.0
    np.testing.assert_allclose(LeadPursuit()(obs[None])[0, 0], [1.0, 0.0], atol=1e-7)


def test_lead_warm_start_clones_the_teacher_into_the_residual_actor(tmp_path) -> None:
    """warm_start="lead" fits the residual head to LeadPursuit (no training steps here: the
    learning budget is the warm start's), and anchor="lead" regularises towards it."""
    from agents.lower.pretrain import LeadPursuit, behaviour_clone

    env = small_vec(n_envs=2)
    model = MADDPG("MlpPolicy", env, seed=0, policy_kwargs=dict(net_arch=[32, 32], action_head="residual",
                                                                residual_scale=(1.0, 0.25)),
                   learning_starts=16, batch_size=32, buffer_size=4000)
    loss = behaviour_clone(model, LeadPursuit(), env, steps=100, fit_updates=600, seed=0)
    obs = small_vec(n_envs=4, seed=7).reset()
    act, _ = model.predict(obs, deterministic=True)
    teacher = LeadPursuit()(obs)
    has = np.any(obs[..., 2:4] != 0, axis=-1)
    err = np.abs((act[..., 1] - teacher[..., 1] + 1.0) % 2.0 - 1.0)[has]
    assert loss < 0.01 and err.mean() < 0.02, (loss, err.mean())
    with pytest.raises(ValueError, match="anchor"):
        from agents.lower.pretrain import pretrain_lower

        pretrain_lower("V10", episodes=1, n_envs=2, out_dir=tmp_path, anchor="lag", **SMALL)


def test_pretrain_lower_defaults_follow_the_warm_start(tmp_path) -> None:
    """The lead warm start (default) anchors to LeadPursuit with 8-step returns at gamma 0.9; the
    pursuit warm start keeps its own defaults (penalty 0.3, 1-step, gamma 0.99, no anchor)."""
    from agents.lower.pretrain import LeadPursuit, pretrain_lower

    tiny = dict(learning_starts=16, batch_size=32, buffer_size=2000)
    lead = pretrain_lower("V10", episodes=1, n_envs=2, seed=0, out_dir=tmp_path / "lead", net_arch=[16],
                          warm_start_steps=20, model_kwargs=tiny, **SMALL)
    assert isinstance(lead.anchor_policy, LeadPursuit) and lead.anchor_weight == 20.0
    assert lead.replay_buffer.n_steps == 8 and lead.gamma == lead.replay_buffer.gamma == 0.9
    assert lead.correction_penalty == 0.0
    chase = pretrain_lower("V10", episodes=1, n_envs=2, seed=0, out_dir=tmp_path / "pursuit", net_arch=[16],
                           warm_start="pursuit", warm_start_steps=20, model_kwargs=tiny, **SMALL)
    assert chase.anchor_policy is None and chase.correction_penalty == 0.3
    assert chase.replay_buffer.n_steps == 1 and chase.gamma == 0.99

"""Batched cross-training: the options wrapper on an instance pool, the lower layer's batched
transitions, and an ITM run over several worlds (E_c counted over all of them, resume)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

from agents.itm.cross import LowerCrossTrainer
from agents.itm.run import train_itm
from agents.lower import MADDPG
from agents.upper.pretrain import InstancePool
from swarm_gym.envs import SwarmHRLEnv
from swarm_gym.envs.hrl_vec import SwarmHRLVecEnv
from swarm_gym.envs.path import SwarmPathVecEnv

KWARGS = {"scenario": "V10", "max_steps": 80}
POOL = [11, 12, 13]


def lower_trainer() -> LowerCrossTrainer:
    model = MADDPG("MlpPolicy", SwarmPathVecEnv(1, "V10", seed=0), seed=0, batch_size=10**6,
                   policy_kwargs=dict(share_actor="level"))
    return LowerCrossTrainer(model, noise_std=0.1, seed=5)


def play(env, steps: int, seed: int) -> list[tuple]:
    rng = np.random.default_rng(seed)
    obs, out = env.reset(), []
    for _ in range(steps):
        mask = obs["action_mask"].astype(bool)
        obs, r, d, _ = env.step(np.array([rng.choice(np.flatnonzero(m)) for m in mask]))
        out.append((obs["candidates"].copy(), r.astype(np.float32), d.copy()))
    return out


def test_pool_world_plays_as_instance_pool_env() -> None:
    """One world on a pool of instances = SwarmHRL-v0 in InstancePool (as the one-world ITM
    played it), seeded alike: equal observations, rewards, dones, and equal lower transitions
    stored by the cross-trainer."""
    t_single, t_batched = lower_trainer(), lower_trainer()
    single = DummyVecEnv([lambda: Monitor(InstancePool(
        SwarmHRLEnv(lower_policy=t_single, lower_step_callback=t_single, **KWARGS), POOL, seed=99))])
    batched = SwarmHRLVecEnv(1, lower_policy=t_batched, lower_step_callback=t_batched, instance_seeds=POOL,
                             seed=99, **KWARGS)
    single.seed(3)
    batched.seed(3)
    a, b = play(single, 300, 0), play(batched, 300, 0)
    assert sum(int(x[2].sum()) for x in a) >= 3                       # several episodes, several instances
    for k, (x, y) in enumerate(zip(a, b, strict=True)):
        np.testing.assert_array_equal(x[0], y[0], err_msg=f"obs at {k}")
        np.testing.assert_array_equal(x[1], y[1], err_msg=f"reward at {k}")
        np.testing.assert_array_equal(x[2], y[2], err_msg=f"done at {k}")
    rb_s, rb_b = t_single.model.replay_buffer, t_batched.model.replay_buffer
    assert rb_s.size() == rb_b.size() > 100 and t_single.steps == t_batched.steps
    n = rb_s.size()
    for name in ("observations", "next_observations", "actions", "rewards", "dones", "timeouts", "agent_rewards",
                 "active", "next_active"):
        np.testing.assert_array_equal(getattr(rb_s, name)[:n], getattr(rb_b, name)[:n], err_msg=name)


def test_pool_draws_only_pool_instances() -> None:
    """Every world reset plays one of the pool's instances: the starting positions repeat."""
    env = SwarmHRLVecEnv(4, instance_seeds=[5], seed=0, **KWARGS)
    env.reset()
    starts = env.engine.p_pos.copy()
    np.testing.assert_array_equal(starts[0], starts[3])
    with pytest.raises(ValueError, match="instance_seeds"):
        SwarmHRLVecEnv(2, instance_seeds=[], **KWARGS)


def test_add_rows_rejects_bad_input() -> None:
    rb = lower_trainer().model.replay_buffer
    obs = np.zeros((2, *rb.obs_shape), dtype=np.float32)
    bad = np.full((2, rb.n_agents), np.nan)
    act = np.ones((2, rb.n_agents), dtype=bool)
    with pytest.raises(ValueError, match="agent_rewards"):
        rb.add_rows(obs, obs, np.zeros((2, rb.n_agents, 2)), bad, act, act, np.zeros(2), np.zeros(2))


def test_batched_itm_counts_episodes_in_all_and_resumes(tmp_path) -> None:
    """Three worlds: E_c counts finished episodes of every world; a run stopped after 2 episodes
    resumes to E_c with its counters, curve and final models."""
    cfg = dict(ablation="ITM/UL&LL", e_c=5, n_worlds=3, checkpoint_every=2, cross_train_upper=True,
               overrides={"max_steps": 60})
    run = train_itm("V10", preset="quick", out=tmp_path, until_episodes=2, **cfg)
    assert run.state.cross_episodes == 2 and run.state.phase == "cross"
    steps_before = run.state.lower_steps
    assert steps_before > 0 and run.upper.replay_buffer.n_envs == 3
    run = train_itm("V10", preset="quick", out=tmp_path, resume=True, **cfg)
    assert run.state.phase == "done" and run.state.cross_episodes == 5
    assert [row[0] for row in run.curve] == [1, 2, 3, 4, 5]
    assert run.state.lower_steps > steps_before
    # every lower step of every world is in the lower layer's replay buffer
    assert run.lower.replay_buffer.size() == run.state.lower_steps < run.lower.replay_buffer.buffer_size
    saved = json.loads((tmp_path / "config.json").read_text())
    assert saved["n_worlds"] == 3
    assert (tmp_path / "upper.zip").exists() and (tmp_path / "lower.zip").exists()


def test_parallel_pretraining_gives_the_sequential_layers(tmp_path) -> None:
    """The two pre-trainings in two processes give the same upper and lower models as in turn."""
    import torch as th

    from agents.upper import IMVEDQN
    from tests.test_itm import TINY

    cfg = TINY
    runs = {flag: train_itm("V10", preset="quick", out=tmp_path / str(flag), until_episodes=0,
                            parallel_pretrain=flag, **cfg) for flag in (True, False)}
    assert runs[True].state.phase == runs[False].state.phase == "cross"
    assert set(runs[True].state.wall_seconds) >= {"pretrain", "upper", "lower"}
    models = {flag: (IMVEDQN.load(tmp_path / str(flag) / "upper_pretrain" / "model.zip", device="cpu"),
                     MADDPG.load(tmp_path / str(flag) / "lower_pretrain" / "model.zip", device="cpu"))
              for flag in runs}
    for k in (0, 1):
        a, b = models[True][k].policy.state_dict(), models[False][k].policy.state_dict()
        assert a.keys() == b.keys()
        for name in a:
            assert th.equal(a[name], b[name]), name


def test_batched_cross_training_reaches_e_c_with_more_worlds_than_episodes(tmp_path) -> None:
    """E_c smaller than the number of worlds: the decision budget given to learn() covers whole
    episodes of every world, so the run still ends at E_c episodes (it used to stop at 0)."""
    run = train_itm("V10", preset="quick", out=tmp_path, ablation="ITM/UL&LL", e_c=2, n_worlds=8,
                    checkpoint_every=1, overrides={"max_steps": 40})
    assert run.state.phase == "done" and run.state.cross_episodes == 2


def test_linked_rows_give_the_n_step_sums_of_each_world_alone() -> None:
    """The lower layer's n-step returns in batched cross-training: rows of interleaved worlds
    (add_rows with worlds) sample the same n-step returns as one buffer per world filled in order by
    add() (the contiguous n-step sampler), through episode ends, frozen agents and a wrapped ring."""
    from gymnasium import spaces

    from agents.lower.buffers import MultiAgentReplayBuffer

    n_i, d, n, gamma = 3, 4, 4, 0.9
    obs_space = spaces.Box(-1, 1, (n_i, d), dtype=np.float32)
    act_space = spaces.Box(-1, 1, (n_i, 2), dtype=np.float32)
    rng = np.random.default_rng(0)
    mixed = MultiAgentReplayBuffer(70, obs_space, act_space, device="cpu", n_steps=n, gamma=gamma)
    alone = [MultiAgentReplayBuffer(200, obs_space, act_space, device="cpu", n_steps=n, gamma=gamma)
             for _ in range(3)]
    rows_of: list[tuple[int, int]] = []                   # (world, its row in `alone`) per mixed row
    active = np.ones((3, n_i), dtype=bool)
    for _ in range(60):
        worlds = np.sort(rng.choice(3, size=rng.integers(1, 4), replace=False))
        w = len(worlds)
        o, o2 = rng.normal(size=(w, n_i, d)).astype(np.float32), rng.normal(size=(w, n_i, d)).astype(np.float32)
        a, r = rng.uniform(-1, 1, (w, n_i, 2)).astype(np.float32), rng.normal(size=(w, n_i))
        before = active[worlds].copy()
        after = before & (rng.random((w, n_i)) > 0.1)
        term, trunc = rng.random(w) < 0.08, rng.random(w) < 0.04
        for k, world in enumerate(worlds):               # the reference: world by world, in order
            rows_of.append((world, alone[world].pos))
            info = {"agent_rewards": r[k], "agent_active": after[k],
                    "TimeLimit.truncated": bool(trunc[k] and not term[k])}
            alone[world].add(o[k:k + 1], o2[k:k + 1], a[k:k + 1], np.array([r[k].sum()]),
                             np.array([bool(term[k] or trunc[k])]), [info])
        mixed.add_rows(o, o2, a, r, before, after, term, trunc, worlds=worlds)
        done = term | trunc
        active[worlds] = np.where(done[:, None], True, after)
    assert mixed.full                                      # the ring wrapped: old links are stale
    kept = np.arange(mixed.buffer_size)
    got = mixed._get_samples(kept)
    first = len(rows_of) - mixed.buffer_size              # mixed row r holds rows_of[first + offset]
    for b, row in enumerate(kept):
        offset = (row - mixed.pos) % mixed.buffer_size
        world, ref_row = rows_of[first + offset]
        ref = alone[world]._get_samples(np.array([ref_row]))
        for name in ("agent_rewards", "next_active", "discounts", "dones"):
            np.testing.assert_allclose(getattr(got, name)[b].numpy(), getattr(ref, name)[0].numpy(), rtol=1e-6,
                                       err_msg=f"{name}, mixed row {row}")
        np.testing.assert_array_equal(got.next_observations[b].numpy(), ref.next_observations[0].numpy())

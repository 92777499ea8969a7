"""The end-to-end DRL baseline (agents/baselines/e2e_drl.py): its observation of all evaders, its
environment-step budget, a tiny training run played through the evaluator, and that it learns."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch as th

from agents.baselines.e2e_drl import EndToEndPolicy, itm_env_steps, train_e2e
from agents.common.errors import CorruptModelError
from agents.evaluation.evaluate import evaluate
from agents.evaluation.scripted import scripted_policy
from agents.itm.config import make_config
from agents.itm.generations import latest_generation
from swarm_gym.engine import SwarmEngine
from swarm_gym.envs.pursuit import SwarmPursuitVecEnv
from swarm_gym.observe import POS_SCALE, all_evaders_observation, lower_observation
from swarm_gym.scenario import ScenarioConfig, preset

th.set_num_threads(1)


def test_observation_shows_every_active_evader_nearest_first() -> None:
    cfg = ScenarioConfig(n_pursuers=2, n_evaders=3, n_obstacles=0)
    eng = SwarmEngine(cfg, n_worlds=1, seed=0)
    eng.reset()
    eng.p_pos[0] = [[0.0, 0.0], [10.0, 0.0]]
    eng.e_pos[0] = [[3.0, 4.0], [-1.0, 0.0], [9.0, 1.0]]
    eng.e_vel[0] = [[0.1, 0.2], [0.3, 0.4], [0.5, 0.6]]
    obs = all_evaders_observation(eng, n_slots=4)
    assert obs.shape == (1, 2, 12 + 16)
    # pursuer 0: evader 1 (1 m), evader 0 (5 m), evader 2; the fourth slot is empty
    slots = obs[0, 0, 12:].reshape(4, 4)
    np.testing.assert_allclose(slots[:3, :2] * POS_SCALE, [[-1.0, 0.0], [3.0, 4.0], [9.0, 1.0]], atol=1e-6)
    np.testing.assert_allclose(slots[:3, 2:], [[0.3, 0.4], [0.1, 0.2], [0.5, 0.6]], atol=1e-6)
    assert np.all(slots[3] == 0.0)
    # pursuer 1 sees evader 2 first; a captured evader leaves every slot
    assert obs[0, 1, 12:14] * POS_SCALE == pytest.approx([-1.0, 1.0], abs=1e-6)
    eng.e_active[0, 1] = False
    assert all_evaders_observation(eng, 4)[0, 0, 12:14] * POS_SCALE == pytest.approx([3.0, 4.0], abs=1e-6)
    # the own, neighbour and obstacle columns are eq. 7's, without the allocated target's
    ref = lower_observation(eng, np.full((1, 2), -1))
    np.testing.assert_array_equal(obs[..., :12], ref[..., [0, 1, 4, 5, 6, 7, 8, 9, 12, 13, 14, 15]])
    with pytest.raises(ValueError, match="n_slots"):
        all_evaders_observation(eng, 0)


def test_env_rewards_r_int_towards_the_nearest_evader() -> None:
    env = SwarmPursuitVecEnv(2, "V10", seed=3)
    obs = env.reset()
    assert obs.shape == (2, 10, 52)
    from swarm_gym.policies import nearest_evader
    _, _, _, infos = env.step(np.zeros((2, 10, 2), dtype=np.float32))
    np.testing.assert_array_equal(infos[0]["allocation"], nearest_evader(env.engine)[0])


def test_budget_counts_the_world_steps_of_each_phase() -> None:
    cfg = make_config("quick", e_pu=10, e_pl=2, e_c=3, lower_envs=4, upper_random_start=50, n_worlds=1,
                      upper_pretrain="eq4", overrides={"max_steps": 100})
    # upper by eq. 4: 10 rounds x up to 50 greedy steps; lower: 4 worlds x (2 x 100 + 3000 warm-start
    # steps of the interception teacher)
    assert itm_env_steps(cfg) == {"upper": 500, "lower": 12800, "cross": 300, "total": 13600}
    # upper by imitation (the default): the rule's games and 2 DAgger rounds, 5 games of up to 100 steps each
    imitation = make_config("quick", e_pl=2, e_c=3, lower_envs=4, n_worlds=1, imitation_iterations=2,
                            imitation_games=5, overrides={"max_steps": 100})
    assert itm_env_steps(imitation)["upper"] == 3 * 5 * 100
    lead = make_config("quick", e_pu=10, e_pl=2, e_c=3, lower_envs=4, upper_random_start=50, n_worlds=1,
                       lower_warm_start="lead", overrides={"max_steps": 100})
    assert itm_env_steps(lead)["lower"] == 4 * (2 * 100 + 600)
    own = make_config("quick", e_pl=2, lower_envs=4, lower_warm_start_steps=50, overrides={"max_steps": 100})
    assert itm_env_steps(own)["lower"] == 4 * (2 * 100 + 50)
    no_pre = make_config("quick", "ITM/UL&LL", e_c=3, n_worlds=1, overrides={"max_steps": 100})
    assert itm_env_steps(no_pre) == {"upper": 0, "lower": 0, "cross": 300, "total": 300}
    # batched cross-training: E_c episodes plus the other 7 worlds' episodes under way at the end
    batched = make_config("quick", "ITM/UL&LL", e_c=3, n_worlds=8, overrides={"max_steps": 100})
    assert itm_env_steps(batched)["cross"] == (3 + 7) * 100
    cold = make_config("quick", e_pl=2, lower_envs=4, lower_warm_start=None, overrides={"max_steps": 100})
    assert itm_env_steps(cold)["lower"] == 800
    with pytest.raises(ValueError, match="ITMConfig"):
        itm_env_steps({"e_pu": 1})


def test_tiny_training_run_plays_through_the_evaluator(tmp_path) -> None:
    model = train_e2e("V10", env_steps=400, seed=0, out_dir=tmp_path, n_envs=4, max_steps=40)
    assert model.num_timesteps == 400
    for name in ("model.zip", "learning_curve.csv", "learning_curve.png", "config.json"):
        assert (tmp_path / name).exists(), name
    policy = EndToEndPolicy.load(tmp_path / "model.zip")
    res = evaluate(policy, preset("V10", max_steps=40), n_instances=3, name="e2e_drl")
    assert res.returns.shape == (3,) and np.all(np.isfinite(res.returns)) and np.all(res.outcome != 0)
    assert policy.decision_seconds > 0.0
    # the size-free actors play a larger swarm, seeing its 10 nearest evaders
    big = evaluate(EndToEndPolicy(model), preset("V25", max_steps=20), n_instances=2)
    assert big.returns.shape == (2,)
    with pytest.raises(ValueError, match="does not exist"):
        EndToEndPolicy.load(tmp_path / "missing.zip")


# 1 vs 1, no obstacles, a near-still evader 12 m west (as tests/test_maddpg_learning.py)
ONE_V_ONE = dict(n_pursuers=1, n_evaders=1, n_obstacles=0, max_steps=40, pursuer_start_x=0.0,
                 evader_start_x=-12.0, evader_vmax_range=(0.05, 0.05))


def test_training_moves_re_towards_chasing_the_evader() -> None:
    """Re. on 32 fixed instances before and after 2000 world steps, against nearest-chase (the
    optimum of eq. 9 here). Three seeds closed 66%, 69% and 67% of the gap in development; we
    require a quarter, so a policy that learned nothing or drifted fails."""
    cfg = preset("V10", **ONE_V_ONE)
    kw = dict(seed=0, n_envs=4, net_arch=[32, 32], **ONE_V_ONE)
    fit = dict(learning_starts=256, batch_size=128, buffer_size=20_000, gamma=0.9, gradient_steps=4, train_freq=1)
    untrained = train_e2e("V10", env_steps=4, model_kwargs={**fit, "learning_starts": 10**9}, **kw)
    before = evaluate(EndToEndPolicy(untrained), cfg, 32).returns.mean()
    chase = evaluate(scripted_policy("nearest_chase"), cfg, 32).returns.mean()
    assert chase > before + 50.0                                     # room to learn
    after = evaluate(EndToEndPolicy(train_e2e("V10", env_steps=2000, model_kwargs=fit, **kw)), cfg, 32).returns.mean()
    assert after > before + 0.25 * (chase - before), (before, after, chase)


def _actor_weights(model) -> list[np.ndarray]:
    return [p.detach().numpy().copy() for p in model.policy.parameters()]


def test_checkpoints_change_nothing_and_a_stopped_run_resumes(tmp_path) -> None:
    kw = dict(scenario="V10", env_steps=480, seed=1, n_envs=4, max_steps=40,
              model_kwargs={"learning_starts": 80, "batch_size": 32})
    plain = train_e2e(out_dir=tmp_path / "plain", **kw)
    saved = train_e2e(out_dir=tmp_path / "saved", checkpoint_every=120, **kw)
    for a, b in zip(_actor_weights(plain), _actor_weights(saved), strict=True):
        np.testing.assert_array_equal(a, b)                     # saving checkpoints does not move the run
    ck = latest_generation(tmp_path / "saved" / "checkpoint")
    assert json.loads((ck / "checkpoint.json").read_text())["num_timesteps"] == 480
    assert [p.name for p in ck.parent.iterdir()] == [ck.name]       # one whole folder per checkpoint, the last

    out = tmp_path / "stopped"
    stopped = train_e2e(out_dir=out, checkpoint_every=120, until_steps=240, **kw)
    assert stopped.num_timesteps == 240 and not (out / "model.zip").exists()    # not written as finished
    data = json.loads((latest_generation(out / "checkpoint") / "checkpoint.json").read_text())
    assert data["num_timesteps"] == 240 and data["seconds"] > 0
    with pytest.raises(ValueError, match="other settings: seed"):
        train_e2e(out_dir=out, resume=True, **{**kw, "seed": 2})
    torn = out / "checkpoint" / ".gen-000099.tmp"          # a checkpoint killed before its rename
    torn.mkdir()
    (torn / "model.zip").write_bytes(b"half a model")
    resumed = train_e2e(out_dir=out, resume=True, **kw)
    assert resumed.num_timesteps == 480 and (out / "model.zip").exists()
    assert not torn.exists()                                # resumed from the whole one, the torn one removed
    rows = (out / "learning_curve.csv").read_text().splitlines()[1:]
    assert data["rows"] and len(rows) > len(data["rows"])               # the stopped part's episodes kept
    assert [int(r.split(",")[1]) for r in rows[:len(data["rows"])]] == [r[0] for r in data["rows"]]
    assert json.loads((out / "config.json").read_text())["wall_seconds"] > data["seconds"]
    # a replay buffer that is not the checkpoint's is refused (it is arrays: nothing in it could run)
    (latest_generation(out / "checkpoint") / "buffer.npz").write_bytes(b"not the buffer")
    with pytest.raises(CorruptModelError, match="not the one this run wrote"):
        train_e2e(out_dir=out, resume=True, **kw)


def test_the_run_sized_buffer_trains_as_maddpgs_default() -> None:
    kw = dict(scenario="V10", env_steps=240, seed=3, n_envs=4, max_steps=40)
    fit = {"learning_starts": 40, "batch_size": 32, "train_freq": 1}
    sized = train_e2e(model_kwargs=fit, **kw)
    default = train_e2e(model_kwargs={**fit, "buffer_size": 1_000_000}, **kw)
    assert sized.replay_buffer.buffer_size < default.replay_buffer.buffer_size
    for a, b in zip(_actor_weights(sized), _actor_weights(default), strict=True):
        np.testing.assert_array_equal(a, b)


def test_nearest_as_target_is_eq7_with_the_nearest_evader_allocated() -> None:
    from agents.baselines.e2e_drl import NearestTargetTeacher, nearest_as_target
    from agents.lower.teachers import InterceptPursuit
    from swarm_gym.policies import nearest_evader

    cfg = preset("V15")
    engine = SwarmEngine(cfg, n_worlds=3, seed=5)
    for _ in range(30):                                            # into the game, some evaders out of play
        engine.step(np.zeros((3, cfg.n_pursuers, 2)))
    lower = lower_observation(engine, nearest_evader(engine))
    mapped = nearest_as_target(all_evaders_observation(engine, cfg.n_evaders))
    np.testing.assert_allclose(mapped, lower, atol=1e-6)
    teacher = InterceptPursuit.for_scenario(cfg)
    np.testing.assert_allclose(NearestTargetTeacher(teacher)(all_evaders_observation(engine, 4)), teacher(lower),
                               atol=1e-5)
    with pytest.raises(ValueError, match="needs >= 16 columns"):
        nearest_as_target(np.zeros((2, 3, 12)))


def test_the_warm_start_clones_the_teacher_within_the_budget(tmp_path) -> None:
    from agents.baselines.e2e_drl import NearestTargetTeacher
    from agents.lower.teachers import InterceptPursuit

    kw = dict(scenario="V10", env_steps=400, seed=0, n_envs=4, max_steps=40,
              model_kwargs={"learning_starts": 10**9, "train_freq": 1})
    warm = train_e2e(out_dir=tmp_path, warm_start="intercept", warm_start_steps=40, warm_start_updates=300, **kw)
    assert warm.num_timesteps == 400 - 40 * 4                        # the roll-outs are part of the budget
    assert json.loads((tmp_path / "config.json").read_text())["trained_steps"] == 400
    cold = train_e2e(**kw)
    env = SwarmPursuitVecEnv(4, "V10", seed=9, max_steps=40)
    obs = env.reset()
    teacher = NearestTargetTeacher(InterceptPursuit.for_scenario(preset("V10")))
    act = np.asarray(teacher(obs))
    err = {name: float(np.mean((m.predict(obs, deterministic=True)[0] - act) ** 2)) for name, m in
           (("warm", warm), ("cold", cold))}
    assert err["warm"] < 0.5 * err["cold"], err
    with pytest.raises(ValueError, match="leave nothing"):
        train_e2e(warm_start="intercept", warm_start_steps=100, **kw)


def test_the_teacher_plays_as_a_policy_on_the_end_to_end_observation() -> None:
    from agents.baselines.e2e_drl import NearestTargetTeacher, NearestTeacherPolicy
    from agents.lower.teachers import InterceptPursuit
    from swarm_gym.policies import clipped_action_velocity

    cfg = preset("V10")
    engine = SwarmEngine(cfg, n_worlds=2, seed=3)
    for _ in range(20):
        engine.step(np.zeros((2, cfg.n_pursuers, 2)))
    policy = NearestTeacherPolicy("intercept", "V10")
    policy.reset(engine)
    vel, allocation = policy.step(engine)
    act = NearestTargetTeacher(InterceptPursuit.for_scenario(cfg))(all_evaders_observation(engine, cfg.n_evaders))
    expected = clipped_action_velocity(np.clip(act, -1, 1), engine.p_vmax) * engine.p_active[..., None]
    np.testing.assert_allclose(vel, expected, atol=1e-6)
    assert allocation.shape == (2, cfg.n_pursuers) and policy.decision_seconds > 0
    res = evaluate(NearestTeacherPolicy("intercept", "V10"), "V10", n_instances=2)
    assert res.outcome.shape == (2,) and np.all(np.isfinite(res.returns))


def test_the_update_cadence_is_the_reference_implementations() -> None:
    """One MADDPG update per E2E_UPDATE_EVERY world steps (Lowe et al.'s 100), whatever the worlds
    per vector step; model_kwargs still sets its own."""
    from agents.baselines.e2e_drl import E2E_UPDATE_EVERY

    kw = dict(scenario="V10", env_steps=16, seed=0, max_steps=40, model_kwargs={"learning_starts": 10**9})
    assert E2E_UPDATE_EVERY == 100
    assert train_e2e(n_envs=8, **kw).train_freq.frequency == 12
    assert train_e2e(n_envs=4, **kw).train_freq.frequency == 25
    own = train_e2e(n_envs=4, **{**kw, "model_kwargs": {"learning_starts": 10**9, "train_freq": 1}})
    assert own.train_freq.frequency == 1

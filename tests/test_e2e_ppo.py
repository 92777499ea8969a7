"""The end-to-end PPO baseline (agents/baselines/e2e_ppo.py): the agent-as-env VecEnv's shapes, dones
and auto-reset, its reward on captures and outcomes made on the engine, the size-free features,
the budget stop and the checkpoint/resume of a tiny run, and the safe load it is played through."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest
import torch as th
from gymnasium import spaces

from agents.baselines.e2e_ppo import (
    CHECKPOINT,
    EndToEndPPOPolicy,
    itm_wall_budget,
    load_e2e_ppo,
    train_e2e_ppo,
)
from agents.baselines.ppo_policies import EvaderSetExtractor
from agents.common.errors import UnsafeModelError
from agents.common.interrupt import Interrupted, request_stop, stop_on_signal
from agents.evaluation.evaluate import evaluate
from agents.itm.generations import latest_generation
from swarm_gym.envs.pursuers import PursuerVecEnv, evader_distance
from swarm_gym.observe import POS_SCALE
from swarm_gym.policies import nearest_evader
from swarm_gym.rewards import PursuitRewards
from swarm_gym.scenario import preset

th.set_num_threads(1)
#: a tiny run: one world of 40 steps, rollouts of 16 world steps (160 pursuer steps)
TINY = dict(n_worlds=1, overrides={"max_steps": 40}, width=8, n_steps=16, batch_size=80, n_epochs=1)
STILL = -1.0                    # eq. 8's a0 = -1: speed 0


def still(env: PursuerVecEnv) -> np.ndarray:
    return np.tile(np.array([STILL, 0.0], dtype=np.float32), (env.num_envs, 1))


# ---- the VecEnv ---------------------------------------------------------------------------------
def test_every_pursuer_of_every_world_is_one_env() -> None:
    env = PursuerVecEnv(3, "V10", seed=0, max_steps=40)
    assert env.num_envs == 3 * 10
    assert env.observation_space == spaces.Box(-10.0, 10.0, (12 + 4 * 10,), np.float32)
    assert env.action_space.shape == (2,)
    obs = env.reset()
    assert obs.shape == (30, 52) and obs.dtype == np.float32
    np.testing.assert_array_equal(obs.reshape(3, 10, 52), env.core.observe())      # pursuer i of world b: b I + i
    obs, rewards, dones, infos = env.step(still(env))
    assert rewards.shape == (30,) and rewards.dtype == np.float32
    assert dones.shape == (30,) and dones.dtype == bool and len(infos) == 30
    assert env.seed(7)[:11] == [7] * 10 + [8]                   # each env reports its world's seed
    with pytest.raises(ValueError, match="actions must have shape"):
        env.step(np.zeros((3, 10, 2), dtype=np.float32))


def test_a_world_that_ends_marks_all_its_pursuers_done_and_starts_a_new_game() -> None:
    env = PursuerVecEnv(2, "V10", seed=1, max_steps=40)
    env.reset()
    env.engine.t[1] = 30                  # world 1 reaches T_l ten steps before world 0
    for _ in range(10):
        obs, _, dones, infos = env.step(still(env))
    assert dones.tolist() == [False] * 10 + [True] * 10
    for k in range(10, 20):
        assert infos[k]["TimeLimit.truncated"] is False                     # rule 5 decides at T_l
        assert infos[k]["episode_outcome"] in (1, -1)
        assert infos[k]["terminal_observation"].shape == (52,)
    assert "world_episode" in infos[10] and "world_episode" not in infos[11]
    assert infos[10]["world_episode"]["length"] == 40
    assert env.engine.t.tolist() == [10, 0] and env.engine.p_active[1].all()          # auto-reset of world 1 only
    np.testing.assert_array_equal(obs[10:], env.core.observe()[1])
    assert not np.array_equal(infos[10]["terminal_observation"], obs[10])


def capture_next_to(env: PursuerVecEnv, pairs: list[tuple[int, int]], world: int = 0) -> None:
    """Put evader j 0.1 m from pursuer i in ``world`` for each (i, j): captured in the next step."""
    for i, j in pairs:
        env.engine.e_pos[world, j] = env.engine.p_pos[world, i] + [0.1, 0.0]


def test_a_capture_pays_every_pursuer_in_play_and_freezes_its_captor() -> None:
    env = PursuerVecEnv(2, "V10", rewards=PursuitRewards(capture=2.0, arrival=0.0, outcome=0.0, shaping=0.0), seed=2)
    env.reset()
    capture_next_to(env, [(0, 0)])
    obs, rewards, dones, _ = env.step(still(env))
    assert env.engine.e_captured[0].tolist() == [True] + [False] * 9
    assert rewards[:10].tolist() == [2.0] * 10 and rewards[10:].tolist() == [0.0] * 10   # the captor too
    assert not dones.any()
    assert np.all(obs[0] == 0.0) and np.any(obs[1] != 0.0)           # the frozen captor sees zeros
    capture_next_to(env, [(1, 1)])
    obs, rewards, _, _ = env.step(still(env))
    assert rewards[0] == 0.0 and rewards[1:10].tolist() == [2.0] * 9        # out of play: no reward


def test_the_step_that_decides_the_game_pays_the_outcome() -> None:
    weights = PursuitRewards(capture=1.0, arrival=0.5, outcome=10.0, shaping=0.0)
    env = PursuerVecEnv(2, "V10", rewards=weights, seed=3)
    env.reset()
    capture_next_to(env, [(i, i) for i in range(6)], world=0)          # six of ten captured: pursuers win
    env.engine.e_pos[1, :6] = env.engine.target                       # six of ten arrive: evaders win
    _, rewards, dones, infos = env.step(still(env))
    assert dones.all()
    np.testing.assert_allclose(rewards[:10], 6 * 1.0 + 10.0)
    np.testing.assert_allclose(rewards[10:], -6 * 0.5 - 10.0)
    assert infos[0]["is_success"] and not infos[10]["is_success"]
    assert infos[0]["world_episode"]["outcome"] == 1 and infos[10]["world_episode"]["captures"] == 0


def test_the_progress_term_pays_closing_in_on_the_nearest_evader() -> None:
    weights = PursuitRewards(capture=0.0, arrival=0.0, outcome=0.0, shaping=0.5)
    env = PursuerVecEnv(1, "V10", rewards=weights, seed=4)
    env.reset()
    near = nearest_evader(env.engine)
    d0 = evader_distance(env.engine, near)
    _, rewards, _, _ = env.step(np.tile(np.array([1.0, 0.0], dtype=np.float32), (10, 1)))     # full speed east
    d1 = evader_distance(env.engine, near)                                               # the same evaders
    np.testing.assert_allclose(rewards, (0.5 * (d0 - d1) / POS_SCALE)[0], rtol=1e-5)
    assert np.all(d1 < d0) and np.all(rewards > 0)                   # moving at the evaders pays
    twin = PursuerVecEnv(1, "V10", rewards=weights, seed=4)
    twin.reset()
    _, west, _, _ = twin.step(np.tile(np.array([1.0, 1.0], dtype=np.float32), (10, 1)))        # away pays less
    assert np.all(west < rewards)
    with pytest.raises(ValueError, match="capture"):
        PursuitRewards(capture=-1.0)


# ---- the size-free features ---------------------------------------------------------------------
def rows(scenario: str, seed: int) -> th.Tensor:
    """The first observation rows of one world of ``scenario`` (slots = its J)."""
    return th.as_tensor(PursuerVecEnv(1, scenario, seed=seed).reset())


def test_the_features_read_the_present_slots_as_a_set() -> None:
    th.manual_seed(0)
    obs = rows("V10", 0)
    ext = EvaderSetExtractor(spaces.Box(-10, 10, (52,), np.float32), width=16)
    out = ext(obs)
    assert out.shape == (10, 48)
    slots = obs[:, 12:].reshape(10, 10, 4)
    shuffled = th.cat([obs[:, :12], slots[:, th.randperm(10)].reshape(10, 40)], dim=1)
    th.testing.assert_close(ext(shuffled), out)
    padded = th.cat([obs, th.zeros(10, 4 * 7)], dim=1)                       # absent slots change nothing
    th.testing.assert_close(ext(padded), out)
    emptied = obs.clone()
    emptied[:, 12:] = 0.0                                                  # no evader at all: finite features
    assert th.isfinite(ext(emptied)).all()
    with pytest.raises(ValueError, match="12 \\+ 4 n_slots"):
        ext(obs[:, :50])


def test_the_same_model_plays_v10_and_v20(tmp_path) -> None:
    result = train_e2e_ppo("V10", 0, tmp_path / "run", env_steps=16, **TINY)
    policy = EndToEndPPOPolicy.load(result["model"])
    ext = policy.policy.features_extractor
    assert ext(rows("V10", 1)).shape == (10, 24) and ext(rows("V20", 1)).shape == (20, 24)
    for name in ("V10", "V20"):
        res = evaluate(policy, preset(name, max_steps=20), n_instances=2, seed=30_000)
        assert res.n == 2 and np.all(np.isin(res.outcome, [1, -1]))
        assert policy.n_slots == preset(name).n_evaders
    # deterministic: the same instances, the same games
    again = evaluate(EndToEndPPOPolicy.load(result["model"]), preset("V20", max_steps=20), n_instances=2, seed=30_000)
    np.testing.assert_array_equal(again.returns, res.returns)


# ---- training: budgets, checkpoints, resume --------------------------------------------------------
def test_an_env_step_budget_stops_at_whole_rollouts_and_a_resume_continues_it(tmp_path) -> None:
    out = tmp_path / "run"
    first = train_e2e_ppo("V10", 0, out, env_steps=40, checkpoint_every=16, **TINY)
    assert first["trained_steps"] == 48 and first["agent_steps"] == 480 and first["finished"]
    config = json.loads((out / "config.json").read_text())
    assert config["trained_steps"] == 48 and config["wall_seconds"] == first["wall_seconds"] > 0
    curve = (out / "training_curve.csv").read_text().splitlines()
    assert curve[0].startswith("world_steps,agent_steps,wall_seconds,episodes,win_rate")
    assert [int(line.split(",")[0]) for line in curve[1:]] == [16, 32, 48]
    assert (out / "training_curve.png").stat().st_size > 0 and any((out / "tb").rglob("events.out.tfevents*"))
    assert len(list((out / CHECKPOINT).iterdir())) == 1                        # older checkpoints pruned

    same = train_e2e_ppo("V10", 0, out, env_steps=40, **TINY)                 # spent: nothing more to train
    assert same["trained_steps"] == 48 and same["wall_seconds"] == first["wall_seconds"]
    more = train_e2e_ppo("V10", 0, out, env_steps=80, **TINY)
    assert more["trained_steps"] == 80 and more["wall_seconds"] > first["wall_seconds"]
    resumed = (out / "training_curve.csv").read_text().splitlines()
    assert resumed[:4] == curve and len(resumed) == 1 + 5                      # the curve keeps its rows
    assert more["episodes"] == sum(int(line.split(",")[3]) for line in resumed[1:]) >= 1     # a 40-step game ended

    with pytest.raises(ValueError, match="other settings: width"):
        train_e2e_ppo("V10", 0, out, env_steps=96, **{**TINY, "width": 16})
    with pytest.raises(ValueError, match="holds a checkpoint"):
        train_e2e_ppo("V10", 0, out, env_steps=96, resume=False, **TINY)
    with pytest.raises(ValueError, match="wall_seconds or env_steps"):
        train_e2e_ppo("V10", 0, tmp_path / "other", **TINY)
    with pytest.raises(ValueError, match="ppo_kwargs: policy_kwargs"):
        train_e2e_ppo("V10", 0, tmp_path / "other", env_steps=16, policy_kwargs={}, **TINY)


def test_a_wall_clock_budget_stops_the_run(tmp_path) -> None:
    result = train_e2e_ppo("V10", 0, tmp_path / "run", wall_seconds=3.0, env_steps=10**9, **TINY)
    assert result["wall_seconds"] >= 3.0 and 0 < result["trained_steps"] < 10**9


def test_a_stop_request_writes_a_checkpoint_that_a_resume_continues(tmp_path) -> None:
    out = tmp_path / "run"
    with stop_on_signal():
        request_stop()
        with pytest.raises(Interrupted):
            train_e2e_ppo("V10", 0, out, env_steps=32, **TINY)
    assert latest_generation(out / CHECKPOINT) is not None and not (out / "model.zip").exists()
    assert train_e2e_ppo("V10", 0, out, env_steps=32, **TINY)["trained_steps"] == 32


def test_itm_wall_budget_sums_the_phases_core_seconds(tmp_path) -> None:
    state = {"phase": "done", "cross_episodes": 3,
             "wall_seconds": {"lower": 100.0, "upper": 40.0, "pretrain": 100.5, "cross": 60.0}}
    (tmp_path / "state.json").write_text(json.dumps(state))
    assert itm_wall_budget(tmp_path) == 200.0
    (tmp_path / "state.json").write_text(json.dumps({**state, "phase": "cross"}))
    with pytest.raises(ValueError, match="phase must be 'done'"):
        itm_wall_budget(tmp_path)
    (tmp_path / "state.json").write_text(json.dumps({**state, "wall_seconds": {"lower": 1.0}}))
    with pytest.raises(ValueError, match="wall_seconds.upper"):
        itm_wall_budget(tmp_path)


def test_a_model_naming_another_features_class_is_refused(tmp_path) -> None:
    path = train_e2e_ppo("V10", 0, tmp_path / "run", env_steps=16, **TINY)["model"]
    assert isinstance(load_e2e_ppo(path).policy.features_extractor, EvaderSetExtractor)
    with zipfile.ZipFile(path) as src:
        entries = {name: src.read(name) for name in src.namelist()}
    data = json.loads(entries["data"])
    data["policy_kwargs"]["features_extractor_class"] = "<class 'os.system'>"
    entries["data"] = json.dumps(data).encode()
    bad = tmp_path / "bad.zip"
    with zipfile.ZipFile(bad, "w") as dst:
        for name, blob in entries.items():
            dst.writestr(name, blob)
    with pytest.raises(UnsafeModelError, match="features_extractor_class"):
        EndToEndPPOPolicy.load(bad)


def test_the_benchmark_takes_each_seeds_budget_from_its_itm_run(tmp_path) -> None:
    from types import SimpleNamespace

    from bench.e2e_ppo import budget, tag

    for seed, seconds in ((0, 10.0), (1, 20.0)):
        run = tmp_path / f"full_s{seed}"
        run.mkdir()
        (run / "state.json").write_text(json.dumps({"phase": "done", "wall_seconds": {
            "lower": seconds, "upper": 1.0, "pretrain": seconds, "cross": 2.0}}))
    args = SimpleNamespace(from_itm=str(tmp_path / "full_s{seed}"), wall_minutes=None, env_steps=None, params=None)
    assert budget(args, 0)[0] == {"wall_seconds": 13.0} and budget(args, 1)[0] == {"wall_seconds": 23.0}
    assert tag(args) == "itm"
    minutes = SimpleNamespace(from_itm=None, wall_minutes=3.0, env_steps=None, params="runs/tune/x/best.json")
    assert budget(minutes, 0)[0] == {"wall_seconds": 180.0} and tag(minutes) == "w3m_best"

"""The sequential threshold rule (swarm_gym/threat.py), the threshold_intercept reference built on it,
the extended candidate rows that carry it (swarm_gym/observe_ext.py), and its imitation by the upper
Q-network (agents/itm/imitation.py)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium.utils.env_checker import check_env

import swarm_gym  # noqa: F401
from agents.baselines import BASELINES, REFERENCES, ThresholdIntercept
from agents.deploy.model_files import load_layer
from agents.evaluation.scripted import SCRIPTED, scripted_policy
from agents.hrl.episode import run_episode
from agents.hrl.policy import HierarchicalPolicy
from agents.itm.imitation import RowRule, imitate_upper, rule_actions
from agents.lower.teachers import InterceptPursuit
from swarm_gym.engine import SwarmEngine
from swarm_gym.observe import ALLOC_FEATURES
from swarm_gym.observe_ext import EXTENDED_FEATURE_DIM, EXTENDED_FEATURES, extended_features
from swarm_gym.scenario import preset
from swarm_gym.threat import adjacency, crowding, response, sequential_threshold, stimulus

CFG = preset("V10")


def engine(n: int = 6, seed: int = 30000) -> SwarmEngine:
    eng = SwarmEngine(CFG, n_worlds=n)
    eng.seed([seed + k for k in range(n)])
    eng.reset()
    return eng


def two_pursuers(gap: float) -> SwarmEngine:
    """World 0 with pursuers 0 and 1 ``gap`` m apart beside evader 0; the rest far away."""
    eng = engine(1)
    eng.p_pos[0] = np.stack([np.full(CFG.n_pursuers, -15.0), np.linspace(-9.0, 9.0, CFG.n_pursuers)], axis=-1)
    eng.e_pos[0] = np.stack([np.full(CFG.n_evaders, 15.0), np.linspace(-9.0, 9.0, CFG.n_evaders)], axis=-1)
    eng.e_pos[0, 0] = (0.0, 0.0)
    eng.p_pos[0, 0] = (-1.0, 0.0)
    eng.p_pos[0, 1] = (-1.0 - gap, 0.0)
    return eng


def test_unlinked_pursuers_take_their_strongest_stimulus() -> None:
    eng = engine()
    prev = np.full((eng.n_worlds, eng.n_pursuers), -1)
    alone = sequential_threshold(eng, prev, comm_range=1e-6)
    assert np.array_equal(alone, np.argmax(stimulus(eng), axis=2))


def test_a_linked_neighbour_already_on_the_evader_raises_the_threshold() -> None:
    """Pursuer 1 is weaker on evader 0 than pursuer 0, who chose it first: crowded when linked
    (within the link range), not when far apart."""
    near, far = two_pursuers(1.0), two_pursuers(12.0)
    for eng, linked in ((near, True), (far, False)):
        s, link = stimulus(eng), adjacency(eng)
        tasks = np.full((1, eng.n_pursuers), -1)
        tasks[0, 0] = 0
        crowd = crowding(s[:, 1], s, link[:, 1], tasks)
        assert (crowd[0, 0] > 0.0) == linked
        assert crowd[0, 1:].sum() == 0.0
        r = response(s[:, 1], crowd)
        assert (r[0, 0] < response(s[:, 1], np.zeros_like(crowd))[0, 0]) == linked


def test_task_fidelity_keeps_a_previous_task_within_twenty_percent() -> None:
    eng = engine(1)
    s = stimulus(eng)[0]
    prev = np.full((1, eng.n_pursuers), -1)
    free = sequential_threshold(eng, prev, fidelity=0.0)[0]
    # each pursuer's previous task: its second choice, which fidelity 1e3 always keeps
    second = np.argsort(s, axis=1)[:, -2]
    kept = sequential_threshold(eng, second[None], fidelity=1e3)[0]
    assert np.array_equal(kept, second)
    assert not np.array_equal(free, second)


def test_threshold_intercept_is_a_reference_beside_the_baselines() -> None:
    assert "threshold-intercept" in REFERENCES and "threshold-intercept" not in BASELINES
    assert "threshold_intercept" in SCRIPTED
    policy = scripted_policy("threshold_intercept")
    assert policy.interaction_step == ThresholdIntercept().horizon == 13


def test_threshold_intercept_reallocates_a_lost_target_at_once() -> None:
    eng = engine(8)
    policy = ThresholdIntercept()
    captured = False
    while np.any(eng.outcome == 0):
        vel = policy(eng)
        alloc = policy.allocation
        live = np.take_along_axis(eng.e_active, np.maximum(alloc, 0), axis=1)
        playing = (eng.outcome == 0)[:, None]
        assert not np.any((alloc >= 0) & eng.p_active & ~live & playing)   # nobody chases a lost target
        assert np.all(np.linalg.norm(vel, axis=-1) <= eng.p_vmax[None] + 1e-9)
        eng.step(vel)
        captured |= bool(eng.e_captured.any())
    assert captured


def test_extended_rows_carry_the_rule_exactly() -> None:
    """The rule read off the extended rows, played through HierarchicalPolicy, allocates as
    ThresholdIntercept does while their schedules agree (the first round of every world)."""
    eng = engine(10)
    hp = HierarchicalPolicy(RowRule(), InterceptPursuit.for_scenario(CFG), interaction_step=13,
                            refresh_on_loss=True, features="extended", lean=False)
    hp.reset(eng)
    _, alloc = hp.step(eng)
    ti = ThresholdIntercept()
    ti(eng)
    assert np.array_equal(alloc, ti.allocation)


def test_extended_rows_are_size_free_and_masked() -> None:
    for name in ("V10", "V20"):
        eng = SwarmEngine(preset(name), n_worlds=2, seed=1)
        eng.reset()
        eng.e_active[0, 1] = False
        n_i, n_j = eng.n_pursuers, eng.n_evaders
        prev = np.zeros((2, n_i), dtype=np.int64)
        feats, mask = extended_features(eng, np.array([3, 0]), np.zeros((2, n_i, n_j), dtype=bool), prev, prev)
        assert feats.shape == (2, n_j, EXTENDED_FEATURE_DIM) and feats.dtype == np.float32
        assert np.all(feats[0, 1] == 0.0) and mask[0, 1] == 0
        assert np.all(np.isfinite(feats)) and np.all(np.abs(feats) <= 10.0)
        prev_col = EXTENDED_FEATURES.index("prev_ij")
        assert feats[1, 0, prev_col] == 1.0 and np.all(feats[1, 1:, prev_col] == 0.0)


def test_swarm_alloc_with_extended_rows() -> None:
    env = gym.make("SwarmAlloc-v0", scenario="V10", features="extended", random_start=40)
    check_env(env.unwrapped, skip_render_check=True)
    obs, _ = env.reset(seed=3)
    assert obs["candidates"].shape == (CFG.n_evaders, EXTENDED_FEATURE_DIM)
    with pytest.raises(ValueError, match="features"):
        gym.make("SwarmAlloc-v0", features="bogus")


def test_rule_actions_checks_its_rows() -> None:
    with pytest.raises(ValueError, match="extended rows"):
        rule_actions(np.zeros((2, 3, 19)), np.ones((2, 3)))


def test_imitation_learns_the_rule_and_saves_a_loadable_model(tmp_path) -> None:
    th.set_num_threads(1)
    model, stats = imitate_upper("V10", seed=0, iterations=1, games=4, updates=300, out_dir=tmp_path)
    assert [r["iteration"] for r in stats] == [0, 1]
    assert stats[1]["agreement"] > 0.7                  # the learner's own play agrees with the rule
    loaded = load_layer(tmp_path / "model.zip", "upper")
    eng = engine(3)
    a = HierarchicalPolicy(loaded, InterceptPursuit.for_scenario(CFG), 13, refresh_on_loss=True, features="extended")
    st = run_episode(a, eng)
    assert st is not None and np.all(eng.outcome != 0)
    assert (tmp_path / "imitation.csv").read_text().startswith("iteration,beta")


def test_imitation_on_the_papers_rows_learns_from_the_same_rule(tmp_path) -> None:
    th.set_num_threads(1)
    ext, ext_stats = imitate_upper("V10", seed=0, iterations=0, games=3, updates=5)
    paper, stats = imitate_upper("V10", seed=0, iterations=1, games=3, updates=50, out_dir=tmp_path,
                                 features="paper")
    assert stats[0]["win_rate"] == ext_stats[0]["win_rate"]          # iteration 0: the rule plays, on extended rows
    assert paper.observation_space["candidates"].shape[-1] == len(ALLOC_FEATURES)
    loaded = load_layer(tmp_path / "model.zip", "upper")
    a = HierarchicalPolicy(loaded, InterceptPursuit.for_scenario(CFG), 13, refresh_on_loss=True)
    assert a.features == "paper"
    eng = engine(2)
    run_episode(a, eng)
    assert np.all(eng.outcome != 0)

"""HierarchicalPolicy: both layers on a batched engine (allocate, plan H steps, re-allocate)."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium import spaces

from agents.evaluation.evaluate import evaluate
from agents.evaluation.scripted import greedy_pursuit_policy
from agents.hrl.episode import run_episode
from agents.hrl.policy import HierarchicalPolicy
from swarm_gym.engine import SwarmEngine
from swarm_gym.envs import SwarmHRLEnv
from swarm_gym.envs.alloc import alloc_spaces
from swarm_gym.observe import ALLOC_FEATURES
from swarm_gym.policies import StraightLinePursuit, greedy_allocation
from swarm_gym.scenario import preset

GAIN = ALLOC_FEATURES.index("gain_ij")


class GainUpper:
    """An upper layer with SB3's predict: the candidate with the largest eq.-44 gain column (greedy)."""

    def __init__(self) -> None:
        self.calls: list[int] = []

    def predict(self, obs, state=None, episode_start=None, deterministic=True):  # noqa: ANN001, ANN201
        cand = np.asarray(obs["candidates"])
        mask = np.asarray(obs["action_mask"]).astype(bool)
        self.calls.append(cand.shape[0] if cand.ndim == 3 else 1)
        return np.argmax(np.where(mask, cand[..., GAIN], -np.inf), axis=-1), None


class FirstEvader:
    """An upper layer that ignores the mask and always picks evader 0."""

    def predict(self, obs, state=None, episode_start=None, deterministic=True):  # noqa: ANN001, ANN201
        return np.zeros(np.asarray(obs["candidates"]).shape[0], dtype=np.int64), None


def _engine(name: str, seeds: list[int]) -> SwarmEngine:
    eng = SwarmEngine(preset(name), n_worlds=len(seeds))
    eng.seed(seeds)
    eng.reset()
    return eng


def test_greedy_hierarchy_reproduces_scripted_greedy_pursuit():
    """greedy_allocation above StraightLinePursuit, H = 16 == GreedyPursuit(16) (same rounds).

    On the paper-constant V10: the two differ by float32 rounding of the actions, and the calibrated
    V10's smaller capture discs put one of these 24 instances on a capture that the rounding flips
    (greedy pursuit also wins only 3% there, too few for the check below)."""
    hrl = evaluate(HierarchicalPolicy(greedy_allocation, StraightLinePursuit(), 16), "V10-paper", 24)
    ref = evaluate(greedy_pursuit_policy(16, refresh_on_loss=False), "V10-paper", 24)
    np.testing.assert_array_equal(hrl.outcome, ref.outcome)
    np.testing.assert_array_equal(hrl.captures, ref.captures)
    np.testing.assert_array_equal(hrl.arrivals, ref.arrivals)
    np.testing.assert_array_equal(hrl.steps, ref.steps)
    # the lower layer's float32 actions (eq. 8) differ from the direct velocities by rounding only
    np.testing.assert_allclose(hrl.returns, ref.returns, rtol=1e-5)
    assert 0 < hrl.wins < 24      # not a degenerate instance set


def test_model_upper_is_sequential_batched_and_matches_greedy():
    eng = _engine("V10", [3, 4, 5, 6, 7])
    up = GainUpper()
    pol = HierarchicalPolicy(up, StraightLinePursuit(), 16)
    alloc = pol.allocate(eng)
    np.testing.assert_array_equal(alloc, greedy_allocation(eng))
    assert up.calls == [5] * eng.n_pursuers        # one call per pursuer index, all worlds at once
    # a subset of worlds, with frozen pursuers and a captured evader
    eng.p_active[1, [0, 4]] = False
    eng.e_active[1, 2] = False
    up.calls.clear()
    sub = pol.allocate(eng, worlds=np.array([1, 3]))
    assert sub.shape == (2, eng.n_pursuers)
    assert np.all(sub[0, [0, 4]] == -1) and not np.any(sub[0] == 2)
    np.testing.assert_array_equal(sub, greedy_allocation(eng)[[1, 3]])
    assert max(up.calls) == 2


def test_masked_upper_action_raises():
    eng = _engine("V10", [1, 2])
    eng.e_active[:, 0] = False
    with pytest.raises(ValueError, match="masked evader"):
        HierarchicalPolicy(FirstEvader(), StraightLinePursuit()).allocate(eng)

    class OutOfRange:
        def predict(self, obs, deterministic=True):  # noqa: ANN001, ANN201
            return np.full(np.asarray(obs["candidates"]).shape[0], 99), None

    with pytest.raises(ValueError, match="out of range"):
        HierarchicalPolicy(OutOfRange(), StraightLinePursuit()).allocate(_engine("V10", [1]))


def test_bad_lower_and_arguments_raise():
    eng = _engine("V10", [1, 2])
    pol = HierarchicalPolicy(greedy_allocation, lambda obs: np.zeros((3, 2)))
    with pytest.raises(ValueError, match="lower policy must return actions of shape"):
        pol.step(eng)
    pol = HierarchicalPolicy(greedy_allocation, lambda obs: np.full(obs.shape[:-1] + (2,), np.nan))
    with pytest.raises(ValueError, match="NaN"):
        pol.step(eng)
    with pytest.raises(ValueError, match="interaction_step"):
        HierarchicalPolicy(greedy_allocation, StraightLinePursuit(), interaction_step=0)
    with pytest.raises(ValueError, match="upper"):
        HierarchicalPolicy(object(), StraightLinePursuit())
    with pytest.raises(ValueError, match="not both"):
        HierarchicalPolicy(greedy_allocation, StraightLinePursuit(), lambda o, a: 4, h_fn=lambda o, a: 4)


def test_h_fn_sets_the_interaction_step_per_world():
    """H from a callable (the ensemble's eq. 21): world 0 re-allocates every 3 steps, world 1 every 5."""
    worlds: list[np.ndarray] = []          # the worlds of each allocation, recorded by the spy below

    def h_fn(obs, action):  # noqa: ANN001, ANN202
        cand, mask = obs["candidates"], obs["action_mask"]
        assert cand.ndim == 3 and cand.shape[1:] == (10, len(ALLOC_FEATURES)) and mask.shape == cand.shape[:2]
        assert np.all(mask[np.arange(len(action)), action] == 1)      # the round's last action is valid
        return np.where(worlds[-1] == 0, 3, 5)

    eng = _engine("V10", [11, 12])
    up = GainUpper()
    pol = HierarchicalPolicy(up, StraightLinePursuit(), interaction_step=h_fn)
    orig = pol._allocate

    def spy(engine, w):  # noqa: ANN001, ANN202
        worlds.append(np.arange(engine.n_worlds) if w is None else np.asarray(w))
        return orig(engine, w)

    pol._allocate = spy  # type: ignore[method-assign]
    pol.reset(eng)
    times = {0: [], 1: []}
    for _ in range(15):
        before = len(worlds)
        t = eng.t.copy()
        vel, _ = pol.step(eng)
        if len(worlds) > before:
            for w in worlds[-1]:
                times[int(w)].append(int(t[w]))
        eng.step(vel)
    assert times[0] == [0, 3, 6, 9, 12] and times[1] == [0, 5, 10]
    with pytest.raises(ValueError, match="H >= 1"):
        HierarchicalPolicy(greedy_allocation, StraightLinePursuit(), lambda o, a: np.zeros(len(a))).step(eng)


def test_h_fn_with_a_callable_allocator_gets_the_last_decision():
    eng = _engine("V10", [21, 22, 23])
    got = {}

    def h_fn(obs, action):  # noqa: ANN001, ANN202
        got["obs"], got["action"] = obs, action
        return np.full(len(action), 7)

    pol = HierarchicalPolicy(greedy_allocation, StraightLinePursuit(), h_fn=h_fn)
    pol.step(eng)
    alloc = greedy_allocation(eng)
    np.testing.assert_array_equal(got["action"], alloc[:, -1])   # pursuer I-1 decides last
    assert got["obs"]["candidates"][:, 0, ALLOC_FEATURES.index("progress")] == pytest.approx(0.9)
    np.testing.assert_array_equal(pol.horizon, [7, 7, 7])


def test_any_scenario_size_and_decision_time():
    pol = HierarchicalPolicy(GainUpper(), StraightLinePursuit(), 16)
    for name in ("V10", "V20"):
        eng = _engine(name, [0, 1])
        st = run_episode(pol, eng, reset=False)
        assert st.returns.shape == (2,) and np.all(st.outcome != 0)
        assert st.decision_seconds > 0.0
    assert pol.decision_seconds > 0.0
    assert pol.reset_timer() > 0.0 and pol.decision_seconds == 0.0


def test_torch_models_on_another_size_match_the_options_env():
    """Real (untrained) size-free networks: a Q-policy and shared MADDPG actors built for V10 act on
    V15; the batched policy equals SwarmHRL-v0 stepped world by world with the same networks.

    On the paper-constant V15: the batched forward and the env's differ in the last bits, and the
    calibrated V15's smaller capture discs put one of the three instances on a capture that flips."""
    import torch as th

    from agents.lower.policies import MADDPGPolicy
    from agents.upper import policies as qpol_mod

    th.manual_seed(0)
    obs_space, act_space = alloc_spaces(preset("V10"))
    upper = qpol_mod.SwarmQPolicy(obs_space, act_space, lambda _: 1e-3, net_arch=[16])
    lower = MADDPGPolicy(spaces.Box(-10, 10, (10, 16), np.float32), spaces.Box(-1, 1, (10, 2), np.float32),
                         lambda _: 1e-3, net_arch=[16], share_actor="level")
    res = evaluate(HierarchicalPolicy(upper, lower, 16), "V15-paper", 3, seed=5)
    for k, s in enumerate(res.seeds):
        acc: list[float] = []
        env = SwarmHRLEnv("V15-paper", lower_policy=lower, interaction_step=16,
                          lower_step_callback=lambda d, p=acc: p.append(float(d["agent_rewards"].sum())))
        obs, info = env.reset(seed=s)
        done = False
        while not done:
            a, _ = upper.predict(obs, deterministic=True)
            obs, _, term, trunc, info = env.step(int(a))
            done = term or trunc
        assert info["outcome"] == res.outcome[k] and info["captures"] == res.captures[k]
        assert info["t"] == res.steps[k]
        assert sum(acc) == pytest.approx(res.returns[k], rel=1e-6)

"""Scripted policies and the lower-layer action encoding, on hand-built engine states."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from swarm_gym.engine import SwarmEngine
from swarm_gym.observe import lower_observation
from swarm_gym.policies import (
    GreedyPursuit,
    LeadPursuit,
    StraightLinePursuit,
    action_to_velocity,
    greedy_allocation,
    lead_point,
    lead_pursuit,
    nearest_chase,
    nearest_evader,
    pure_pursuit,
    stand_still,
    velocity_to_action,
)
from swarm_gym.rewards import capture_probability, effectiveness, local_allocation_reward
from swarm_gym.scenario import ScenarioConfig, preset


def small_engine(n_worlds: int = 2, n_p: int = 3, n_e: int = 3, n_o: int = 0, seed: int = 0) -> SwarmEngine:
    cfg = ScenarioConfig(n_pursuers=n_p, n_evaders=n_e, n_obstacles=n_o)
    eng = SwarmEngine(cfg, n_worlds=n_worlds, seed=seed)
    eng.reset()
    return eng


# --------------------------------------------------------------------------------------------
def test_action_encoding_by_hand():
    vmax = np.array([0.5, 0.8])
    a = np.array([[1.0, 0.0], [1.0, 0.5]])
    np.testing.assert_allclose(action_to_velocity(a, vmax), [[0.5, 0.0], [0.0, 0.8]], atol=1e-12)
    a = np.array([[-1.0, 0.3], [0.0, 1.0]])                        # zero speed; half speed heading pi
    np.testing.assert_allclose(action_to_velocity(a, vmax), [[0.0, 0.0], [-0.4, 0.0]], atol=1e-12)
    # out-of-range actions behave as clipped
    np.testing.assert_allclose(action_to_velocity(np.array([[3.0, 0.0], [1.0, -0.5]]), vmax),
                               [[0.5, 0.0], [0.0, -0.8]], atol=1e-12)


def test_velocity_action_round_trip():
    rng = np.random.default_rng(1)
    vmax = np.array([0.5, 0.6, 1.0])
    heading = rng.uniform(-np.pi, np.pi, size=(4, 3))
    speed = rng.uniform(0.01, 1.0, size=(4, 3)) * vmax
    v = np.stack([speed * np.cos(heading), speed * np.sin(heading)], axis=-1)
    a = velocity_to_action(v, vmax)
    assert a.dtype == np.float32 and a.shape == (4, 3, 2)
    assert np.all(np.abs(a) <= 1.0)
    np.testing.assert_allclose(action_to_velocity(a, vmax), v, atol=1e-6)
    # above v_max saturates at a0 = 1, zero velocity is (-1, 0)
    np.testing.assert_allclose(velocity_to_action(np.array([[2.0, 0.0], [0.0, 0.0]]), vmax[:2]),
                               [[1.0, 0.0], [-1.0, 0.0]])


@pytest.mark.parametrize("bad", [np.zeros((3,)), np.zeros((2, 3)), np.array([[np.nan, 0.0]])])
def test_action_encoding_bad_input(bad):
    with pytest.raises(ValueError, match="action"):
        action_to_velocity(bad, np.ones(len(bad)))
    with pytest.raises(ValueError, match="velocity"):
        velocity_to_action(bad, np.ones(len(bad)))


# --------------------------------------------------------------------------------------------
def test_stand_still_is_zero():
    eng = small_engine()
    assert stand_still(eng).shape == (2, 3, 2)
    assert not stand_still(eng).any()


def test_nearest_chase_heads_at_nearest_active_evader():
    eng = small_engine(n_worlds=2)
    eng.p_pos[0] = [[0.0, 0.0], [5.0, 5.0], [-5.0, 0.0]]
    eng.e_pos[0] = [[3.0, 4.0], [0.0, -1.0], [6.0, 5.0]]
    # world 1: evader 1 (nearest to pursuer 0) has left play; pursuer 2 is frozen
    eng.p_pos[1] = [[0.0, 0.0], [5.0, 5.0], [-5.0, 0.0]]
    eng.e_pos[1] = [[3.0, 4.0], [0.0, -1.0], [6.0, 5.0]]
    eng.e_active[1, 1] = False
    eng.p_active[1, 2] = False
    np.testing.assert_array_equal(nearest_evader(eng), [[1, 2, 1], [0, 2, -1]])
    v = nearest_chase(eng)
    vmax = eng.p_vmax
    np.testing.assert_allclose(v[0, 0], [0.0, -vmax[0]])                        # straight down to (0, -1)
    np.testing.assert_allclose(v[0, 1], [vmax[1], 0.0])                         # right to (6, 5)
    np.testing.assert_allclose(v[0, 2], vmax[2] * np.array([5.0, -1.0]) / np.hypot(5.0, 1.0))
    np.testing.assert_allclose(v[1, 0], vmax[0] * np.array([0.6, 0.8]))         # 3-4-5 towards (3, 4)
    np.testing.assert_array_equal(v[1, 2], [0.0, 0.0])                           # frozen
    np.testing.assert_allclose(np.linalg.norm(v[0], axis=-1), vmax)


def test_nearest_chase_without_active_evaders_is_zero():
    eng = small_engine(n_worlds=1)
    eng.e_active[:] = False
    assert not nearest_chase(eng).any()
    assert np.all(nearest_evader(eng) == -1)


def _single_world(eng: SwarmEngine, b: int) -> SwarmEngine:
    one = SwarmEngine(eng.config, n_worlds=1)
    for k, v in eng.state_dict().items():
        setattr(one, k, v[b: b + 1].copy())
    return one


@pytest.mark.parametrize("policy", ["nearest", "greedy_index", "greedy_best"])
def test_policies_batched_equal_per_world(policy):
    """The batched call of B worlds equals B calls on one world each (vectorized, no cross-talk)."""
    eng = SwarmEngine(preset("V15"), n_worlds=5, seed=3)
    eng.reset()
    for _ in range(20):
        eng.step(nearest_chase(eng))
    eng.e_active[2, :4] = False                                             # some worlds lose evaders
    eng.p_active[3, ::2] = False
    fn = {"nearest": nearest_chase, "greedy_index": lambda e: greedy_allocation(e, "index"),
          "greedy_best": lambda e: greedy_allocation(e, "best")}[policy]
    batched = fn(eng)
    for b in range(eng.n_worlds):
        np.testing.assert_array_equal(batched[b], fn(_single_world(eng, b))[0])


# --------------------------------------------------------------------------------------------
def _q(eng: SwarmEngine, b: int) -> np.ndarray:
    d = np.linalg.norm(eng.p_pos[b][:, None] - eng.e_pos[b][None], axis=-1)
    return capture_probability(eng.capture_radius[:, None], d)


def brute_force_sequential_greedy(eng: SwarmEngine, b: int, order: str) -> np.ndarray:
    """Reference: every candidate scored by eq. 44 through rewards.effectiveness (eq. 43)."""
    q, vmax = _q(eng, b), eng.e_vmax
    n_i, n_j = q.shape
    x = np.zeros((n_i, n_j), dtype=bool)
    alloc = np.full(n_i, -1)
    evaders = [j for j in range(n_j) if eng.e_active[b, j]]
    pending = [i for i in range(n_i) if eng.p_active[b, i]]
    if not evaders:
        return alloc
    while pending:
        best = None
        for i in (pending[:1] if order == "index" else pending):
            for j in evaders:
                x_new = x.copy()
                x_new[i, j] = True
                gain = float(local_allocation_reward(effectiveness(q, x_new, vmax), effectiveness(q, x, vmax)))
                if best is None or gain > best[0] + 1e-12:
                    best = (gain, i, j)
        _, i, j = best
        x[i, j] = True
        alloc[i] = j
        pending.remove(i)
    return alloc


@pytest.mark.parametrize("order", ["index", "best"])
def test_greedy_allocation_matches_brute_force(order):
    eng = SwarmEngine(ScenarioConfig(n_pursuers=4, n_evaders=3, n_obstacles=0), n_worlds=12, seed=7)
    eng.reset()
    rng = np.random.default_rng(0)
    eng.p_pos[:] = rng.uniform(-6, 6, size=eng.p_pos.shape)               # spread so that gains differ
    eng.e_pos[:] = rng.uniform(-6, 6, size=eng.e_pos.shape)
    eng.p_active[3, 1] = False
    eng.e_active[4, 0] = False
    eng.e_active[5, :] = False
    alloc = greedy_allocation(eng, order)
    assert alloc.shape == (12, 4) and np.issubdtype(alloc.dtype, np.integer)
    for b in range(eng.n_worlds):
        np.testing.assert_array_equal(alloc[b], brute_force_sequential_greedy(eng, b, order), err_msg=f"world {b}")
    assert np.all(alloc[5] == -1) and alloc[3, 1] == -1 and not np.any(alloc[4] == 0)


def test_greedy_allocation_within_half_of_optimum():
    """Eq. 43 is monotone submodular in the allocation, so the greedy gets >= 1/2 of the optimum."""
    eng = SwarmEngine(ScenarioConfig(n_pursuers=4, n_evaders=3, n_obstacles=0), n_worlds=8, seed=2)
    eng.reset()
    alloc = greedy_allocation(eng)
    for b in range(eng.n_worlds):
        q, vmax = _q(eng, b), eng.e_vmax
        onehot = lambda a: np.eye(3, dtype=bool)[list(a)]  # noqa: E731
        best = max(float(effectiveness(q, onehot(a), vmax)) for a in itertools.product(range(3), repeat=4))
        got = float(effectiveness(q, onehot(alloc[b]), vmax))
        assert 0.5 * best - 1e-12 <= got <= best + 1e-12


def test_greedy_spreads_pursuers_by_gain():
    """Two pursuers side by side, two equal evaders: the second goes to the other evader because
    the first one's share (eq. 42) lowers the marginal gain of doubling up."""
    eng = small_engine(n_worlds=1, n_p=2, n_e=2)
    eng.p_pos[0] = [[0.0, 0.0], [0.0, 0.1]]
    eng.e_pos[0] = [[1.0, 0.0], [1.0, 0.1]]
    alloc = greedy_allocation(eng)
    assert sorted(alloc[0].tolist()) == [0, 1]
    assert alloc[0, 0] == 1                                # the faster evader first (weight ||v||_max in eq. 43)


# --------------------------------------------------------------------------------------------
def test_pure_pursuit_by_hand_and_bad_input():
    eng = small_engine(n_worlds=1)
    eng.p_pos[0] = [[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]
    eng.e_pos[0] = [[0.0, 3.0], [1.0, -2.0], [5.0, 2.0]]
    eng.e_active[0, 2] = False
    v = pure_pursuit(eng, np.array([[1, -1, 2]]))
    np.testing.assert_allclose(v[0, 0], eng.p_vmax[0] * np.array([1.0, -2.0]) / np.sqrt(5.0))
    np.testing.assert_array_equal(v[0, 1:], 0.0)          # no target; target left play
    with pytest.raises(ValueError, match="shape"):
        pure_pursuit(eng, np.array([1, 0, 2]))
    with pytest.raises(ValueError, match="lie in"):
        pure_pursuit(eng, np.array([[3, 0, 0]]))
    with pytest.raises(ValueError, match="integer"):
        pure_pursuit(eng, np.array([[0.0, 1.0, 2.0]]))


def test_greedy_pursuit_reallocates_every_h_steps():
    eng = SwarmEngine(preset("V10"), n_worlds=4, seed=5)
    eng.reset()
    pol = GreedyPursuit(horizon=5, refresh_on_loss=False)
    allocs = []
    for _ in range(40):
        allocs.append(pol.allocate(eng).copy())
        before = eng.state_dict()
        v = pol(eng)
        np.testing.assert_array_equal(v, pure_pursuit(eng, allocs[-1]))
        eng.step(v)
        assert before["t"].max() < 300
    for t in range(1, 40):
        if t % 5:
            # between refreshes an allocation only loses the pursuers that froze
            prev = np.where(allocs[t] >= 0, allocs[t - 1], -1)
            np.testing.assert_array_equal(allocs[t], prev)
    # at refresh steps it is the greedy allocation of that state
    assert any(not np.array_equal(allocs[t], allocs[t - 1]) for t in range(5, 40, 5))
    with pytest.raises(ValueError, match="horizon"):
        GreedyPursuit(horizon=0)


def test_greedy_pursuit_refresh_on_loss_replaces_lost_targets():
    eng = SwarmEngine(preset("V10"), n_worlds=3, seed=9)
    eng.reset()
    pol = GreedyPursuit(horizon=1000)
    pol.allocate(eng)
    eng.e_active[1, pol.allocation[1, 0]] = False          # world 1 loses pursuer 0's target
    kept0, kept2 = pol.allocation[0].copy(), pol.allocation[2].copy()
    eng.t[:] = 1
    alloc = pol.allocate(eng)
    np.testing.assert_array_equal(alloc[0], kept0)
    np.testing.assert_array_equal(alloc[2], kept2)
    assert np.all(eng.e_active[1, alloc[1][alloc[1] >= 0]])


# --------------------------------------------------------------------------------------------
def mid_game(seed: int) -> tuple[SwarmEngine, np.ndarray]:
    """Three V10 worlds after 30 steps of nearest-chase, and their greedy allocation."""
    eng = SwarmEngine(preset("V10"), n_worlds=3, seed=seed)
    eng.reset()
    for _ in range(30):
        eng.step(nearest_chase(eng))
    return eng, greedy_allocation(eng)


def test_straight_line_pursuit_on_observations_equals_pure_pursuit():
    eng, alloc = mid_game(4)
    alloc[0, 1] = -1                                       # a pursuer without target
    obs = lower_observation(eng, alloc)
    pol = StraightLinePursuit()
    act = pol(obs)
    assert act.shape == (3, 10, 2) and act.dtype == np.float32
    np.testing.assert_allclose(action_to_velocity(act, eng.p_vmax), pure_pursuit(eng, alloc), atol=1e-5)
    assert act[0, 1, 0] == -1.0                            # zero speed without a target
    single, state = pol.predict(obs[2], deterministic=True)
    assert state is None
    np.testing.assert_array_equal(single, act[2])


def test_lead_point_by_hand():
    # 10 m away, target at 2 m/s: lead 0.8 * 10 / 2 = 4 s, capped at 3 s -> 6 m ahead
    np.testing.assert_allclose(lead_point(np.array([10.0, 0.0]), np.array([0.0, 2.0])), [10.0, 6.0])
    # 2 m away, 4 m/s: 0.8 * 2 / 4 = 0.4 s -> 1.6 m ahead
    np.testing.assert_allclose(lead_point(np.array([0.0, 2.0]), np.array([4.0, 0.0])), [1.6, 2.0])
    # a standing target is aimed at where it is
    np.testing.assert_allclose(lead_point(np.array([[3.0, 4.0]]), np.zeros((1, 2))), [[3.0, 4.0]])
    np.testing.assert_allclose(lead_point(np.array([1.0, 1.0]), np.array([1.0, 0.0]), lead=0.0), [1.0, 1.0])


def test_lead_pursuit_on_observations_equals_the_engine_version():
    eng, alloc = mid_game(5)
    alloc[1, 2] = -1
    act = LeadPursuit()(lower_observation(eng, alloc))
    vel = lead_pursuit(eng, alloc)
    np.testing.assert_allclose(action_to_velocity(act, eng.p_vmax), vel, atol=1e-5)
    assert act[1, 2, 0] == -1.0
    moving = eng.e_active & (np.linalg.norm(eng.e_vel, axis=-1) > 0.1)
    assert moving.any() and not np.allclose(vel, pure_pursuit(eng, alloc))     # it does lead
    with pytest.raises(ValueError, match="allocation"):
        lead_pursuit(eng, np.full((3, 10), 99))
    with pytest.raises(ValueError, match="D >= 12"):
        LeadPursuit()(np.zeros((10, 8)))
    with pytest.raises(ValueError, match="lead"):
        LeadPursuit(lead=-1.0)


@pytest.mark.parametrize("bad", [np.zeros(16), np.zeros((10, 3)), np.zeros((1, 2, 3, 16))])
def test_straight_line_pursuit_bad_shape(bad):
    with pytest.raises(ValueError, match="obs"):
        StraightLinePursuit()(bad)


def test_straight_line_pursuit_nan():
    obs = np.zeros((3, 16), dtype=np.float32)
    obs[1, 2] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        StraightLinePursuit()(obs)


def test_straight_line_pursuit_in_path_env():
    """Used as the lower policy of SwarmPath-v0 it plays a full episode with valid actions."""
    import gymnasium as gym

    import swarm_gym  # noqa: F401

    env = gym.make("SwarmPath-v0", max_steps=60)
    obs, _ = env.reset(seed=11)
    pol = StraightLinePursuit()
    done = False
    while not done:
        action, _ = pol.predict(obs)
        assert env.action_space.contains(action)
        obs, _, term, trunc, info = env.step(action)
        done = term or trunc
    assert info["outcome"] in (-1, 0, 1)
    env.close()

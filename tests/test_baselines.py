"""The scripted baselines of Sec. V-B (agents/baselines): each one's promised behaviour on hand-built
states, the shared solver and geometry, the engine-policy interface and input checks.

Hand-built states: reset an engine, then write its state arrays directly (as tests/test_engine.py).
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from agents.baselines import BASELINES, AdaptiveNetworkPursuit, ExpertSystem, GameTheoryPursuit
from agents.baselines.common import capture_time, max_weight_assignment
from agents.baselines.expert import CHASE, GUARD, INTERCEPT, fuzzy_suitability, motion_states, rule_based_allocation
from agents.baselines.game_theory import apollonius_pursuit, coalition_utilities, interception_payoff, nash_allocation
from agents.baselines.heuristic import threshold_choice
from swarm_gym.calibrate import run_instances
from swarm_gym.engine import SwarmEngine
from swarm_gym.policies import allocation_gain, lead_pursuit, nearest_chase, nearest_evader
from swarm_gym.rewards import effectiveness
from swarm_gym.scenario import ScenarioConfig, preset


def hand_built(cfg: ScenarioConfig, p_pos: list, e_pos: list) -> SwarmEngine:
    """A reset one-world engine with the given pursuer and evader positions (obstacles parked still)."""
    eng = SwarmEngine(cfg, n_worlds=1, seed=0)
    eng.reset()
    eng.p_pos[0] = np.asarray(p_pos, dtype=np.float64)
    eng.e_pos[0] = np.asarray(e_pos, dtype=np.float64)
    if cfg.n_obstacles:
        eng.o_vel[:] = 0.0
        eng.o_schedule[:] = 0.0
        eng.o_pos[0] = np.stack([np.full(cfg.n_obstacles, 0.0), np.linspace(-9.0, 9.0, cfg.n_obstacles)], axis=-1)
    return eng


def brute_force_assignment(w: np.ndarray, valid: np.ndarray) -> float:
    """Largest total weight of a one-to-one matching (rows may stay unmatched)."""
    n_i, n_j = w.shape
    best = 0.0
    for choice in itertools.product(range(-1, n_j), repeat=n_i):
        cols = [c for c in choice if c >= 0]
        if len(cols) != len(set(cols)) or any(c >= 0 and not valid[i, c] for i, c in enumerate(choice)):
            continue
        best = max(best, sum(w[i, c] for i, c in enumerate(choice) if c >= 0))
    return best


# ------------------------------------------------------------------------------------------------
# shared machinery
@pytest.mark.parametrize("shape", [(1, 1), (3, 3), (4, 2), (2, 5), (5, 5)])
def test_assignment_is_optimal(shape: tuple[int, int]) -> None:
    rng = np.random.default_rng(sum(shape))
    w = rng.uniform(0.0, 1.0, size=(6, *shape))
    valid = rng.uniform(size=w.shape) < 0.8
    alloc = max_weight_assignment(w, valid)
    assert alloc.shape == (6, shape[0])
    for b in range(6):
        cols = alloc[b][alloc[b] >= 0]
        assert len(cols) == len(set(cols.tolist()))                     # one-to-one
        assert all(valid[b, i, c] for i, c in enumerate(alloc[b]) if c >= 0)
        got = sum(w[b, i, c] for i, c in enumerate(alloc[b]) if c >= 0)
        assert got == pytest.approx(brute_force_assignment(w[b], valid[b]), abs=1e-12)


def test_capture_time_solves_the_apollonius_boundary() -> None:
    # head-on: |10 - t| = 0.5 t + 1  ->  t = 6
    t = capture_time(np.array([10.0, 0.0]), np.array([-1.0, 0.0]), np.array(0.5), np.array(1.0))
    assert float(t) == pytest.approx(6.0)
    # a faster evader running away is never caught; one inside the radius is caught at once
    assert np.isinf(capture_time(np.array([5.0, 0.0]), np.array([1.0, 0.0]), np.array(0.5), np.array(1.0)))
    assert float(capture_time(np.array([0.5, 0.0]), np.array([1.0, 0.0]), np.array(0.5), np.array(1.0))) == 0.0
    # crossing: the capture point is exactly v_p t + rho_c away from the pursuer
    rel, ve = np.array([8.0, 6.0]), np.array([-0.9, -0.1])
    t = float(capture_time(rel, ve, np.array(0.5), np.array(0.8)))
    assert np.linalg.norm(rel + ve * t) == pytest.approx(0.5 * t + 0.8)


# ------------------------------------------------------------------------------------------------
# game theory [liu2022distributed]
def test_nash_allocation_is_an_equilibrium_and_beats_greedy() -> None:
    # pursuer 0 suits both evaders, pursuer 1 only evader 0: the greedy order (pursuer 0 first)
    # wastes pursuer 0 on evader 0; the game's equilibrium splits them.
    q = np.array([[[0.50, 0.45], [0.40, 0.01]]])
    vmax = np.array([1.0, 1.0])
    act_p, act_e = np.ones((1, 2), dtype=bool), np.ones((1, 2), dtype=bool)
    alloc = nash_allocation(q, act_p, act_e, vmax)
    assert alloc.tolist() == [[1, 0]]
    u = coalition_utilities(q, alloc, vmax, act_e)
    assert np.all(u[0, [0, 1], alloc[0]] >= u[0].max(axis=1) - 1e-12)  # no profitable deviation

    def total(a: np.ndarray) -> float:
        return float(effectiveness(q, a[:, :, None] == np.arange(2), vmax)[0])
    best = max(total(np.array([c])) for c in itertools.product(range(2), repeat=2))
    assert total(alloc) == pytest.approx(best)
    # eq. 44's greedy in index order on the same q: pursuer 0 takes evader 0, then so does pursuer 1
    miss, greedy = np.ones(2), []
    for i in range(2):
        j = int(np.argmax(allocation_gain(q[0, i], miss, vmax)))
        greedy.append(j)
        miss[j] *= 1.0 - q[0, i, j]
    assert greedy == [0, 0] and total(np.array([greedy])) < total(alloc)


def test_nash_allocation_stops_at_an_equilibrium_on_random_games() -> None:
    rng = np.random.default_rng(3)
    q = rng.uniform(0.01, 0.6, size=(20, 6, 4))
    vmax = np.linspace(0.6, 1.0, 4)
    act_p = rng.uniform(size=(20, 6)) < 0.9
    act_e = np.ones((20, 4), dtype=bool)
    alloc = nash_allocation(q, act_p, act_e, vmax)
    u = coalition_utilities(q, alloc, vmax, act_e)
    cur = np.take_along_axis(u, np.maximum(alloc, 0)[..., None], axis=2)[..., 0]
    assert np.all(np.where(act_p, u.max(axis=2) - cur, 0.0) <= 1e-9)
    assert np.all((alloc >= 0) == act_p)


def test_game_allocation_on_a_hand_built_engine_is_the_optimum_of_eq_43() -> None:
    # three pursuers, two evaders: the policy's allocation maximises the coalition's effectiveness
    # (eq. 43 on the interception payoff) over all 2^3 allocations, and it goes beyond the
    # one-to-one assignment the best-response dynamics start from (which leaves a pursuer idle)
    cfg = ScenarioConfig(n_pursuers=3, n_evaders=2, n_obstacles=0)
    eng = hand_built(cfg, [[-6.0, 4.0], [-6.0, -4.0], [-2.0, 0.0]], [[8.0, 5.0], [8.0, -5.0]])
    eng.e_vmax = np.array([0.8, 0.6])
    alloc = GameTheoryPursuit().allocate(eng)
    q = interception_payoff(eng)

    def total(a: object) -> float:
        return float(effectiveness(q, np.asarray(a)[None, :, None] == np.arange(2), eng.e_vmax)[0])
    best = max(total(a) for a in itertools.product(range(2), repeat=3))
    assert total(alloc[0]) == pytest.approx(best, abs=1e-12)
    one_to_one = max_weight_assignment(q * eng.e_vmax, np.ones(q.shape, dtype=bool))
    assert np.any(one_to_one < 0) and np.all(alloc >= 0)


def test_interception_pursuit_catches_a_straight_runner_that_pure_and_lead_pursuit_miss() -> None:
    # the evader ignores repulsion (tiny influence range), so it runs straight at the target:
    # the opposing strategy the game is solved against
    cfg = ScenarioConfig(n_pursuers=1, n_evaders=1, n_obstacles=0, evader_vmax_range=(0.8, 0.8),
                         capture_radius_range=(1.0, 1.0), influence_range=0.01)

    def play(policy: object) -> tuple[bool, int]:
        eng = hand_built(cfg, [[0.0, -6.0]], [[12.0, 6.0]])
        for _ in range(cfg.max_steps):
            if eng.outcome[0] != 0:
                break
            eng.step(policy(eng))
        return bool(eng.e_captured[0, 0]), int(eng.t[0])

    eng = hand_built(cfg, [[0.0, -6.0]], [[12.0, 6.0]])
    route = (eng.target - eng.e_pos[0, 0]) / np.linalg.norm(eng.target - eng.e_pos[0, 0]) * 0.8
    t_pred = float(capture_time(eng.e_pos[0, 0] - eng.p_pos[0, 0], route, np.array(0.5), np.array(1.0)))
    caught, steps = play(GameTheoryPursuit())
    assert caught and abs(steps * cfg.dt - t_pred) <= 2 * cfg.dt
    assert not play(nearest_chase)[0]
    assert not play(lambda e: lead_pursuit(e, nearest_evader(e)))[0]
    v = apollonius_pursuit(eng, np.array([[0]]))
    assert np.linalg.norm(v) == pytest.approx(0.5)


# ------------------------------------------------------------------------------------------------
# expert system [hou2023hierarchical]
def test_rules_cover_the_most_threatening_evader_first() -> None:
    cfg = ScenarioConfig(n_pursuers=2, n_evaders=2, n_obstacles=0)
    # evader 0 is 13 m from the target, evader 1 18 m; pursuer 0 is ahead of both, nearer to
    # evader 1; rule A1 gives evader 0 (the threat) the ahead pursuer, evader 1 the other one
    eng = hand_built(cfg, [[-9.0, 0.5], [6.0, 6.0]], [[-5.0, 3.0], [0.0, 0.0]])
    eng.e_vmax = np.array([0.8, 0.8])
    assert rule_based_allocation(eng).tolist() == [[0, 1]]
    # one-to-one cover of all evaders when I = J
    v10 = SwarmEngine(preset("V10"), n_worlds=8, seed=5)
    v10.reset()
    alloc = rule_based_allocation(v10)
    assert all(sorted(a.tolist()) == list(range(10)) for a in alloc)


def test_reinforce_rule_fires_for_an_evader_about_to_arrive() -> None:
    cfg = ScenarioConfig(n_pursuers=3, n_evaders=2, n_obstacles=0)
    # evader 0 is 8.4 s from the target, evader 1 27 s; after rule A1 (pursuer 0 on evader 0,
    # pursuer 2 on evader 1), rule A2 sends pursuer 1 to the critical evader 0, although it suits
    # evader 1 better (where rule A3 sends it when no evader is critical)
    eng = hand_built(cfg, [[-12.0, 1.0], [-12.0, -1.0], [0.0, 8.0]], [[-12.0, 3.0], [2.0, 9.0]])
    eng.e_vmax = np.array([0.8, 0.8])
    suit = fuzzy_suitability(eng)[0]
    assert suit[1, 1] > suit[1, 0]
    assert rule_based_allocation(eng).tolist() == [[0, 0, 1]]
    assert rule_based_allocation(eng, critical_time=0.0).tolist() == [[0, 1, 1]]


def test_state_machine_picks_the_motion_rule_of_the_situation() -> None:
    cfg = ScenarioConfig(n_pursuers=3, n_evaders=1, n_obstacles=0)
    # pursuer 0 ahead of the evader and off its route, pursuer 1 behind it, pursuer 2 idle
    eng = hand_built(cfg, [[0.0, -5.0], [15.0, 0.0], [-15.0, 0.0]], [[10.0, 0.0]])
    alloc = np.array([[0, 0, -1]])
    assert motion_states(eng, alloc).tolist() == [[INTERCEPT, CHASE, GUARD]]
    aim, _ = ExpertSystem().aim_points(eng, alloc)
    assert aim[0, 0] == pytest.approx([0.0, 0.0])                  # the foot of its route
    assert aim[0, 2, 1] == pytest.approx(0.0) and aim[0, 2, 0] == pytest.approx(-18.0 + 4.0)  # guard point


# ------------------------------------------------------------------------------------------------
# heuristic [xia2023dynamic]
def test_adaptive_network_encircles_a_lone_evader() -> None:
    # four pursuers start in a line on the target side of a near-still evader; the heuristic
    # surrounds it (it lies inside their convex hull, every bearing gap < 180 degrees) before
    # closing in, while nearest-chase arrives from one side
    cfg = ScenarioConfig(n_pursuers=4, n_evaders=1, n_obstacles=0, evader_vmax_range=(0.01, 0.01))

    def largest_gap_at_approach(policy: object) -> float:
        eng = hand_built(cfg, np.stack([np.full(4, -8.0), np.linspace(-3.0, 3.0, 4)], axis=-1), [[5.0, 0.0]])
        for _ in range(cfg.max_steps):
            rel = eng.p_pos[0] - eng.e_pos[0]
            if np.linalg.norm(rel, axis=1).min() < 1.5 or eng.outcome[0] != 0:
                break
            eng.step(policy(eng))
        assert eng.e_active[0, 0]                                  # not yet captured
        ang = np.sort(np.arctan2(rel[:, 1], rel[:, 0]))
        return float(np.max(np.diff(np.r_[ang, ang[0] + 2.0 * np.pi])))

    assert largest_gap_at_approach(AdaptiveNetworkPursuit()) < np.pi
    assert largest_gap_at_approach(nearest_chase) > np.pi


def test_threshold_rule_spreads_tasks_over_linked_neighbours_only() -> None:
    # both pursuers feel evader 0 most; pursuer 0 more strongly
    s = np.array([[[0.04, 0.01], [0.03, 0.02]]])
    linked = np.array([[[0.0, 1.0], [1.0, 0.0]]])
    commit = np.full((1, 2), -1)
    for _ in range(3):
        commit = threshold_choice(s, linked, commit)
    assert commit.tolist() == [[0, 1]]                              # pursuer 1 yields to its neighbour
    alone = np.full((1, 2), -1)
    for _ in range(3):
        alone = threshold_choice(s, np.zeros_like(linked), alone)
    assert alone.tolist() == [[0, 0]]                               # unlinked: neither knows the other


# ------------------------------------------------------------------------------------------------
# the engine-policy interface
@pytest.mark.parametrize("name", sorted(BASELINES))
def test_baseline_plays_through_the_engine_interface(name: str) -> None:
    policy = BASELINES[name]()
    cfg = preset("V10", max_steps=60)
    eng = SwarmEngine(cfg, n_worlds=3, seed=2)
    eng.reset()
    for _ in range(40):
        alloc = policy.allocate(eng)
        assert alloc.shape == (3, 10) and np.issubdtype(alloc.dtype, np.integer)
        assert np.all((alloc >= -1) & (alloc < 10)) and np.all(alloc[~eng.p_active] == -1)
        vel = policy(eng)
        assert vel.shape == (3, 10, 2) and np.all(np.isfinite(vel))
        assert np.all(np.linalg.norm(vel, axis=-1) <= eng.p_vmax + 1e-9)
        assert np.all(vel[~eng.p_active] == 0.0)
        eng.step(vel)
    policy.reset()                                                  # a reset policy plays as a fresh one
    fresh, twin = BASELINES[name](), SwarmEngine(cfg, n_worlds=3, seed=2)
    eng = SwarmEngine(cfg, n_worlds=3, seed=2)
    eng.reset()
    twin.reset()
    for _ in range(20):
        vel = policy(eng)
        np.testing.assert_array_equal(vel, fresh(twin))
        eng.step(vel)
        twin.step(vel)
    res = run_instances(cfg, BASELINES[name](), 4)
    assert res["outcome"].shape == (4,) and np.all(res["outcome"] != 0)


@pytest.mark.parametrize("make", [
    lambda: GameTheoryPursuit(horizon=0), lambda: GameTheoryPursuit(fallback=-1.0),
    lambda: ExpertSystem(chase_range=float("nan")), lambda: ExpertSystem(horizon=True),
    lambda: AdaptiveNetworkPursuit(shrink=1.5), lambda: AdaptiveNetworkPursuit(comm_range=0.0),
    lambda: AdaptiveNetworkPursuit(settle_rounds=0),
    lambda: max_weight_assignment(np.ones((1, 2, 2)), np.ones((1, 2, 3), dtype=bool)),
    lambda: max_weight_assignment(-np.ones((1, 2, 2)), np.ones((1, 2, 2), dtype=bool)),
])
def test_bad_input_raises(make: object) -> None:
    with pytest.raises(ValueError):
        make()

"""Reward functions against values computed by hand (eqs. 41-45, 4, 9-13, 22).

Each expected value is written out as the arithmetic of the paper's equation, so a wrong sign,
a missing term or a swapped weight changes the result.
"""

from __future__ import annotations

import numpy as np
import pytest

from swarm_gym.rewards import (
    avoidance_reward,
    capture_probability,
    effectiveness,
    global_allocation_reward,
    intrinsic_reward,
    joint_capture_probability,
    local_allocation_reward,
    neighbour_avoidance_reward,
    obstacle_avoidance_reward,
    path_reward,
    route_distance,
    static_allocation_reward,
    total_reward,
)

# A small allocation instance used by eqs. 41-45 and 4: I = 3 pursuers, J = 2 evaders.
Q = np.array([[0.5, 0.2],
              [0.4, 0.9],
              [0.3, 0.6]])
X_BEFORE = np.array([[1, 0],
                     [1, 0],
                     [0, 0]], dtype=bool)     # pursuers 0 and 1 on evader 0, pursuer 2 not yet allocated
X_AFTER = np.array([[1, 0],
                    [1, 0],
                    [0, 1]], dtype=bool)      # pursuer 2 allocated to evader 1
VMAX_E = np.array([0.6, 1.0])


# ------------------------------------------------------------------------------------------------
def test_eq41_capture_probability() -> None:
    # q = rho_c / (rho_c + d)
    assert capture_probability(0.8, 1.2) == pytest.approx(0.8 / (0.8 + 1.2))  # = 0.4
    assert capture_probability(0.8, 1.2) == pytest.approx(0.4)
    assert capture_probability(0.6, 0.0) == pytest.approx(1.0)                # on top of the evader
    assert capture_probability(1.0, 3.0) == pytest.approx(0.25)
    # broadcasting: rho (I, 1) against distances (I, J)
    rho = np.array([0.6, 1.0])[:, None]
    dist = np.array([[0.6, 1.8, 5.4],
                     [1.0, 3.0, 9.0]])
    expected = np.array([[0.6 / 1.2, 0.6 / 2.4, 0.6 / 6.0],     # 0.5, 0.25, 0.1
                         [1.0 / 2.0, 1.0 / 4.0, 1.0 / 10.0]])   # 0.5, 0.25, 0.1
    np.testing.assert_allclose(capture_probability(rho, dist), expected)
    np.testing.assert_allclose(expected, [[0.5, 0.25, 0.1], [0.5, 0.25, 0.1]])


def test_capture_probability_decreases_with_distance() -> None:
    d = np.linspace(0.0, 30.0, 50)
    q = capture_probability(0.8, d)
    assert np.all(np.diff(q) < 0) and np.all((q > 0) & (q <= 1))


def test_eq42_joint_capture_probability() -> None:
    # evader 0: pursuers 0, 1 allocated -> 1 - (1 - 0.5)(1 - 0.4) = 1 - 0.5 * 0.6 = 0.7
    # evader 1: pursuer 2 allocated     -> 1 - (1 - 0.6) = 0.6
    np.testing.assert_allclose(joint_capture_probability(Q, X_AFTER), [0.7, 0.6])
    # nobody on evader 1 -> empty product 1 -> 0
    np.testing.assert_allclose(joint_capture_probability(Q, X_BEFORE), [0.7, 0.0])
    # 0/1 integers work like booleans
    np.testing.assert_allclose(joint_capture_probability(Q, X_AFTER.astype(int)), [0.7, 0.6])
    # all three on evader 1: 1 - 0.8 * 0.1 * 0.4 = 1 - 0.032 = 0.968
    all_on_1 = np.array([[0, 1], [0, 1], [0, 1]], dtype=bool)
    np.testing.assert_allclose(joint_capture_probability(Q, all_on_1), [0.0, 0.968])


def test_eq42_batched_over_worlds() -> None:
    q = np.stack([Q, Q[::-1]])                       # (B=2, I, J)
    x = np.stack([X_AFTER, X_AFTER])
    # world 1's rows are reversed: evader 0 has q 0.3 and 0.4 -> 1 - 0.7 * 0.6 = 0.58; evader 1 -> 0.2
    np.testing.assert_allclose(joint_capture_probability(q, x), [[0.7, 0.6], [0.58, 0.2]])


def test_eq43_effectiveness() -> None:
    # E = sum_j q-bar_j * v_max,j = 0.7 * 0.6 + 0.6 * 1.0 = 0.42 + 0.6 = 1.02
    assert effectiveness(Q, X_AFTER, VMAX_E) == pytest.approx(1.02)
    # before pursuer 2: 0.7 * 0.6 + 0 * 1.0 = 0.42
    assert effectiveness(Q, X_BEFORE, VMAX_E) == pytest.approx(0.42)
    # empty allocation: 0
    assert effectiveness(Q, np.zeros_like(X_AFTER), VMAX_E) == pytest.approx(0.0)
    # batched: (B, I, J) -> (B,)
    out = effectiveness(np.stack([Q, Q]), np.stack([X_BEFORE, X_AFTER]), VMAX_E)
    np.testing.assert_allclose(out, [0.42, 1.02])


def test_eq44_local_allocation_reward() -> None:
    # r_allo,1 = E(after) - E(before) = 1.02 - 0.42 = 0.6
    e_before = effectiveness(Q, X_BEFORE, VMAX_E)
    e_after = effectiveness(Q, X_AFTER, VMAX_E)
    assert local_allocation_reward(e_after, e_before) == pytest.approx(0.6)
    # a pursuer added to an already covered evader gains less: pursuer 2 on evader 0 instead:
    # 1 - 0.5 * 0.6 * 0.7 = 0.79 -> E = 0.79 * 0.6 = 0.474 -> r = 0.474 - 0.42 = 0.054
    x_alt = X_BEFORE.copy()
    x_alt[2, 0] = True
    assert local_allocation_reward(effectiveness(Q, x_alt, VMAX_E), e_before) == pytest.approx(0.054)
    np.testing.assert_allclose(local_allocation_reward(np.array([1.0, 2.0]), np.array([0.25, 2.5])), [0.75, -0.5])


def test_eq45_global_allocation_reward() -> None:
    # r_allo,2 = E(x_f) / I = 1.02 / 3 = 0.34
    assert global_allocation_reward(effectiveness(Q, X_AFTER, VMAX_E), 3) == pytest.approx(0.34)
    np.testing.assert_allclose(global_allocation_reward(np.array([2.0, 3.0]), np.array([10, 20])), [0.2, 0.15])


def test_eq4_static_allocation_reward() -> None:
    # r_allo = w1 r_allo,1 + (1 - w1) r_allo,2
    # w1 = 0.5:  0.5 * 0.6 + 0.5 * 0.34 = 0.3 + 0.17 = 0.47
    assert static_allocation_reward(0.6, 0.34, 0.5) == pytest.approx(0.47)
    # w1 = 0.25: 0.25 * 0.6 + 0.75 * 0.34 = 0.15 + 0.255 = 0.405
    assert static_allocation_reward(0.6, 0.34, 0.25) == pytest.approx(0.405)
    # the extremes select one term
    assert static_allocation_reward(0.6, 0.34, 1.0) == pytest.approx(0.6)
    assert static_allocation_reward(0.6, 0.34, 0.0) == pytest.approx(0.34)


# ------------------------------------------------------------------------------------------------
def test_eq9_intrinsic_reward() -> None:
    rho, r_a = 0.8, 3.0
    # inside the capture radius: -d / rho + r_a
    assert intrinsic_reward(0.4, rho, r_a) == pytest.approx(-0.4 / 0.8 + 3.0)    # = 2.5
    assert intrinsic_reward(0.4, rho, r_a) == pytest.approx(2.5)
    assert intrinsic_reward(0.0, rho, r_a) == pytest.approx(3.0)
    # outside: -d / rho only
    assert intrinsic_reward(1.6, rho, r_a) == pytest.approx(-1.6 / 0.8)          # = -2.0
    assert intrinsic_reward(1.6, rho, r_a) == pytest.approx(-2.0)
    # on the boundary d = rho_c the condition d < rho_c is false: -1, no bonus
    assert intrinsic_reward(0.8, rho, r_a) == pytest.approx(-1.0)
    # per-pursuer radii broadcast: rho (0.6, 1.0), d (0.3, 2.0) -> (-0.5 + 3, -2.0)
    np.testing.assert_allclose(intrinsic_reward(np.array([0.3, 2.0]), np.array([0.6, 1.0]), r_a), [2.5, -2.0])
    # r_a = 0 removes the bonus
    assert intrinsic_reward(0.4, rho, 0.0) == pytest.approx(-0.5)


def test_route_distance_is_the_foot_point_ahead_and_the_evader_elsewhere() -> None:
    target = (-18.0, 0.0)
    evader = np.array([[10.0, 0.0]] * 4)                 # its route runs along y = 0 towards -x
    pos = np.array([[0.0, 3.0],                          # ahead, 3 m off the route
                    [0.0, 0.0],                          # ahead, on the route
                    [12.0, 4.0],                         # behind the evader
                    [-20.0, 1.0]])                       # beyond the target
    np.testing.assert_allclose(route_distance(pos, evader, target), [3.0, 0.0, np.hypot(2, 4), np.hypot(30, 1)])
    # abeam of the evader (along = 0) both measures agree: no jump where the pursuer falls behind
    np.testing.assert_allclose(route_distance(np.array([[10.0, 2.0]]), evader[:1], target), [2.0])


def test_route_reward_keeps_the_capture_bonus_on_the_evader_distance() -> None:
    # on the route 5 m ahead: the distance term is 0, and no bonus (the evader is 5 m away)
    assert intrinsic_reward(5.0, 1.0, 3.0, aim_distance=0.0) == pytest.approx(0.0)
    assert intrinsic_reward(0.5, 1.0, 3.0, aim_distance=0.2) == pytest.approx(-0.2 + 3.0)


def test_eq11_obstacle_avoidance_reward() -> None:
    rho_u, rho_o, d_thr, r_b = 0.2, 0.5, 0.4, 0.3
    zone = rho_u + rho_o + d_thr                      # 1.1
    # d = 0.55: (0.55 - 1.1) / 1.1 - 0.3 = -0.5 - 0.3 = -0.8
    assert obstacle_avoidance_reward(0.55, rho_u, rho_o, d_thr, r_b) == pytest.approx(-0.8)
    # d = 0 (overlap): -1 - 0.3 = -1.3
    assert obstacle_avoidance_reward(0.0, rho_u, rho_o, d_thr, r_b) == pytest.approx(-1.3)
    # outside the zone and on its boundary: 0
    assert obstacle_avoidance_reward(1.2, rho_u, rho_o, d_thr, r_b) == 0.0
    assert obstacle_avoidance_reward(zone, rho_u, rho_o, d_thr, r_b) == 0.0
    # just inside the boundary the constant -r_b applies: (1.099 - 1.1) / 1.1 - 0.3 ~ -0.3009
    assert obstacle_avoidance_reward(1.099, rho_u, rho_o, d_thr, r_b) == pytest.approx(-0.001 / 1.1 - 0.3)
    # exactly representable radii: zone = 0.25 + 0.5 + 0.25 = 1.0
    d = np.array([0.0, 0.25, 0.5, 0.75, 1.0, 2.0])
    expected = np.array([-1.0 - 0.3, -0.75 - 0.3, -0.5 - 0.3, -0.25 - 0.3, 0.0, 0.0])
    np.testing.assert_allclose(obstacle_avoidance_reward(d, 0.25, 0.5, 0.25, 0.3), expected)


def test_eq12_neighbour_avoidance_reward() -> None:
    rho_u, d_thr, r_c = 0.2, 0.4, 0.3
    # zone: d < 2 * 0.2 + 0.4 = 0.8
    # d = 0.6 (inside the paper's zone 0.4 < d < 0.8): (0.6 - 0.8) / 0.8 - 0.3 = -0.25 - 0.3 = -0.55
    assert neighbour_avoidance_reward(0.6, rho_u, d_thr, r_c) == pytest.approx(-0.55)
    # d = 0.3 < 2 rho_u, a collision: our zone extends down to d = 0 (the paper's stops at 2 rho_u):
    # (0.3 - 0.8) / 0.8 - 0.3 = -0.625 - 0.3 = -0.925
    assert neighbour_avoidance_reward(0.3, rho_u, d_thr, r_c) == pytest.approx(-0.925)
    # d = 2 rho_u = 0.4 exactly: (0.4 - 0.8) / 0.8 - 0.3 = -0.8 (penalised, not 0 as in the paper)
    assert neighbour_avoidance_reward(0.4, rho_u, d_thr, r_c) == pytest.approx(-0.8)
    # d = 0: -1 - 0.3 = -1.3, the strongest penalty
    assert neighbour_avoidance_reward(0.0, rho_u, d_thr, r_c) == pytest.approx(-1.3)
    # the outer boundary and beyond: 0
    assert neighbour_avoidance_reward(2 * rho_u + d_thr, rho_u, d_thr, r_c) == 0.0
    assert neighbour_avoidance_reward(1.0, rho_u, d_thr, r_c) == 0.0
    # exactly representable: rho_u = 0.25, d_thr = 0.5 -> zone 1.0; the penalty grows as d falls
    d = np.array([1.5, 1.0, 0.75, 0.5, 0.25, 0.0])
    expected = np.array([0.0, 0.0, -0.25 - 0.3, -0.5 - 0.3, -0.75 - 0.3, -1.0 - 0.3])
    out = neighbour_avoidance_reward(d, 0.25, 0.5, 0.3)
    np.testing.assert_allclose(out, expected)
    assert np.all(np.diff(out[2:]) < 0)


def test_eq10_avoidance_reward() -> None:
    # r_avo = r_avo,1 + r_avo,2 = -0.8 + -0.55 = -1.35
    r1 = obstacle_avoidance_reward(0.55, 0.2, 0.5, 0.4, 0.3)
    r2 = neighbour_avoidance_reward(0.6, 0.2, 0.4, 0.3)
    assert avoidance_reward(r1, r2) == pytest.approx(-1.35)
    np.testing.assert_allclose(avoidance_reward(np.array([0.0, -0.8]), np.array([-0.55, 0.0])), [-0.55, -0.8])


def test_eq13_path_reward() -> None:
    # r_path = w2 r_int + (1 - w2) r_avo; r_int = 2.5, r_avo = -1.35
    # w2 = 0.5: 1.25 - 0.675 = 0.575
    assert path_reward(2.5, -1.35, 0.5) == pytest.approx(0.575)
    # w2 = 0.2: 0.2 * 2.5 + 0.8 * -1.35 = 0.5 - 1.08 = -0.58
    assert path_reward(2.5, -1.35, 0.2) == pytest.approx(-0.58)
    np.testing.assert_allclose(path_reward(np.array([-2.0, 2.5]), np.array([0.0, -1.35]), 0.5), [-1.0, 0.575])


def test_eq22_total_reward() -> None:
    # r_total = H r_allo + sum r_path + r_capt = 16 * 0.47 + (-12.5) + 2 = 7.52 - 12.5 + 2 = -2.98
    assert total_reward(16, 0.47, -12.5, 2) == pytest.approx(-2.98)
    # H = 13, no captures: 13 * 0.47 - 12.5 = 6.11 - 12.5 = -6.39
    assert total_reward(13, 0.47, -12.5, 0) == pytest.approx(-6.39)
    # batched over worlds with their own H
    out = total_reward(np.array([16, 19]), np.array([0.5, 0.1]), np.array([-3.0, 1.0]), np.array([1, 0]))
    # 16 * 0.5 - 3 + 1 = 6; 19 * 0.1 + 1 + 0 = 2.9
    np.testing.assert_allclose(out, [6.0, 2.9])


def test_chain_from_distances() -> None:
    """One pursuer's whole eq. 9-13 chain from raw distances, and the allocation chain eqs. 41-45, 4."""
    # pursuer rho_c = 1.0 at d = 0.5 from its evader, obstacle at 0.55, neighbour at 0.6 (defaults)
    r_int = intrinsic_reward(0.5, 1.0, 3.0)                                # -0.5 + 3 = 2.5
    r_avo = avoidance_reward(obstacle_avoidance_reward(0.55, 0.2, 0.5, 0.4, 0.3),   # -0.8
                             neighbour_avoidance_reward(0.6, 0.2, 0.4, 0.3))        # -0.55
    assert path_reward(r_int, r_avo, 0.5) == pytest.approx(0.575)
    # two pursuers rho (0.6, 1.0) at distances (0.6, 1.0) from one evader with v_max 0.8:
    # q = (0.5, 0.5); both allocated: q-bar = 1 - 0.25 = 0.75; E = 0.6
    q = capture_probability(np.array([[0.6], [1.0]]), np.array([[0.6], [1.0]]))
    np.testing.assert_allclose(q, [[0.5], [0.5]])
    e_one = effectiveness(q, np.array([[True], [False]]), np.array([0.8]))      # 0.5 * 0.8 = 0.4
    e_two = effectiveness(q, np.array([[True], [True]]), np.array([0.8]))       # 0.75 * 0.8 = 0.6
    assert (e_one, e_two) == (pytest.approx(0.4), pytest.approx(0.6))
    r1 = local_allocation_reward(e_two, e_one)                                  # 0.2
    r2 = global_allocation_reward(e_two, 2)                                     # 0.3
    assert static_allocation_reward(r1, r2, 0.5) == pytest.approx(0.25)


def test_no_path_reward_toward_a_target_out_of_play() -> None:
    """Eqs. 9-13 in the lower env: p0 and p1 both chase e0; p1 captures it. The capture step still
    pays p0's r_int toward e0, later steps pay none (the observation shows no target any more),
    while eq. 9 on the frozen evader's position would keep paying -d / rho_c."""
    from swarm_gym.envs.lower import LowerCore
    from swarm_gym.scenario import ScenarioConfig

    cfg = ScenarioConfig(n_pursuers=2, n_evaders=2, n_obstacles=0, evader_vmax_range=(0.01, 0.01))
    core = LowerCore(cfg, 1, allocator=lambda eng: np.zeros((eng.n_worlds, 2), dtype=np.int64),
                     interaction_step=100)
    core.reset()
    eng = core.engine
    eng.p_pos[0] = [[-10.0, -8.0], [0.0, 0.0]]
    eng.e_pos[0] = [[0.3, 0.0], [15.0, 8.0]]          # e0 inside p1's capture radius (0.6 m)
    still = np.full((1, 2, 2), [-1.0, 0.0])           # zero speed (eq. 8)
    r, ev, _ = core.step(still)
    assert ev.new_captures[0, 0] and ev.captured_by[0, 0] == 1
    d0 = float(np.hypot(*(eng.e_pos[0, 0] - eng.p_pos[0, 0])))
    np.testing.assert_allclose(r[0, 0], cfg.w2 * (-d0 / cfg.capture_radii[0]))   # paid in the capture step
    assert core.observe()[0, 0, 2:4].tolist() == [0.0, 0.0]                   # e0 no longer shown
    for _ in range(3):
        r, _, _ = core.step(still)
        assert r[0, 0] == 0.0                          # no r_int toward the frozen e0, no r_avo here
        assert r[0, 1] == 0.0                          # p1 is frozen (rule 3)

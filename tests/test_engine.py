"""The batched world: dynamics (eq. 13_1), bounds and speed caps (eq. 0), moving obstacles, the
evaders' APF (eq. 38), capture rules 1-3, outcome rules 4-5, collision counting, seeding.

Hand-built states: reset an engine, then write its state arrays directly. Most hand-built tests
use very slow evaders (v_max 0.01 m/s, 2.5 mm per step) so their motion cannot change the result.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm_gym.engine import (
    BACKEND_ENV,
    EVADERS_WIN,
    ONGOING,
    PURSUERS_WIN,
    SwarmEngine,
    clip_speed,
    pairwise_distance,
)
from swarm_gym.evaders import apf_direction
from swarm_gym.scenario import ScenarioConfig, preset
from tests.backends import engine_backends


def _available_backends() -> list[str]:
    return engine_backends()


@pytest.fixture(autouse=True, params=_available_backends())
def backend(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> str:
    """Every test runs on each step implementation the engine offers (the rules must not differ)."""
    monkeypatch.setenv(BACKEND_ENV, request.param)
    return request.param


def slow_config(n_pursuers: int = 5, n_evaders: int = 4, n_obstacles: int = 0, evader_speed: float = 0.01,
                **kw: object) -> ScenarioConfig:
    """Capture radii 0.6, 0.7, 0.8, 0.9, 1.0 for pursuers 0..4; evaders nearly still."""
    return ScenarioConfig(n_pursuers=n_pursuers, n_evaders=n_evaders, n_obstacles=n_obstacles,
                          evader_vmax_range=(evader_speed, evader_speed), **kw)


def hand_built(cfg: ScenarioConfig, n_worlds: int = 1) -> SwarmEngine:
    """A reset engine with every pursuer parked far apart on the left and evaders far right."""
    eng = SwarmEngine(cfg, n_worlds=n_worlds, seed=0)
    eng.reset()
    i, j = cfg.n_pursuers, cfg.n_evaders
    eng.p_pos[:] = np.stack([np.full(i, -8.0), np.linspace(-9.0, 9.0, i)], axis=-1)
    eng.e_pos[:] = np.stack([np.full(j, 15.0), np.linspace(-9.0, 9.0, j)], axis=-1)
    if cfg.n_obstacles:
        eng.o_vel[:] = 0.0
        eng.o_schedule[:] = 0.0
        eng.o_pos[:] = np.stack([np.full(cfg.n_obstacles, 5.0), np.linspace(-8.0, 8.0, cfg.n_obstacles)], axis=-1)
    return eng


def still(eng: SwarmEngine) -> np.ndarray:
    return np.zeros((eng.n_worlds, eng.n_pursuers, 2))


def chase_nearest(eng: SwarmEngine) -> np.ndarray:
    """Each pursuer at full speed toward its nearest active evader (the scripted reference)."""
    d = eng.e_pos[:, None, :, :] - eng.p_pos[:, :, None, :]
    dist = np.where(eng.e_active[:, None, :], np.linalg.norm(d, axis=-1), np.inf)
    j = np.argmin(dist, axis=2)
    vec = np.take_along_axis(d, j[:, :, None, None], axis=2)[:, :, 0]
    n = np.linalg.norm(vec, axis=-1, keepdims=True)
    return vec / np.maximum(n, 1e-9) * eng.p_vmax[None, :, None]


# ------------------------------------------------------------------------------------------------
# reset
def test_reset_places_agents_in_start_bands() -> None:
    cfg = preset("V20-O8")
    eng = SwarmEngine(cfg, n_worlds=8, seed=1)
    eng.reset()
    for pos, cx in ((eng.p_pos, -12.0), (eng.e_pos, 18.0)):   # 4 m deep, 16 m wide bands
        assert np.all(np.abs(pos[..., 0] - cx) <= 2.0) and np.all(np.abs(pos[..., 1]) <= 8.0)
    lim = np.array([20.0, 10.0]) - 0.5
    assert np.all(np.abs(eng.o_pos) <= lim)
    speeds = np.linalg.norm(eng.o_vel, axis=-1)
    assert np.all((speeds >= 0.2) & (speeds <= 0.5))
    assert eng.p_active.all() and eng.e_active.all() and not eng.e_captured.any() and not eng.e_arrived.any()
    assert np.all(eng.captured_by == -1) and np.all(eng.t == 0) and np.all(eng.outcome == ONGOING)
    assert np.all(eng.collisions == 0)
    # worlds differ from each other
    assert not np.array_equal(eng.p_pos[0], eng.p_pos[1])


# ------------------------------------------------------------------------------------------------
# dynamics, bounds, speed caps
def test_first_order_dynamics_and_speed_caps() -> None:
    """eq. 13_1: p' = p + dt v; eq. 0: |v| <= v_max, larger commands are scaled down, not clipped per axis."""
    cfg = slow_config(n_pursuers=3, pursuer_vmax_range=(0.3, 0.7), n_ability_levels=3)  # v_max 0.3, 0.5, 0.7
    eng = hand_built(cfg)
    start = eng.p_pos.copy()
    cmd = np.array([[[3.0, 4.0],      # speed 5 > 0.3 -> 0.3 * (0.6, 0.8) = (0.18, 0.24)
                     [0.3, 0.0],      # speed 0.3 < 0.5 -> unchanged
                     [0.0, -0.7]]])   # exactly v_max -> unchanged
    eng.step(cmd)
    expected_v = np.array([[[0.18, 0.24], [0.3, 0.0], [0.0, -0.7]]])
    np.testing.assert_allclose(eng.p_vel, expected_v)
    np.testing.assert_allclose(eng.p_pos - start, 0.25 * expected_v)
    np.testing.assert_allclose(clip_speed(cmd, eng.p_vmax), expected_v)


def test_inactive_pursuers_do_not_move() -> None:
    eng = hand_built(slow_config())
    eng.p_active[0, [1, 3]] = False
    start = eng.p_pos.copy()
    cmd = np.full((1, 5, 2), 0.3)
    for _ in range(5):
        eng.step(cmd)
    np.testing.assert_array_equal(eng.p_pos[0, [1, 3]], start[0, [1, 3]])
    np.testing.assert_array_equal(eng.p_vel[0, [1, 3]], 0.0)
    np.testing.assert_allclose(eng.p_pos[0, [0, 2, 4]] - start[0, [0, 2, 4]], 5 * 0.25 * 0.3)


def test_positions_never_leave_the_arena() -> None:
    """eq. 0 under commands pushing every pursuer into a wall or corner for a long time."""
    cfg = preset("V10", n_obstacles=8, max_steps=400, pursuer_vmax_range=(2.0, 2.0))
    eng = SwarmEngine(cfg, n_worlds=4, seed=5)
    eng.reset()
    rng = np.random.default_rng(0)
    heading = rng.uniform(-np.pi, np.pi, size=(4, 10))
    cmd = 5.0 * np.stack([np.cos(heading), np.sin(heading)], axis=-1)
    hx, hy = 20.0, 10.0
    lim = np.array([hx, hy]) - cfg.obstacle_radius
    for _ in range(300):
        eng.step(cmd)
        for pos in (eng.p_pos, eng.e_pos):
            assert np.all(np.abs(pos[..., 0]) <= hx) and np.all(np.abs(pos[..., 1]) <= hy)
        assert np.all(np.abs(eng.o_pos) <= lim + 1e-12)
        assert np.all(np.linalg.norm(eng.p_vel, axis=-1) <= eng.p_vmax + 1e-12)
    # 300 steps at 2 m/s = 150 m (the episode cannot end before the evaders' first arrivals, after
    # 30 m at <= 1 m/s = 120 steps): every pursuer not frozen by a capture sits on a wall
    on_wall = (np.isclose(np.abs(eng.p_pos[..., 0]), hx) | np.isclose(np.abs(eng.p_pos[..., 1]), hy))
    assert np.all(on_wall | ~eng.p_active)
    assert on_wall.sum() >= 20


# ------------------------------------------------------------------------------------------------
# obstacles
def test_obstacles_reflect_at_walls() -> None:
    cfg = slow_config(n_obstacles=3)
    eng = hand_built(cfg)
    lim_x, lim_y = 20.0 - 0.5, 10.0 - 0.5
    eng.o_pos[0] = [[lim_x - 0.01, 0.0], [0.0, -lim_y + 0.02], [lim_x - 0.01, lim_y - 0.01]]
    eng.o_vel[0] = [[0.4, 0.0], [0.1, -0.4], [0.3, 0.4]]
    eng.step(still(eng))
    # obstacle 0: x = 19.49 + 0.1 = 19.59 -> reflected to 2 * 19.5 - 19.59 = 19.41, vx flips
    np.testing.assert_allclose(eng.o_pos[0, 0], [2 * lim_x - (lim_x + 0.09), 0.0])
    np.testing.assert_allclose(eng.o_vel[0, 0], [-0.4, 0.0])
    # obstacle 1: y = -9.48 - 0.1 = -9.58 -> -2 * 9.5 + 9.58 = -9.42, vy flips, vx kept
    np.testing.assert_allclose(eng.o_pos[0, 1], [0.025, -lim_y + 0.08])
    np.testing.assert_allclose(eng.o_vel[0, 1], [0.1, 0.4])
    # obstacle 2: the corner, both components flip
    np.testing.assert_allclose(eng.o_pos[0, 2], [lim_x - 0.065, lim_y - 0.09])
    np.testing.assert_allclose(eng.o_vel[0, 2], [-0.3, -0.4])
    # the speed is unchanged by a reflection
    np.testing.assert_allclose(np.linalg.norm(eng.o_vel[0], axis=-1), [0.4, math.hypot(0.1, 0.4), 0.5])


def test_obstacles_keep_moving_with_resampled_velocity() -> None:
    """Speed in [0.2, 0.5], constant within each 25-step interval, redrawn between intervals."""
    cfg = preset("V10", n_obstacles=8)
    eng = SwarmEngine(cfg, n_worlds=3, seed=2)
    eng.reset()
    speeds, positions = [], []
    for _ in range(100):
        eng.step(still(eng))
        speeds.append(np.linalg.norm(eng.o_vel, axis=-1))
        positions.append(eng.o_pos.copy())
    speeds, positions = np.array(speeds), np.array(positions)       # (T, B, K)
    assert np.all((speeds >= 0.2 - 1e-12) & (speeds <= 0.5 + 1e-12))
    # every obstacle moves every step by dt * speed (up to reflections, which keep the distance <=)
    step_len = np.linalg.norm(np.diff(positions, axis=0), axis=-1)
    assert np.all(step_len > 0.0) and np.all(step_len <= 0.25 * 0.5 + 1e-12)
    for k in range(4):                                              # intervals of steps 1-25, 26-50, ...
        block = speeds[25 * k:25 * (k + 1)]
        np.testing.assert_allclose(block, np.broadcast_to(block[0], block.shape), atol=1e-12)
        np.testing.assert_allclose(block[0], np.linalg.norm(eng.o_schedule[:, k], axis=-1))
    assert np.all(np.abs(speeds[25] - speeds[24]) > 0) and np.all(np.abs(speeds[50] - speeds[49]) > 0)


# ------------------------------------------------------------------------------------------------
# evaders: APF, eq. 38
def test_apf_direction_hand_built() -> None:
    target = np.array([-10.0, 0.0])
    e = np.array([[[0.0, 0.0]]])                                   # (B=1, J=1, 2)

    def direction(repulsors: list[list[float]], mask: list[bool] | None = None, target=target) -> np.ndarray:
        rep = np.array([repulsors], dtype=np.float64).reshape(1, -1, 2)
        m = np.ones((1, 1, rep.shape[1]), dtype=bool) if mask is None else np.array(mask).reshape(1, 1, -1)
        return apf_direction(e, target, rep, m, 2.0)[0, 0]

    # attraction only: unit vector to the target
    np.testing.assert_allclose(direction([[0.0, 5.0]]), [-1.0, 0.0])
    # repulsor at (0, 1): (p_j - p_w) / |.|^2 = (0, -1) / 1 -> v = (-1, -1) -> unit (-1, -1) / sqrt 2
    np.testing.assert_allclose(direction([[0.0, 1.0]]), np.array([-1.0, -1.0]) / math.sqrt(2))
    # repulsor at (0, 0.5): (0, -0.5) / 0.25 = (0, -2) -> v = (-1, -2) / sqrt 5: repulsion ~ 1 / distance
    np.testing.assert_allclose(direction([[0.0, 0.5]]), np.array([-1.0, -2.0]) / math.sqrt(5))
    # influence range 2 m: at 1.9 m the repulsion (0, -1/1.9) acts, at 2.1 m and at exactly 2 m it does not
    np.testing.assert_allclose(direction([[0.0, 1.9]]), np.array([-1.0, -1 / 1.9]) / math.hypot(1.0, 1 / 1.9))
    np.testing.assert_allclose(direction([[0.0, 2.1]]), [-1.0, 0.0])
    np.testing.assert_allclose(direction([[0.0, 2.0]]), [-1.0, 0.0])
    # repulsions add: (0, 0.5) gives (0, -2); (1, 0) gives (-1, 0); sum with attraction (-2, -2)
    np.testing.assert_allclose(direction([[0.0, 0.5], [1.0, 0.0]]), np.array([-1.0, -1.0]) / math.sqrt(2))
    # masked repulsors are ignored
    np.testing.assert_allclose(direction([[0.0, 0.5], [1.0, 0.0]], mask=[False, True]), [-1.0, 0.0])
    # attraction is a unit vector whatever the distance to the target
    np.testing.assert_allclose(direction([[0.0, 1.0]], target=np.array([-300.0, 0.0])),
                               np.array([-1.0, -1.0]) / math.sqrt(2))


def test_engine_evader_velocities_hand_built() -> None:
    """eq. 38 in the engine: active pursuers, other active evaders and obstacles repel; speed = v_max."""
    cfg = ScenarioConfig(n_pursuers=2, n_evaders=3, n_obstacles=2)   # e v_max 0.6, 0.7, 0.8; target (-18, 0)
    eng = SwarmEngine(cfg, n_worlds=1, seed=0)
    eng.reset()
    eng.e_pos[0] = [[0.0, 0.0], [1.0, 0.0], [0.0, 0.3]]
    eng.p_pos[0] = [[0.0, 1.0], [0.0, 1.5]]
    eng.o_pos[0] = [[0.0, -0.5], [0.5, -2.2]]     # o1 is sqrt(0.25 + 4.84) = 2.26 m from e0 and from e1: out of range
    eng.o_vel[0] = 0.0
    eng.p_active[0, 1] = False               # inactive pursuer: no repulsion
    eng.e_active[0, 2] = False               # captured evader: neither moves nor repels
    eng.e_captured[0, 2] = True
    eng.captured_by[0, 2] = 1
    v = eng.evader_velocities()[0]
    # evader 0 at (0, 0): attraction (-1, 0); p0 (0, 1): (0, -1) / 1; e1 (1, 0): (-1, 0) / 1;
    # o0 (0, -0.5): (0, 0.5) / 0.25 = (0, 2).  Sum: (-2, 1) -> 0.6 * (-2, 1) / sqrt 5
    np.testing.assert_allclose(v[0], 0.6 * np.array([-2.0, 1.0]) / math.sqrt(5))
    # evader 1 at (1, 0): attraction (-19, 0) / 19 = (-1, 0); e0: (1, 0) / 1; p0: (1, -1) / 2;
    # o0: (1, 0.5) / 1.25 = (0.8, 0.4).  Sum: (1.3, -0.1) -> 0.7 * (1.3, -0.1) / |(1.3, -0.1)|
    np.testing.assert_allclose(v[1], 0.7 * np.array([1.3, -0.1]) / math.hypot(1.3, -0.1))
    np.testing.assert_array_equal(v[2], 0.0)
    # one step moves them by dt * v (no wall, no capture: p0 is 1 m from e0, its rho_c is 0.6)
    start = eng.e_pos.copy()
    eng.step(still(eng))
    np.testing.assert_allclose(eng.e_pos[0, :2] - start[0, :2], 0.25 * v[:2])
    np.testing.assert_array_equal(eng.e_pos[0, 2], start[0, 2])
    assert not eng.e_captured[0, :2].any()


# ------------------------------------------------------------------------------------------------
# capture rules 1-3
def test_nearest_in_range_pursuer_takes_the_evader() -> None:
    """Three worlds: nearest of two in range; nearest by distance, not by the larger radius; a nearer
    pursuer out of its own range does not count."""
    eng = hand_built(slow_config(), n_worlds=3)
    # world 0: e0 at (0, 0); p0 (rho 0.6) at 0.5 m, p1 (rho 0.7) at 0.3 m -> p1
    eng.e_pos[0, 0] = [0.0, 0.0]
    eng.p_pos[0, 0], eng.p_pos[0, 1] = [0.5, 0.0], [0.0, -0.3]
    # world 1: p0 (rho 0.6) at 0.4 m, p4 (rho 1.0) at 0.9 m -> p0
    eng.e_pos[1, 0] = [0.0, 0.0]
    eng.p_pos[1, 0], eng.p_pos[1, 4] = [0.0, 0.4], [-0.9, 0.0]
    # world 2: p0 (rho 0.6) at 0.65 m (out of range), p4 (rho 1.0) at 0.9 m -> p4
    eng.e_pos[2, 0] = [0.0, 0.0]
    eng.p_pos[2, 0], eng.p_pos[2, 4] = [0.65, 0.0], [0.0, 0.9]
    ev = eng.step(still(eng))
    np.testing.assert_array_equal(ev.new_captures[:, 0], [True, True, True])
    assert not ev.new_captures[:, 1:].any()
    np.testing.assert_array_equal(ev.captured_by[:, 0], [1, 0, 4])
    np.testing.assert_array_equal(eng.captured_by[:, 0], [1, 0, 4])
    np.testing.assert_array_equal(eng.p_active, [[1, 0, 1, 1, 1], [0, 1, 1, 1, 1], [1, 1, 1, 1, 0]])
    np.testing.assert_array_equal(eng.e_active[:, 0], False)
    np.testing.assert_array_equal(eng.e_captured[:, 0], True)


def test_a_pursuer_captures_at_most_one() -> None:
    """Two evaders in range of one pursuer: it takes the nearer; the other is taken by another
    in-range pursuer if there is one (world 1), else it stays free (world 0) and stays free later."""
    eng = hand_built(slow_config(), n_worlds=2)
    for b in range(2):
        eng.p_pos[b, 0] = [0.0, 0.0]                          # rho 0.6
        eng.e_pos[b, 0], eng.e_pos[b, 1] = [0.2, 0.0], [-0.4, 0.0]
    eng.p_pos[1, 1] = [-0.9, 0.0]                              # rho 0.7, 0.5 m from e1 (p0 is nearer, 0.4 m)
    ev = eng.step(still(eng))
    np.testing.assert_array_equal(ev.new_captures[:, :2], [[True, False], [True, True]])
    np.testing.assert_array_equal(ev.captured_by[:, :2], [[0, -1], [0, 1]])
    np.testing.assert_array_equal(eng.p_active[:, :2], [[False, True], [False, False]])
    # world 0: the frozen p0 never captures again; e1 stays free next to it
    for _ in range(10):
        ev = eng.step(still(eng))
        assert not ev.new_captures[0].any()
    assert eng.e_active[0, 1] and not eng.e_captured[0, 1]
    assert np.linalg.norm(eng.e_pos[0, 1] - eng.p_pos[0, 0]) < 0.6


def test_capture_chain_over_several_rounds() -> None:
    """World 0: e0, e1, e2 all prefer p0 (rho 0.6); p0 takes e0, e1 falls to p1 (rho 0.7) in the next
    round, e2 (also in range of both) is left with nobody and stays free.

    World 1: an evader's own nearest pursuer has priority. e1 prefers p0, e2 prefers p1; p0 takes
    e0, p1 takes e2 (whose nearest it is) although e1 is nearer to p1, and e1 stays free.
    Evaders are still (v_max 1e-6 m/s) because some margins are a few cm."""
    eng = hand_built(slow_config(evader_speed=1e-6), n_worlds=2)
    eng.p_pos[:, 0], eng.p_pos[:, 1] = [0.0, 0.0], [0.0, 1.0]
    eng.e_pos[:, 0] = [0.1, 0.0]                     # p0 0.1
    eng.e_pos[:, 1] = [0.0, 0.45]                    # p0 0.45, p1 0.55
    eng.e_pos[0, 2] = [-0.3, 0.45]                   # p0 sqrt(0.09 + 0.2025) = 0.541, p1 sqrt(0.09 + 0.3025) = 0.626
    eng.e_pos[1, 2] = [-0.3, 0.51]                   # p0 sqrt(0.09 + 0.2601) = 0.592, p1 sqrt(0.09 + 0.2401) = 0.575
    ev = eng.step(still(eng))
    np.testing.assert_array_equal(ev.new_captures[:, :3], [[True, True, False], [True, False, True]])
    np.testing.assert_array_equal(ev.captured_by[:, :3], [[0, 1, -1], [0, -1, 1]])
    # a pursuer appears in no two captures, ever
    for b in range(2):
        taken = eng.captured_by[b][eng.e_captured[b]]
        assert len(np.unique(taken)) == len(taken) == 2


def test_frozen_agents_never_move_again() -> None:
    """Rule 3 over many steps with large commanded velocities, on realistic worlds (nearest chase)."""
    cfg = preset("V10", max_steps=300)
    eng = SwarmEngine(cfg, n_worlds=6, seed=11)
    eng.reset()
    rng = np.random.default_rng(4)
    n_frozen_seen = 0
    for _ in range(300):
        p_before, e_before = eng.p_pos.copy(), eng.e_pos.copy()
        p_frozen, e_frozen = ~eng.p_active.copy(), ~eng.e_active.copy()
        ongoing = eng.outcome == ONGOING
        cmd = chase_nearest(eng) * 3.0 + rng.normal(0.0, 2.0, size=(6, 10, 2))
        eng.step(cmd)
        assert np.array_equal(eng.p_pos[p_frozen], p_before[p_frozen])
        assert np.array_equal(eng.e_pos[e_frozen], e_before[e_frozen])
        assert not np.any(eng.p_vel[p_frozen]) and not np.any(eng.e_vel[e_frozen])
        # agents frozen by this very step already report zero velocity
        assert not np.any(eng.p_vel[~eng.p_active]) and not np.any(eng.e_vel[~eng.e_active])
        # frozen agents never come back
        assert not np.any(eng.p_active[p_frozen]) and not np.any(eng.e_active[e_frozen])
        # finished worlds stand still as a whole
        done = ~ongoing
        assert np.array_equal(eng.p_pos[done], p_before[done]) and np.array_equal(eng.e_pos[done], e_before[done])
        n_frozen_seen = max(n_frozen_seen, int(p_frozen.sum()))
        # bookkeeping: one frozen pursuer per capture, captors unique and frozen
        assert np.array_equal((~eng.p_active).sum(axis=1), eng.e_captured.sum(axis=1))
        assert not np.any(eng.e_captured & eng.e_arrived)
        assert np.array_equal(eng.e_active, ~(eng.e_captured | eng.e_arrived))
        for b in range(6):
            captors = eng.captured_by[b][eng.e_captured[b]]
            assert len(set(captors.tolist())) == len(captors) and not eng.p_active[b, captors].any()
            assert np.all(eng.captured_by[b][~eng.e_captured[b]] == -1)
    assert n_frozen_seen >= 5      # the rollout did exercise captures


# ------------------------------------------------------------------------------------------------
# outcome rules 4-5
def outcome_config(**kw: object) -> ScenarioConfig:
    return slow_config(n_pursuers=4, n_evaders=4, **kw)


def put_in_capture(eng: SwarmEngine, pairs: list[tuple[int, int]]) -> None:
    for i, j in pairs:
        eng.e_pos[0, j] = eng.p_pos[0, i] + [0.1, 0.0]


def put_on_target(eng: SwarmEngine, evaders: list[int]) -> None:
    for n, j in enumerate(evaders):
        eng.e_pos[0, j] = [-18.0 + 0.5, -0.5 + 0.3 * n]


def test_majority_capture_is_a_pursuer_win() -> None:
    eng = hand_built(outcome_config())
    put_in_capture(eng, [(0, 0), (1, 1)])                  # 2 of 4 = half: not yet
    ev = eng.step(still(eng))
    assert ev.new_captures[0].sum() == 2
    assert ev.outcome[0] == ONGOING and not ev.terminated[0] and not ev.truncated[0]
    put_in_capture(eng, [(2, 2)])                          # 3 of 4 > half
    ev = eng.step(still(eng))
    assert ev.outcome[0] == PURSUERS_WIN and eng.outcome[0] == PURSUERS_WIN
    assert ev.terminated[0] and not ev.truncated[0]
    # the episode is over: later steps change nothing and report no new termination
    state = eng.state_dict()
    ev = eng.step(np.full((1, 4, 2), 0.5))
    assert not ev.terminated[0] and not ev.truncated[0] and ev.outcome[0] == PURSUERS_WIN
    for key, value in state.items():
        if key not in ("p_vel", "e_vel"):
            assert np.array_equal(getattr(eng, key), value), key
    assert not eng.p_vel.any() and not eng.e_vel.any()         # nothing moves any more


def test_majority_arrival_is_an_evader_win() -> None:
    eng = hand_built(outcome_config())
    put_on_target(eng, [0, 1])                             # 2 of 4 arrive: half, not yet
    ev = eng.step(still(eng))
    np.testing.assert_array_equal(ev.new_arrivals[0], [True, True, False, False])
    assert ev.outcome[0] == ONGOING and not ev.terminated[0]
    assert not eng.e_active[0, :2].any() and eng.e_arrived[0, :2].all()
    put_on_target(eng, [3])
    ev = eng.step(still(eng))
    assert ev.outcome[0] == EVADERS_WIN and ev.terminated[0] and not ev.truncated[0]
    # arrived evaders are frozen on the target
    assert np.all(np.linalg.norm(eng.e_pos[0, [0, 1, 3]] - [-18.0, 0.0], axis=-1) < 2.0)


@pytest.mark.parametrize("n_arrived", [0, 1, 2])
def test_timeout_with_at_most_half_arrived_is_a_pursuer_win(n_arrived: int) -> None:
    eng = hand_built(outcome_config(max_steps=6))
    put_on_target(eng, list(range(n_arrived)))
    for step in range(1, 7):
        ev = eng.step(still(eng))
        assert eng.t[0] == step
        if step < 6:
            assert ev.outcome[0] == ONGOING and not ev.truncated[0] and not ev.terminated[0]
    assert eng.e_arrived[0].sum() == n_arrived
    assert ev.outcome[0] == PURSUERS_WIN and ev.terminated[0] and not ev.truncated[0]     # rule 5 decides at T_l


def test_equal_halves_captured_and_arrived_is_a_pursuer_win() -> None:
    """2 of 4 captured and 2 of 4 arrived: nobody is left, neither side has more than half; no
    evader majority reached the target, so the pursuers win (rule 4), before the time limit."""
    eng = hand_built(outcome_config())
    put_in_capture(eng, [(0, 0), (1, 1)])
    put_on_target(eng, [2, 3])
    ev = eng.step(still(eng))
    assert ev.new_captures[0].sum() == 2 and ev.new_arrivals[0].sum() == 2
    assert ev.outcome[0] == PURSUERS_WIN and ev.terminated[0] and not ev.truncated[0]


def test_decision_on_the_last_step_is_termination() -> None:
    eng = hand_built(outcome_config(max_steps=3))
    eng.step(still(eng))
    eng.step(still(eng))
    put_on_target(eng, [0, 1, 2])
    ev = eng.step(still(eng))
    assert ev.outcome[0] == EVADERS_WIN and ev.terminated[0] and not ev.truncated[0]


def test_worlds_end_independently() -> None:
    eng = hand_built(outcome_config(max_steps=50), n_worlds=3)
    for i, j in [(0, 0), (1, 1), (2, 2)]:
        eng.e_pos[1, j] = eng.p_pos[1, i] + [0.1, 0.0]     # world 1: pursuers win
    for n, j in enumerate([0, 1, 2]):
        eng.e_pos[2, j] = [-17.5, -0.5 + 0.3 * n]          # world 2: evaders win
    ev = eng.step(still(eng))
    np.testing.assert_array_equal(ev.outcome, [ONGOING, PURSUERS_WIN, EVADERS_WIN])
    np.testing.assert_array_equal(ev.terminated, [False, True, True])
    before = eng.p_pos[0].copy()
    eng.step(np.full((3, 4, 2), 0.4))
    assert not np.array_equal(eng.p_pos[0], before)        # world 0 goes on
    np.testing.assert_array_equal(eng.t, [2, 1, 1])
    eng.reset(worlds=[1])                                  # only world 1 restarts
    np.testing.assert_array_equal(eng.outcome, [ONGOING, ONGOING, EVADERS_WIN])
    np.testing.assert_array_equal(eng.t, [2, 0, 1])
    assert eng.p_active[1].all() and eng.e_active[1].all()


# ------------------------------------------------------------------------------------------------
# collisions
def test_collision_counting_hand_built() -> None:
    cfg = slow_config(n_pursuers=7, n_evaders=2, n_obstacles=2)   # rho_u 0.2, rho_o 0.5
    eng = hand_built(cfg)
    eng.p_pos[0] = [[0.0, 0.0],       # p0-p1 0.3 m < 2 rho_u = 0.4: one contact for the pair
                    [0.3, 0.0],
                    [5.0, 0.0],       # p2-o0 0.6 m < rho_u + rho_o = 0.7: one contact
                    [-5.0, 0.0],      # p3-o1 0.75 m > 0.7: none
                    [-10.0, 5.0],     # p4-p5 0.45 m > 0.4: none
                    [-10.45, 5.0],
                    [0.15, 0.1]]      # p6 overlaps p0 and p1 but is frozen: counts for nobody
    eng.o_pos[0] = [[5.6, 0.0], [-5.0, 0.75]]
    eng.p_active[0, 6] = False
    expected = np.array([1, 1, 1, 0, 0, 0, 0])
    np.testing.assert_array_equal(eng.count_collisions()[0], expected)   # touching now, per pursuer
    # the first step counts each contact once: the p0-p1 pair once (not once per pursuer), p2-o0 once
    ev = eng.step(still(eng))
    np.testing.assert_array_equal(ev.pursuer_collisions[0], expected)
    assert ev.new_collisions[0] == 2 and eng.collisions[0] == 2
    # nothing moves (pursuers still, obstacles stopped): a contact that lasts counts no more
    for _ in range(3):
        ev = eng.step(still(eng))
        np.testing.assert_array_equal(ev.pursuer_collisions[0], 0)
        assert ev.new_collisions[0] == 0 and eng.collisions[0] == 2
    # p1 leaves p0 and comes back: a new contact
    eng.p_pos[0, 1] = [0.6, 0.0]
    eng.step(still(eng))
    assert eng.collisions[0] == 2
    eng.p_pos[0, 1] = [0.3, 0.0]
    ev = eng.step(still(eng))
    np.testing.assert_array_equal(ev.pursuer_collisions[0], [1, 1, 0, 0, 0, 0, 0])
    assert eng.collisions[0] == 3
    # pursuer-pursuer and pursuer-obstacle contacts add for one pursuer: move o0 onto p0 and p1
    eng.o_pos[0, 0] = [0.0, 0.5]      # p0-o0 0.5 m < 0.7; p1-o0 0.583 m < 0.7; p2 leaves o0
    np.testing.assert_array_equal(eng.count_collisions()[0], [2, 2, 0, 0, 0, 0, 0])
    ev = eng.step(still(eng))
    np.testing.assert_array_equal(ev.pursuer_collisions[0], [1, 1, 0, 0, 0, 0, 0])
    assert ev.new_collisions[0] == 2 and eng.collisions[0] == 5


def test_simultaneous_captures_are_a_maximum_matching() -> None:
    """p0 can capture e0 and e1 (e0 nearer), p1 only e0. The nearest-first greedy gives p0 e0 and
    leaves e1 out; the maximum matching captures both: p0 takes e1, p1 takes e0 (rule 3 holds)."""
    cfg = slow_config(n_pursuers=3, n_evaders=3, n_obstacles=0)
    eng = hand_built(cfg)                       # rho_c 0.6, 0.8, 1.0 by level
    eng.p_pos[0] = [[0.0, 0.0], [-1.0, 0.0], [-10.0, -8.0]]
    eng.e_pos[0] = [[-0.3, 0.0],                # p0 0.3 m, p1 0.7 m (< 0.8): both in range
                    [0.5, 0.0],                 # p0 0.5 m (< 0.6), p1 1.5 m: only p0
                    [10.0, 8.0]]                # far from everyone
    ev = eng.step(still(eng))
    np.testing.assert_array_equal(ev.new_captures[0], [True, True, False])
    assert ev.captured_by[0, 0] == 1 and ev.captured_by[0, 1] == 0
    np.testing.assert_array_equal(eng.p_active[0], [False, False, True])
    # without the conflict the nearest pursuer still takes its evader
    eng2 = hand_built(cfg)
    eng2.p_pos[0] = [[0.0, 0.0], [-1.0, 0.0], [-10.0, -8.0]]
    eng2.e_pos[0] = [[-0.3, 0.0], [10.0, 0.0], [10.0, 8.0]]
    ev2 = eng2.step(still(eng2))
    assert ev2.captured_by[0, 0] == 0 and ev2.new_captures[0].sum() == 1


def test_augment_matching_reaches_maximum_cardinality() -> None:
    """Random bipartite graphs: the augmented matching is a valid matching as large as the
    maximum (checked by brute force over permutations on small graphs)."""
    import itertools

    from swarm_gym.geometry import augment_matching

    rng = np.random.default_rng(0)
    for _ in range(200):
        n_i, n_j = (int(n) for n in rng.integers(1, 5, size=2))
        elig = rng.random((n_i, n_j)) < 0.45
        captor = np.full(n_j, -1, dtype=np.int64)
        target = np.full(n_i, -1, dtype=np.int64)
        for j in range(n_j):                    # a greedy start: first free eligible pursuer
            free = [i for i in range(n_i) if elig[i, j] and target[i] < 0]
            if free and rng.random() < 0.7:
                captor[j], target[free[0]] = free[0], j
        augment_matching(elig, captor, target)
        matched = np.nonzero(captor >= 0)[0]
        assert all(elig[captor[j], j] and target[captor[j]] == j for j in matched)
        assert len(set(captor[matched].tolist())) == len(matched)          # rule 3
        best = max(sum(1 for i, j in zip(perm, range(n_j), strict=True) if i is not None and elig[i, j])
                   for perm in itertools.permutations(list(range(n_i)) + [None] * n_j, n_j))
        assert len(matched) == best


def test_starts_keep_their_spacing() -> None:
    """No two agents of a side start closer than start_spacing (> 2 rho_u: no contact at t = 0),
    also in the densest preset, and the engine counts no collision before anyone moves."""
    for name in ("V10", "V35", "V35-O8"):
        cfg = preset(name)
        eng = SwarmEngine(cfg, n_worlds=64, seed=3)
        eng.reset()
        for pos in (eng.p_pos, eng.e_pos):
            d = pairwise_distance(pos, pos)
            d[:, np.arange(pos.shape[1]), np.arange(pos.shape[1])] = np.inf
            assert d.min() >= cfg.start_spacing > 2 * cfg.agent_radius
        assert not eng.count_collisions().any()
    with pytest.raises(ValueError, match="start_spacing"):
        preset("V35", start_spacing=1.5)


# ------------------------------------------------------------------------------------------------
# seeding and batching
def rollout(eng: SwarmEngine, n_steps: int, seed: int, reset_world: int | None = None) -> list[dict]:
    """States after each step under random commands from ``seed``; optionally reset one world mid-way."""
    rng = np.random.default_rng(seed)
    out = []
    for t in range(n_steps):
        cmd = chase_nearest(eng) + rng.normal(0.0, 0.5, size=(eng.n_worlds, eng.n_pursuers, 2))
        eng.step(cmd)
        if reset_world is not None and t == n_steps // 2:
            eng.reset(worlds=[reset_world])
        out.append(eng.state_dict())
    return out


def test_same_seed_gives_bit_identical_trajectories() -> None:
    cfg = preset("V10", n_obstacles=8, max_steps=120)
    runs = []
    for _ in range(2):
        eng = SwarmEngine(cfg, n_worlds=3, seed=123)
        eng.reset()
        runs.append([eng.state_dict()] + rollout(eng, 120, seed=9, reset_world=1))
    for s1, s2 in zip(*runs, strict=True):
        for key in s1:
            assert np.array_equal(s1[key], s2[key]), key
    other = SwarmEngine(cfg, n_worlds=3, seed=124)
    other.reset()
    assert not np.array_equal(other.p_pos, runs[0][0]["p_pos"])


def test_batch_world_equals_single_engine_with_same_seed() -> None:
    cfg = preset("V10", n_obstacles=8, max_steps=80)
    seeds = [7, 1234, 99]
    batch = SwarmEngine(cfg, n_worlds=3)
    batch.seed(seeds)
    batch.reset()
    rng = np.random.default_rng(0)
    singles = []
    for s in seeds:
        e = SwarmEngine(cfg, n_worlds=1)
        e.seed([s])
        e.reset()
        singles.append(e)
    for b, e in enumerate(singles):
        assert np.array_equal(batch.p_pos[b], e.p_pos[0]) and np.array_equal(batch.o_schedule[b], e.o_schedule[0])
    happened = 0
    for t in range(120):       # past the time limit of 80, with an auto-reset of finished worlds
        cmd = chase_nearest(batch) + rng.normal(0.0, 0.5, size=(3, 10, 2))
        ev = batch.step(cmd)
        happened += int(ev.new_collisions.sum() + ev.new_captures.sum())
        evs = [e.step(cmd[b:b + 1]) for b, e in enumerate(singles)]
        for b, (e, ev_b) in enumerate(zip(singles, evs, strict=True)):
            for key, value in e.state_dict().items():
                assert np.array_equal(getattr(batch, key)[b], value[0]), (t, b, key)
            for field in ("new_captures", "captured_by", "new_arrivals", "pursuer_collisions", "new_collisions",
                          "terminated", "truncated", "outcome"):
                assert np.array_equal(getattr(ev, field)[b], getattr(ev_b, field)[0]), (t, b, field)
        done = np.nonzero(ev.terminated | ev.truncated)[0]
        if done.size:
            batch.reset(worlds=done)
            for b in done:
                singles[b].reset()
    assert happened > 0


def test_seed_list_must_match_worlds() -> None:
    eng = SwarmEngine(preset("V10"), n_worlds=3)
    with pytest.raises(ValueError, match="n_worlds"):
        eng.seed([1, 2])


@pytest.mark.parametrize("n_worlds", [0, -1, 1.5, True, "2"])
def test_bad_n_worlds(n_worlds: object) -> None:
    with pytest.raises(ValueError, match="n_worlds"):
        SwarmEngine(preset("V10"), n_worlds=n_worlds)  # type: ignore[arg-type]


# ------------------------------------------------------------------------------------------------
# bad input to step
@pytest.mark.parametrize("shape", [(2, 10), (2, 10, 3), (1, 10, 2), (3, 10, 2), (2, 9, 2), (2, 10, 2, 1), ()])
def test_step_rejects_wrong_shape(shape: tuple[int, ...]) -> None:
    eng = SwarmEngine(preset("V10"), n_worlds=2, seed=0)
    eng.reset()
    state = eng.state_dict()
    with pytest.raises(ValueError, match=r"pursuer_velocity must have shape \(2, 10, 2\)"):
        eng.step(np.zeros(shape))
    for key, value in state.items():               # nothing changed
        assert np.array_equal(getattr(eng, key), value), key


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_step_rejects_nan_and_inf(bad: float) -> None:
    eng = SwarmEngine(preset("V10"), n_worlds=2, seed=0)
    eng.reset()
    state = eng.state_dict()
    cmd = np.zeros((2, 10, 2))
    cmd[1, 7, 0] = bad
    with pytest.raises(ValueError, match="NaN or inf"):
        eng.step(cmd)
    for key, value in state.items():
        assert np.array_equal(getattr(eng, key), value), key


@pytest.mark.parametrize("backend", ["numpy"], indirect=True)
def test_backends_give_bit_identical_trajectories(backend: str) -> None:
    """The compiled step and the numpy step follow the same floating-point path (engine docstring)."""
    if "numba" not in _available_backends():
        pytest.skip("numba is not installed")
    cfg = preset("V15", n_obstacles=8, max_steps=150)
    engines = [SwarmEngine(cfg, n_worlds=4, seed=31, backend=name) for name in ("numpy", "numba")]
    assert [e.backend for e in engines] == ["numpy", "numba"]
    runs = []
    for eng in engines:
        eng.reset()
        runs.append(rollout(eng, 150, seed=5))
    for t, (s1, s2) in enumerate(zip(*runs, strict=True)):
        for key in s1:
            assert np.array_equal(s1[key], s2[key]), (t, key)
    assert runs[0][-1]["e_captured"].any()


def test_paused_worlds_keep_their_state_and_the_others_match() -> None:
    """engine.step(v, worlds=mask): masked-out worlds keep every state array to the bit (time,
    velocities and contacts too) and report no events; the stepped worlds follow the trajectory
    they follow in an engine that steps them alone."""
    cfg = preset("V10", n_obstacles=8)
    seeds = [5, 6, 7, 8]
    eng = SwarmEngine(cfg, n_worlds=4)
    eng.seed(seeds)
    eng.reset()
    alone = SwarmEngine(cfg, n_worlds=2)
    alone.seed([seeds[0], seeds[2]])
    alone.reset()
    rng = np.random.default_rng(1)
    mask = np.array([True, False, True, False])
    for step in range(150):
        v = chase_nearest(eng) + rng.normal(0.0, 0.3, size=(4, 10, 2))
        if step % 40 == 39:                       # now and then the paused worlds move once
            eng.step(v, worlds=~mask)
        before = {k: val[~mask] for k, val in eng.state_dict().items()}
        ev = eng.step(v, worlds=mask)
        ev_alone = alone.step(v[mask])
        for k, val in eng.state_dict().items():
            np.testing.assert_array_equal(val[~mask], before[k], err_msg=f"paused {k} at {step}")
        for k in ("new_captures", "new_arrivals", "pursuer_collisions", "new_collisions", "terminated",
                  "truncated"):
            assert not getattr(ev, k)[~mask].any(), k
            np.testing.assert_array_equal(getattr(ev, k)[mask], getattr(ev_alone, k))
        if step % 40 != 39:
            for k, val in alone.state_dict().items():
                np.testing.assert_array_equal(eng.state_dict()[k][mask], val, err_msg=f"stepped {k} at {step}")
    with pytest.raises(ValueError, match="worlds"):
        eng.step(np.zeros((4, 10, 2)), worlds=np.array([1, 0, 1, 0]))

"""The scripted baselines of Sec. V-B (agents/baselines): each one's promised behaviour on hand-built
states, the shared solver and geometry, the engine-policy interface and input checks.

Hand-built states: reset an engine, then write its state arrays directly (as tests/test_engine.py).
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from agents.baselines.common import capture_time, max_weight_assignment
from swarm_gym.engine import SwarmEngine
from swarm_gym.scenario import ScenarioConfig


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


@pytest.mark.parametrize("make", [
    lambda: max_weight_assignment(np.ones((1, 2, 2)), np.ones((1, 2, 3), dtype=bool)),
    lambda: max_weight_assignment(-np.ones((1, 2, 2)), np.ones((1, 2, 2), dtype=bool)),
])
def test_bad_input_raises(make: object) -> None:
    with pytest.raises(ValueError):
        make()

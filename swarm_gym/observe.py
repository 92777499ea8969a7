"""Observations of both layers, computed from the engine's state arrays (vectorized over worlds).

Lower layer (eq. 7): per pursuer ``z = (p_i, p_j, p_i^n, p_k, v_i, v_j, v_i^n, v_k)``, eight 2-D
vectors. We give ``p_i`` scaled to [-1, 1] by the arena and the other positions relative to the
pursuer (divided by ``POS_SCALE``), velocities in m/s. Missing entities (no allocated target, no
active neighbour, no obstacle) and inactive pursuers give zeros.

Upper layer (eqs. 2-3): one feature row per candidate evader for the pursuer being allocated,
the state (allocation so far, pursuer i's p, v, rho_c, v_max) repeated on every row beside the
action features (evader j's p, v, v_max) and what the allocation looks like from j.
"""

from __future__ import annotations

import numpy as np

from swarm_gym.engine import SwarmEngine, pairwise_distance
from swarm_gym.rewards import capture_probability, joint_capture_probability

POS_SCALE = 10.0
LOWER_OBS_DIM = 16
LOWER_ABILITY_DIM = 2
ALLOC_FEATURES = (
    "p_i_x", "p_i_y", "v_i_x", "v_i_y", "rho_c_i", "vmax_i",
    "p_j_x", "p_j_y", "v_j_x", "v_j_y", "vmax_j",
    "rel_x", "rel_y", "dist", "q_ij", "qbar_j", "count_j", "gain_ij", "progress",
)
ALLOC_FEATURE_DIM = len(ALLOC_FEATURES)


def _take(arr: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """arr (B, N, D) gathered at idx (B, M) -> (B, M, D); idx < 0 gives zeros."""
    safe = np.maximum(idx, 0)
    out = np.take_along_axis(arr, safe[..., None], axis=1)
    return out * (idx >= 0)[..., None]


def nearest_index(dist: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Index of the nearest valid column per row, -1 where none: dist/valid (B, N, M) -> (B, N)."""
    dd = np.where(valid, dist, np.inf)
    idx = np.argmin(dd, axis=-1)
    return np.where(np.isfinite(np.min(dd, axis=-1)) if dd.shape[-1] else False, idx, -1)


def nearest_neighbour(engine: SwarmEngine) -> tuple[np.ndarray, np.ndarray]:
    """Nearest active other pursuer of each pursuer: (index (B, I) or -1, distance (B, I), inf if none)."""
    d = pairwise_distance(engine.p_pos, engine.p_pos)
    valid = engine.p_active[:, None, :] & ~np.eye(engine.n_pursuers, dtype=bool)[None]
    idx = nearest_index(d, valid)
    dist = np.where(idx >= 0, np.take_along_axis(d, np.maximum(idx, 0)[..., None], axis=2)[..., 0], np.inf)
    return idx, dist


def nearest_obstacle(engine: SwarmEngine) -> tuple[np.ndarray, np.ndarray]:
    """Nearest obstacle of each pursuer: (index (B, I) or -1, centre distance (B, I), inf if none)."""
    b, i = engine.n_worlds, engine.n_pursuers
    if engine.n_obstacles == 0:
        return np.full((b, i), -1), np.full((b, i), np.inf)
    d = pairwise_distance(engine.p_pos, engine.o_pos)
    idx = np.argmin(d, axis=2)
    return idx, np.take_along_axis(d, idx[..., None], axis=2)[..., 0]


def lower_observation(engine: SwarmEngine, allocation: np.ndarray, ability: bool = False,
                      nn_idx: np.ndarray | None = None, no_idx: np.ndarray | None = None) -> np.ndarray:
    """Eq. 7 for every pursuer of every world, float32 (B, I, 16) (or (B, I, 18) with ``ability``:
    rho_c and v_max appended, for actors shared across ability levels).

    :param allocation: (B, I) int, each pursuer's allocated evader (-1: none).
    """
    if nn_idx is None:
        nn_idx, _ = nearest_neighbour(engine)
    if no_idx is None:
        no_idx, _ = nearest_obstacle(engine)
    alloc = np.where(allocation >= 0, allocation, -1)
    has_target = (alloc >= 0) & np.take_along_axis(engine.e_active, np.maximum(alloc, 0), axis=1)
    alloc = np.where(has_target, alloc, -1)
    p = engine.p_pos
    rel = lambda x, idx: (_take(x, idx) - p) * (idx >= 0)[..., None] / POS_SCALE  # noqa: E731
    parts = [
        p / engine.half_extent,
        rel(engine.e_pos, alloc),
        rel(engine.p_pos, nn_idx),
        rel(engine.o_pos, no_idx) if engine.n_obstacles else np.zeros_like(p),
        engine.p_vel,
        _take(engine.e_vel, alloc),
        _take(engine.p_vel, nn_idx),
        _take(engine.o_vel, no_idx) if engine.n_obstacles else np.zeros_like(p),
    ]
    if ability:
        ab = np.stack([engine.capture_radius, engine.p_vmax], axis=-1)
        parts.append(np.broadcast_to(ab, p.shape[:2] + (2,)))
    obs = np.concatenate(parts, axis=-1) * engine.p_active[..., None]
    return obs.astype(np.float32)


def capture_matrix(engine: SwarmEngine) -> np.ndarray:
    """q_ij of eq. 41 for every world, (B, I, J)."""
    d = pairwise_distance(engine.p_pos, engine.e_pos)
    return capture_probability(engine.capture_radius[None, :, None], d)


def alloc_features(engine: SwarmEngine, pursuer: np.ndarray, allocation: np.ndarray,
                   q: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Upper-layer candidate rows (eqs. 2-3) for the pursuer being allocated in each world.

    :param pursuer: (B,) int, index of the pursuer to allocate.
    :param allocation: (B, I, J) bool, allocation so far.
    :param q: optional precomputed (B, I, J) capture probabilities.
    :return: (features (B, J, ALLOC_FEATURE_DIM) float32, mask (B, J) int8 of active evaders).
    """
    if q is None:
        q = capture_matrix(engine)
    b_idx = np.arange(engine.n_worlds)
    n_j = engine.n_evaders
    p_i = engine.p_pos[b_idx, pursuer]                                    # (B, 2)
    v_i = engine.p_vel[b_idx, pursuer]
    rho = engine.capture_radius[pursuer]
    vmax_i = engine.p_vmax[pursuer]
    rel = engine.e_pos - p_i[:, None, :]
    dist = np.sqrt(np.sum(rel * rel, axis=-1))
    q_i = q[b_idx, pursuer]                                               # (B, J)
    qbar = joint_capture_probability(q, allocation)                       # (B, J)
    count = allocation.sum(axis=1) / engine.n_pursuers
    gain = (1.0 - qbar) * q_i * engine.e_vmax[None]
    progress = allocation.any(axis=2).sum(axis=1) / engine.n_pursuers
    rep = lambda x: np.broadcast_to(x[:, None], (engine.n_worlds, n_j) + x.shape[1:])  # noqa: E731
    cols = [
        rep(p_i / engine.half_extent), rep(v_i), rep(rho)[..., None], rep(vmax_i)[..., None],
        engine.e_pos / engine.half_extent, engine.e_vel, np.broadcast_to(engine.e_vmax, (engine.n_worlds, n_j))[..., None],
        rel / POS_SCALE, (dist / POS_SCALE)[..., None], q_i[..., None], qbar[..., None], count[..., None],
        gain[..., None], rep(progress)[..., None],
    ]
    feats = np.concatenate([np.asarray(x, dtype=np.float64) for x in cols], axis=-1)
    mask = engine.e_active.astype(np.int8)
    return (feats * mask[..., None]).astype(np.float32), mask

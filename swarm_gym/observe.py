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

import functools
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from swarm_gym.engine import SwarmEngine
from swarm_gym.geometry import pairwise_distance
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
    out = arr[np.arange(arr.shape[0])[:, None], safe]
    return out * (idx >= 0)[..., None]


_NOT_SELF: dict[int, np.ndarray] = {}


def _not_self(n: int) -> np.ndarray:
    """(1, n, n) bool, False on the diagonal (cached per n)."""
    m = _NOT_SELF.get(n)
    if m is None:
        m = _NOT_SELF[n] = ~np.eye(n, dtype=bool)[None]
    return m


def nearest_index(dist: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Index of the nearest valid column per row, -1 where none: dist/valid (B, N, M) -> (B, N)."""
    dd = np.where(valid, dist, np.inf)
    idx = np.argmin(dd, axis=-1)
    return np.where(np.isfinite(np.min(dd, axis=-1)) if dd.shape[-1] else False, idx, -1)


def nearest_neighbour(engine: SwarmEngine) -> tuple[np.ndarray, np.ndarray]:
    """Nearest active other pursuer of each pursuer: (index (B, I) or -1, distance (B, I), inf if none)."""
    d = pairwise_distance(engine.p_pos, engine.p_pos)
    dd = np.where(engine.p_active[:, None, :] & _not_self(engine.n_pursuers), d, np.inf)
    idx = np.argmin(dd, axis=-1)
    dist = np.min(dd, axis=-1)                      # d at idx where a neighbour exists, inf where none
    return np.where(np.isfinite(dist), idx, -1), dist


def nearest_obstacle(engine: SwarmEngine) -> tuple[np.ndarray, np.ndarray]:
    """Nearest obstacle of each pursuer: (index (B, I) or -1, centre distance (B, I), inf if none)."""
    b, i = engine.n_worlds, engine.n_pursuers
    if engine.n_obstacles == 0:
        return np.full((b, i), -1), np.full((b, i), np.inf)
    d = pairwise_distance(engine.p_pos, engine.o_pos)
    return np.argmin(d, axis=2), np.min(d, axis=2)


def _numba_kernel(build: Callable[[Callable[..., Any]], object]) -> Callable[[], object | None]:
    """A lazy accessor for a compiled kernel: the first call compiles ``build(njit)``, later calls
    reuse it; None when numba does not import (the numpy path is then the one that runs)."""

    @functools.cache
    def get() -> object | None:
        try:
            from numba import njit
        except ImportError:
            return None
        return build(njit)

    get.__doc__ = build.__doc__
    return get


@_numba_kernel
def _lower_kernel(njit: Callable[..., Any]) -> object:
    """The compiled eq.-7 builder (numba, ``cache=True``), None when numba does not import.

    Per pursuer it runs the numpy path's operations in the same order (distances as
    ``sqrt(dx * dx + dy * dy)``, first index of the minimum, ``((x * m) - p) * m / POS_SCALE``,
    the product with ``p_active`` in float64, then float32), so both give the same bytes.
    """

    @njit(cache=True)
    def kernel(p_pos, p_vel, e_pos, e_vel, o_pos, o_vel, p_active, e_active, alloc, half, cap, vmax,
               nn_in, no_in, use_nn, use_no, out):  # pragma: no cover - compiled
        n_b, n_i = p_pos.shape[0], p_pos.shape[1]
        n_k = o_pos.shape[1]
        ability = out.shape[2] > 16
        for b in range(n_b):
            for i in range(n_i):
                px, py = p_pos[b, i, 0], p_pos[b, i, 1]
                if use_nn:
                    nn = nn_in[b, i]
                else:
                    nn, best = 0, np.inf
                    for k in range(n_i):
                        dx = px - p_pos[b, k, 0]
                        dy = py - p_pos[b, k, 1]
                        dd = math.sqrt(dx * dx + dy * dy) if (p_active[b, k] and k != i) else np.inf
                        if dd < best:
                            nn, best = k, dd
                    if not math.isfinite(best):
                        nn = -1
                if n_k == 0:
                    no = -1
                elif use_no:
                    no = no_in[b, i]
                else:
                    no, best = 0, np.inf
                    for k in range(n_k):
                        dx = px - o_pos[b, k, 0]
                        dy = py - o_pos[b, k, 1]
                        dd = math.sqrt(dx * dx + dy * dy)
                        if dd < best or k == 0:
                            no, best = k, dd
                act = 1.0 if p_active[b, i] else 0.0
                a = alloc[b, i]
                sa = a if a > 0 else 0
                m = 1.0 if (a >= 0 and e_active[b, sa]) else 0.0
                sn = nn if nn > 0 else 0
                mn = 1.0 if nn >= 0 else 0.0
                so = no if no > 0 else 0
                mo = 1.0 if no >= 0 else 0.0
                row = out[b, i]
                for c in range(2):
                    pc = p_pos[b, i, c]
                    row[c] = (pc / half[c]) * act
                    row[2 + c] = (((e_pos[b, sa, c] * m) - pc) * m / 10.0) * act
                    row[4 + c] = (((p_pos[b, sn, c] * mn) - pc) * mn / 10.0) * act
                    row[8 + c] = p_vel[b, i, c] * act
                    row[10 + c] = (e_vel[b, sa, c] * m) * act
                    row[12 + c] = (p_vel[b, sn, c] * mn) * act
                    if n_k:
                        row[6 + c] = (((o_pos[b, so, c] * mo) - pc) * mo / 10.0) * act
                        row[14 + c] = (o_vel[b, so, c] * mo) * act
                    else:
                        row[6 + c] = 0.0 * act
                        row[14 + c] = 0.0 * act
                if ability:
                    row[16] = cap[i] * act
                    row[17] = vmax[i] * act

    return kernel


_NO_INDEX = np.zeros((0, 0), dtype=np.int64)
_NO_QBAR = np.zeros((0, 0))


@_numba_kernel
def _alloc_kernel(njit: Callable[..., Any]) -> object:
    """The compiled candidate-row builder of :func:`alloc_features` (numba), None without numba.

    The numpy path's float64 expressions in the same order (eq. 42's product in pursuer order,
    ``((1 - qbar) * q_ij) * v_max,j``, the product with the mask, then float32): the same bytes."""

    @njit(cache=True)
    def kernel(p_pos, p_vel, e_pos, e_vel, e_active, half, cap, p_vmax, e_vmax, pursuer, allocation, q,
               qbar_in, use_qbar, out):  # pragma: no cover - compiled
        n_b, n_i, n_j = allocation.shape[0], allocation.shape[1], allocation.shape[2]
        for b in range(n_b):
            i0 = pursuer[b]
            px, py = p_pos[b, i0, 0], p_pos[b, i0, 1]
            allocated = 0
            for i in range(n_i):
                for j in range(n_j):
                    if allocation[b, i, j]:
                        allocated += 1
                        break
            progress = allocated / n_i
            for j in range(n_j):
                if use_qbar:
                    qbar = qbar_in[b, j]
                else:
                    miss = 1.0
                    for i in range(n_i):
                        if allocation[b, i, j]:
                            miss = miss * (1.0 - q[b, i, j])
                    qbar = 1.0 - miss
                count = 0
                for i in range(n_i):
                    if allocation[b, i, j]:
                        count += 1
                m = 1.0 if e_active[b, j] else 0.0
                rx, ry = e_pos[b, j, 0] - px, e_pos[b, j, 1] - py
                qi = q[b, i0, j]
                row = out[b, j]
                row[0] = (px / half[0]) * m
                row[1] = (py / half[1]) * m
                row[2] = p_vel[b, i0, 0] * m
                row[3] = p_vel[b, i0, 1] * m
                row[4] = cap[i0] * m
                row[5] = p_vmax[i0] * m
                row[6] = (e_pos[b, j, 0] / half[0]) * m
                row[7] = (e_pos[b, j, 1] / half[1]) * m
                row[8] = e_vel[b, j, 0] * m
                row[9] = e_vel[b, j, 1] * m
                row[10] = e_vmax[j] * m
                row[11] = (rx / 10.0) * m
                row[12] = (ry / 10.0) * m
                row[13] = (math.sqrt(rx * rx + ry * ry) / 10.0) * m
                row[14] = qi * m
                row[15] = qbar * m
                row[16] = (count / n_i) * m
                row[17] = ((1.0 - qbar) * qi * e_vmax[j]) * m
                row[18] = progress * m

    return kernel


def lower_observation(engine: SwarmEngine, allocation: np.ndarray, ability: bool = False,
                      nn_idx: np.ndarray | None = None, no_idx: np.ndarray | None = None,
                      compiled: bool = True) -> np.ndarray:
    """Eq. 7 for every pursuer of every world, float32 (B, I, 16) (or (B, I, 18) with ``ability``:
    rho_c and v_max appended, for actors shared across ability levels).

    :param allocation: (B, I) int, each pursuer's allocated evader (-1: none).
    :param nn_idx: optional (B, I) nearest-neighbour indices (:func:`nearest_neighbour`).
    :param no_idx: optional (B, I) nearest-obstacle indices (:func:`nearest_obstacle`).
    :param compiled: use the compiled builder when numba is available (the same bytes).
    """
    kernel = _lower_kernel() if compiled else None
    if kernel is not None:
        b, n_i = engine.n_worlds, engine.n_pursuers
        alloc = np.asarray(allocation)
        if alloc.shape != (b, n_i) or not np.issubdtype(alloc.dtype, np.integer):
            raise ValueError(f"allocation must be an integer array of shape {(b, n_i)}, "
                             f"got {alloc.dtype} {alloc.shape}")
        if alloc.size and alloc.max() >= engine.n_evaders:
            raise ValueError(f"allocation has evader indices >= n_evaders = {engine.n_evaders}")
        out = np.empty((b, n_i, LOWER_OBS_DIM + (LOWER_ABILITY_DIM if ability else 0)), dtype=np.float32)
        use_nn, use_no = nn_idx is not None, no_idx is not None and engine.n_obstacles > 0
        kernel(engine.p_pos, engine.p_vel, engine.e_pos, engine.e_vel, engine.o_pos, engine.o_vel, engine.p_active,
               engine.e_active, alloc.astype(np.int64, copy=False), engine.half_extent, engine.capture_radius,
               engine.p_vmax, np.asarray(nn_idx, dtype=np.int64) if use_nn else _NO_INDEX,
               np.asarray(no_idx, dtype=np.int64) if use_no else _NO_INDEX, use_nn, use_no, out)
        return out
    if nn_idx is None:
        nn_idx, _ = nearest_neighbour(engine)
    if no_idx is None and engine.n_obstacles:
        no_idx, _ = nearest_obstacle(engine)
    b, n_i = engine.n_worlds, engine.n_pursuers
    rows = np.arange(b)[:, None]
    p = engine.p_pos
    out = np.empty((b, n_i, LOWER_OBS_DIM + (LOWER_ABILITY_DIM if ability else 0)))
    # allocated target: -1 when none or no longer in play
    safe = np.maximum(allocation, 0)
    has = (allocation >= 0) & engine.e_active[rows, safe]
    m = has[..., None]
    np.divide((engine.e_pos[rows, safe] * m - p) * m, POS_SCALE, out=out[..., 2:4])
    np.multiply(engine.e_vel[rows, safe], m, out=out[..., 10:12])
    # nearest neighbour
    safe = np.maximum(nn_idx, 0)
    m = (nn_idx >= 0)[..., None]
    np.divide((p[rows, safe] * m - p) * m, POS_SCALE, out=out[..., 4:6])
    np.multiply(engine.p_vel[rows, safe], m, out=out[..., 12:14])
    # nearest obstacle
    if engine.n_obstacles:
        safe = np.maximum(no_idx, 0)
        m = (no_idx >= 0)[..., None]
        np.divide((engine.o_pos[rows, safe] * m - p) * m, POS_SCALE, out=out[..., 6:8])
        np.multiply(engine.o_vel[rows, safe], m, out=out[..., 14:16])
    else:
        out[..., 6:8] = 0.0
        out[..., 14:16] = 0.0
    np.divide(p, engine.half_extent, out=out[..., 0:2])
    out[..., 8:10] = engine.p_vel
    if ability:
        out[..., 16] = engine.capture_radius
        out[..., 17] = engine.p_vmax
    out *= engine.p_active[..., None]
    return out.astype(np.float32)


def capture_matrix(engine: SwarmEngine) -> np.ndarray:
    """q_ij of eq. 41 for every world, (B, I, J)."""
    d = pairwise_distance(engine.p_pos, engine.e_pos)
    return capture_probability(engine.capture_radius[None, :, None], d)


def alloc_features(engine: SwarmEngine, pursuer: np.ndarray, allocation: np.ndarray,
                   q: np.ndarray | None = None, qbar: np.ndarray | None = None,
                   compiled: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Upper-layer candidate rows (eqs. 2-3) for the pursuer being allocated in each world.

    :param pursuer: (B,) int, index of the pursuer to allocate.
    :param allocation: (B, I, J) bool, allocation so far.
    :param q: optional precomputed (B, I, J) capture probabilities.
    :param qbar: optional precomputed (B, J) joint capture probabilities of ``allocation`` (eq. 42,
        :func:`~swarm_gym.rewards.joint_capture_probability`), e.g. kept up to date decision by decision.
    :param compiled: use the compiled builder when numba is available (the same bytes).
    :return: (features (B, J, ALLOC_FEATURE_DIM) float32, mask (B, J) int8 of active evaders).
    """
    if q is None:
        q = capture_matrix(engine)
    b, n_i, n_j = engine.n_worlds, engine.n_pursuers, engine.n_evaders
    kernel = _alloc_kernel() if compiled else None
    if kernel is not None:
        pur = np.asarray(pursuer)
        if pur.shape != (b,) or not np.issubdtype(pur.dtype, np.integer) or (b and (pur.min() < 0 or pur.max() >= n_i)):
            raise ValueError(f"pursuer must be {b} integer indices in [0, {n_i}), got {pur!r}")
        x = np.asarray(allocation)
        if x.shape != (b, n_i, n_j):
            raise ValueError(f"allocation must have shape {(b, n_i, n_j)}, got {x.shape}")
        out = np.empty((b, n_j, ALLOC_FEATURE_DIM), dtype=np.float32)
        kernel(engine.p_pos, engine.p_vel, engine.e_pos, engine.e_vel, engine.e_active, engine.half_extent,
               engine.capture_radius, engine.p_vmax, engine.e_vmax, pur.astype(np.int64, copy=False),
               x.astype(bool, copy=False), np.asarray(q, dtype=np.float64),
               _NO_QBAR if qbar is None else np.asarray(qbar, dtype=np.float64), qbar is not None, out)
        return out, engine.e_active.astype(np.int8)
    b_idx = np.arange(b)
    p_i = engine.p_pos[b_idx, pursuer]                                    # (B, 2)
    q_i = q[b_idx, pursuer]                                               # (B, J)
    if qbar is None:
        qbar = joint_capture_probability(q, allocation)                   # (B, J)
    out = np.empty((b, n_j, ALLOC_FEATURE_DIM))
    rel = np.subtract(engine.e_pos, p_i[:, None, :], out=out[..., 11:13])
    out[..., 13] = np.sqrt(np.sum(rel * rel, axis=-1))
    rel /= POS_SCALE
    out[..., 13] /= POS_SCALE
    out[..., 0:2] = (p_i / engine.half_extent)[:, None]
    out[..., 2:4] = engine.p_vel[b_idx, pursuer][:, None]
    out[..., 4] = engine.capture_radius[pursuer][:, None]
    out[..., 5] = engine.p_vmax[pursuer][:, None]
    np.divide(engine.e_pos, engine.half_extent, out=out[..., 6:8])
    out[..., 8:10] = engine.e_vel
    out[..., 10] = engine.e_vmax
    out[..., 14] = q_i
    out[..., 15] = qbar
    np.divide(allocation.sum(axis=1), n_i, out=out[..., 16])
    out[..., 17] = (1.0 - qbar) * q_i * engine.e_vmax[None]
    out[..., 18] = (allocation.any(axis=2).sum(axis=1) / n_i)[:, None]
    mask = engine.e_active.astype(np.int8)
    out *= mask[..., None]
    return out.astype(np.float32), mask


#: the columns of eq. 7 kept by :func:`all_evaders_observation` (the allocated target's are dropped)
OWN_COLUMNS = np.array([0, 1, 4, 5, 6, 7, 8, 9, 12, 13, 14, 15])
EVADER_SLOT_DIM = 4


def all_evaders_observation(engine: SwarmEngine, n_slots: int, nn_idx: np.ndarray | None = None,
                            no_idx: np.ndarray | None = None) -> np.ndarray:
    """A per-pursuer observation of every evader instead of an allocated one, float32
    (B, I, 12 + 4 n_slots): the end-to-end baseline's (no allocation layer).

    Columns 0-11 are eq. 7 without the allocated target (own position scaled to [-1, 1], own
    velocity, nearest neighbour's and nearest obstacle's relative position and velocity, as
    :func:`lower_observation`); then ``n_slots`` slots of (relative position / POS_SCALE,
    velocity) of the active evaders, nearest first. Slots beyond the active evaders, and every
    row of an inactive pursuer, are zeros. With ``n_slots = J`` the pursuer sees all evaders; on a
    larger swarm it sees the ``n_slots`` nearest.
    """
    n_slots = int(n_slots)
    if n_slots < 1:
        raise ValueError(f"n_slots must be >= 1, got {n_slots}")
    b, n_i, n_j = engine.n_worlds, engine.n_pursuers, engine.n_evaders
    base = lower_observation(engine, np.full((b, n_i), -1, dtype=np.int64), nn_idx=nn_idx, no_idx=no_idx)
    rel = engine.e_pos[:, None, :, :] - engine.p_pos[:, :, None, :]                     # (B, I, J, 2)
    d = np.where(engine.e_active[:, None, :], np.sum(rel * rel, axis=-1), np.inf)       # (B, I, J)
    k = min(n_slots, n_j)
    order = np.argsort(d, axis=2, kind="stable")[:, :, :k]                                # nearest first
    present = np.isfinite(np.take_along_axis(d, order, axis=2))[..., None]
    slots = np.concatenate([np.take_along_axis(rel, order[..., None], axis=2) / POS_SCALE,
                            engine.e_vel[np.arange(b)[:, None, None], order]], axis=-1) * present
    out = np.zeros((b, n_i, OWN_COLUMNS.size + EVADER_SLOT_DIM * n_slots), dtype=np.float32)
    out[..., :OWN_COLUMNS.size] = base[..., OWN_COLUMNS]
    out[..., OWN_COLUMNS.size:OWN_COLUMNS.size + EVADER_SLOT_DIM * k] = slots.reshape(b, n_i, -1)
    out *= engine.p_active[..., None]
    return out

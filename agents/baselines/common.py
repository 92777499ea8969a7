"""Shared machinery of the scripted baselines: interception geometry, an exact assignment solver,
repulsion terms and the allocation bookkeeping of a re-allocating policy.

Everything is vectorized over the B worlds of a :class:`~swarm_gym.engine.SwarmEngine`; the
assignment solver loops over augmentation steps (at most about ``n^2 / 2`` of them for an
``n x n`` problem), each step vectorized over worlds.
"""

from __future__ import annotations

import numpy as np

from swarm_gym.engine import SwarmEngine
from swarm_gym.rewards import unit  # noqa: F401  (the baselines' unit vectors)


def check_positive(name: str, value: object, allow_zero: bool = False) -> float:
    """``value`` as a float after checking that it is a finite number > 0 (>= 0 with ``allow_zero``)."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    v = float(value)
    if not np.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise ValueError(f"{name} must be a finite number {'>= 0' if allow_zero else '> 0'}, got {value!r}")
    return v


def evader_route_velocity(engine: SwarmEngine) -> np.ndarray:
    """The evaders' intended velocity (B, J, 2): full speed straight at the target.

    This is the attractive term of the evaders' APF (eq. 38) alone: the route an evader takes
    when no repulsor is near, and the model of the opposing coalition the baselines plan against.
    """
    return unit(engine.target - engine.e_pos) * engine.e_vmax[None, :, None]


def evader_observed_velocity(engine: SwarmEngine) -> np.ndarray:
    """The evaders' last velocities (B, J, 2), and their route velocity
    (:func:`evader_route_velocity`) where they have not moved yet."""
    moving = np.sum(engine.e_vel * engine.e_vel, axis=-1, keepdims=True) > 1e-18
    return np.where(moving, engine.e_vel, evader_route_velocity(engine))


def capture_time(rel: np.ndarray, e_vel: np.ndarray, p_speed: np.ndarray, capture_radius: np.ndarray) -> np.ndarray:
    """Earliest time a pursuer can bring an evader within its capture radius, ``inf`` if never.

    The evader keeps its velocity; the pursuer runs straight at full speed. The pursuer's
    reachable set after ``t`` seconds is the disc of radius ``v_p t + rho_c``, so the capture
    time is the smallest ``t >= 0`` with ``|r + v_e t| <= v_p t + rho_c``: where the evader's path
    enters the pursuer's Apollonius region. With ``a = |v_e|^2 - v_p^2``,
    ``b = 2 (r . v_e - v_p rho_c)`` and ``c = |r|^2 - rho_c^2`` it is ``t = 2c / (-b + sqrt(D))``,
    ``D = b^2 - 4ac``, which covers faster, slower and equally fast evaders alike. All arguments
    broadcast together.

    :param rel: (..., 2) evader position relative to the pursuer, ``r = p_e - p_p``.
    :param e_vel: (..., 2) evader velocity.
    :param p_speed: (...) pursuer speed.
    :param capture_radius: (...) rho_c.
    :return: (...) seconds.
    """
    a = np.sum(e_vel * e_vel, axis=-1) - p_speed * p_speed
    b = 2.0 * (np.sum(rel * e_vel, axis=-1) - p_speed * capture_radius)
    c = np.sum(rel * rel, axis=-1) - capture_radius * capture_radius
    disc = b * b - 4.0 * a * c
    den = -b + np.sqrt(np.maximum(disc, 0.0))
    ok = (disc >= 0.0) & (den > 1e-12)
    t = np.where(ok, 2.0 * c / np.where(ok, den, 1.0), np.inf)
    return np.where(c <= 0.0, 0.0, t)


def interception_time(p_pos: np.ndarray, p_vmax: np.ndarray, capture_radius: np.ndarray, e_pos: np.ndarray,
                      e_vel: np.ndarray) -> np.ndarray:
    """:func:`capture_time` of every pursuer-evader pair, (B, I, J).

    :param p_pos: (B, I, 2) pursuer positions.
    :param p_vmax: (I,) pursuer speeds.
    :param capture_radius: (I,) capture radii rho_c.
    :param e_pos: (B, J, 2) evader positions.
    :param e_vel: (B, J, 2) evader velocities.
    """
    return capture_time(e_pos[:, None, :, :] - p_pos[:, :, None, :], e_vel[:, None, :, :],
                        p_vmax[None, :, None], capture_radius[None, :, None])


def repulsion(pos: np.ndarray, other: np.ndarray, other_mask: np.ndarray, radius: float,
              exclude_self: bool = False) -> np.ndarray:
    """Sum of ``(p - o) / |p - o|^2`` over the others closer than ``radius`` (the APF repulsion of
    eq. 38 with its influence cut-off), (B, N, 2).

    :param pos: (B, N, 2).
    :param other: (B, M, 2).
    :param other_mask: (B, M) bool, which others repel.
    :param exclude_self: ``other`` is ``pos`` (N = M): skip the diagonal.
    """
    d = pos[:, :, None, :] - other[:, None, :, :]                         # (B, N, M, 2)
    d2 = np.sum(d * d, axis=-1)
    act = (d2 < radius * radius) & (d2 > 1e-12) & other_mask[:, None, :]
    if exclude_self:
        act &= ~np.eye(pos.shape[1], dtype=bool)[None]
    inv = np.divide(1.0, d2, out=np.zeros_like(d2), where=act)
    return np.sum(d * inv[..., None], axis=2)


def max_weight_assignment(weight: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Optimal one-to-one assignment of rows to columns in every world (the Hungarian method).

    Maximizes ``sum weight[b, i, x_i]`` over injective ``x`` (a row or a column may stay unmatched
    when I != J); pairs that are not ``valid`` never appear in the result. This is the shortest
    augmenting path form of Kuhn-Munkres (O(n^3) per world, n = max(I, J)), run for all worlds at
    once: one augmentation per row, each a loop of at most n steps over (B, n) arrays.

    :param weight: (B, I, J) finite weights >= 0 (larger is better); invalid pairs are ignored.
    :param valid: (B, I, J) bool.
    :return: (B, I) int, the column of each row, -1 where unmatched.
    """
    weight = np.asarray(weight, dtype=np.float64)
    if weight.ndim != 3 or np.shape(valid) != weight.shape:
        raise ValueError(f"weight and valid must have the same shape (B, I, J), got {weight.shape}, {np.shape(valid)}")
    valid = np.asarray(valid, dtype=bool)
    if not np.all(np.isfinite(weight[valid])) or np.any(weight[valid] < 0):
        raise ValueError("weight must be finite and >= 0 on valid pairs")
    n_b, n_i, n_j = weight.shape
    n = max(n_i, n_j)
    # minimise cost = -weight; an invalid pair costs 0, as leaving its row unmatched does, and is
    # dropped from the result. Rows and columns are 1-based; 0 is the algorithm's sentinel.
    cost = np.zeros((n_b, n + 1, n + 1))
    cost[:, 1:n_i + 1, 1:n_j + 1] = np.where(valid, -weight, 0.0)
    u = np.zeros((n_b, n + 1))
    v = np.zeros((n_b, n + 1))
    p = np.zeros((n_b, n + 1), dtype=np.int64)       # p[j]: row matched to column j (0: none)
    way = np.zeros((n_b, n + 1), dtype=np.int64)
    bidx = np.arange(n_b)
    for i in range(1, n + 1):
        p[:, 0] = i
        j0 = np.zeros(n_b, dtype=np.int64)
        minv = np.full((n_b, n + 1), np.inf)
        used = np.zeros((n_b, n + 1), dtype=bool)
        live = np.ones(n_b, dtype=bool)
        while live.any():
            used[bidx, j0] |= live
            i0 = p[bidx, j0]
            cur = cost[bidx, i0, :] - u[bidx, i0][:, None] - v
            free = ~used
            better = free & (cur < minv) & live[:, None]
            minv = np.where(better, cur, minv)
            way = np.where(better, j0[:, None], way)
            masked = np.where(free, minv, np.inf)
            j1 = np.argmin(masked, axis=1)
            delta = np.where(live, masked[bidx, j1], 0.0)
            add = np.where(used, delta[:, None], 0.0)
            np.add.at(u, (bidx[:, None], p), add)     # the rows of used columns are distinct
            v -= add
            minv = np.where(free & live[:, None], minv - delta[:, None], minv)
            j0 = np.where(live, j1, j0)
            live &= p[bidx, j0] != 0
        live = np.ones(n_b, dtype=bool)
        while live.any():                             # augment along the alternating path
            j1 = way[bidx, j0]
            p[bidx, j0] = np.where(live, p[bidx, j1], p[bidx, j0])
            j0 = np.where(live, j1, j0)
            live &= j0 != 0
    alloc = np.full((n_b, n + 1), -1, dtype=np.int64)
    rows = p[:, 1:]                                    # (B, n) row of columns 1..n
    bb, jj = np.nonzero((rows >= 1) & (rows <= n_i) & (np.arange(1, n + 1) <= n_j)[None])
    alloc[bb, rows[bb, jj]] = jj
    alloc = alloc[:, 1:n_i + 1]
    ok = np.take_along_axis(valid, np.maximum(alloc, 0)[..., None], axis=2)[..., 0]
    return np.where((alloc >= 0) & ok, alloc, -1)

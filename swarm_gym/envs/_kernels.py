"""Compiled lower-step kernel: nearest neighbour and obstacle, and the path rewards (eqs. 9-13,
eq. 9 optionally to the evader's route: ``ScenarioConfig.route_reward``).

One call per ``VecEnv.step`` serves every world: it finds each pursuer's nearest active neighbour
and nearest obstacle (:func:`swarm_gym.observe.nearest_neighbour` / ``nearest_obstacle``) and
computes :func:`swarm_gym.envs.lower.path_rewards` from them, with the numpy path's float64
expressions in the same order (distances as ``sqrt(dx * dx + dy * dy)``, the first index of a
minimum), so both give the same bytes (``tests/test_lower_kernel.py``). Compiled on first use
(numba, ``cache=True``); None when numba does not import, and the numpy path runs.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from swarm_gym.observe import _numba_kernel


def pack_reward_constants(config: Any) -> np.ndarray:
    """The scenario's reward constants as one float64 vector for :func:`lower_step_kernel`."""
    c = config
    return np.array([c.r_a, c.r_b, c.r_c, c.d_thr, c.w2, c.agent_radius, c.obstacle_radius,
                     float(c.route_reward), c.target[0], c.target[1]], dtype=np.float64)


@_numba_kernel
def lower_step_kernel(njit: Callable[..., Any]) -> object:
    """The compiled kernel (see the module docstring), None without numba."""

    @njit(cache=True, nogil=True)
    def kernel(p_pos, p_active, active_before, e_pos, targets_before, alloc, o_pos, cap, consts,
               nn_idx, nn_dist, no_idx, no_dist, reward):  # pragma: no cover - compiled
        n_b, n_i = p_pos.shape[0], p_pos.shape[1]
        n_k = o_pos.shape[1]
        r_a, r_b, r_c, d_thr, w2 = consts[0], consts[1], consts[2], consts[3], consts[4]
        agent_r, obst_r = consts[5], consts[6]
        route, tx, ty = consts[7] > 0.5, consts[8], consts[9]
        zone_o = agent_r + obst_r + d_thr
        zone_n = 2.0 * agent_r + d_thr
        for b in range(n_b):
            for i in range(n_i):
                px, py = p_pos[b, i, 0], p_pos[b, i, 1]
                best, bi = np.inf, -1
                for k in range(n_i):
                    if k != i and p_active[b, k]:
                        dx = px - p_pos[b, k, 0]
                        dy = py - p_pos[b, k, 1]
                        d = math.sqrt(dx * dx + dy * dy)
                        if d < best:
                            best, bi = d, k
                nn_idx[b, i], nn_dist[b, i] = bi, best
                best, bo = np.inf, -1
                for k in range(n_k):
                    dx = px - o_pos[b, k, 0]
                    dy = py - o_pos[b, k, 1]
                    d = math.sqrt(dx * dx + dy * dy)
                    if d < best or k == 0:
                        best, bo = d, k
                no_idx[b, i], no_dist[b, i] = bo, best
                if not active_before[b, i]:
                    reward[b, i] = 0.0
                    continue
                a = alloc[b, i]
                r_int = 0.0
                if a >= 0 and targets_before[b, a]:
                    dx = e_pos[b, a, 0] - px
                    dy = e_pos[b, a, 1] - py
                    d_t = math.sqrt(dx * dx + dy * dy)
                    aim = d_t
                    if route:                      # swarm_gym.rewards.route_distance, same order
                        ex, ey = e_pos[b, a, 0], e_pos[b, a, 1]
                        rx, ry = tx - ex, ty - ey
                        length = math.sqrt(rx * rx + ry * ry)
                        ux, uy = (rx / length, ry / length) if length > 1e-12 else (0.0, 0.0)
                        ddx, ddy = px - ex, py - ey
                        along = ddx * ux + ddy * uy
                        lx, ly = px - (ex + ux * along), py - (ey + uy * along)
                        lateral = math.sqrt(lx * lx + ly * ly)
                        to_evader = math.sqrt(ddx * ddx + ddy * ddy)
                        aim = lateral if (along > 0.0 and along < length) else to_evader
                    r_int = -aim / cap[i] + (r_a if d_t < cap[i] else 0.0)
                r_obs = (no_dist[b, i] - zone_o) / zone_o - r_b if no_dist[b, i] < zone_o else 0.0
                r_nbr = (nn_dist[b, i] - zone_n) / zone_n - r_c if nn_dist[b, i] < zone_n else 0.0
                reward[b, i] = w2 * r_int + (1.0 - w2) * (r_obs + r_nbr)

    return kernel

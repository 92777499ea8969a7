"""Game-theory baseline (paper Sec. V-B 2): allocation as a Nash equilibrium of the pursuers' coalition
game, pursuit at the Apollonius interception points, after [liu2022distributed].

Results: see the calibration tables of docs/calibration.md (a docstring carries no numbers).
"""

from __future__ import annotations

import numpy as np

from agents.baselines.common import (
    capture_time,
    check_positive,
    evader_observed_velocity,
    evader_route_velocity,
    interception_time,
    max_weight_assignment,
    unit,
)
from swarm_gym.engine import SwarmEngine
from swarm_gym.geometry import pairwise_distance
from swarm_gym.policies import ReallocatingPolicy, _checked_allocation, _head_at
from swarm_gym.rewards import capture_probability


def interception_payoff(engine: SwarmEngine, worlds: np.ndarray | None = None,
                        e_vel: np.ndarray | None = None, fallback: float = 0.05) -> np.ndarray:
    """Capture probability of each pursuer-evader pair at its interception point, (W, I, J).

    Eq. 41 evaluated on the distance the pursuer must run to the interception point,
    ``q~_ij = rho_c,i / (rho_c,i + v_p,i t_ij)`` with ``t_ij`` from
    :func:`~agents.baselines.common.interception_time`. An interception that would come after the
    evader reaches the target (or never) is worth ``fallback`` times eq. 41 on today's distance:
    the pursuer can only hope that the evader's detours let it catch up.

    :param worlds: world indices (W,); default all B.
    :param e_vel: (B, J, 2) the evaders' predicted velocities; default
        :func:`~agents.baselines.common.evader_route_velocity`.
    """
    sel = slice(None) if worlds is None else np.asarray(worlds, dtype=np.int64)
    ev = evader_route_velocity(engine) if e_vel is None else e_vel
    p_pos, e_pos, ev = engine.p_pos[sel], engine.e_pos[sel], ev[sel]
    t = interception_time(p_pos, engine.p_vmax, engine.capture_radius, e_pos, ev)
    speed = np.sqrt(np.sum(ev * ev, axis=-1))
    to_target = np.sqrt(np.sum((engine.target - e_pos) ** 2, axis=-1))
    t_arrive = to_target / np.maximum(speed, 1e-9)                                # (W, J)
    rho = engine.capture_radius[None, :, None]
    in_time = t <= t_arrive[:, None, :]
    q_int = capture_probability(rho, engine.p_vmax[None, :, None] * np.where(in_time, t, 0.0))
    q_now = capture_probability(rho, pairwise_distance(p_pos, e_pos))
    return np.where(in_time, q_int, fallback * q_now)


def coalition_utilities(q: np.ndarray, allocation: np.ndarray, evader_vmax: np.ndarray,
                        e_active: np.ndarray) -> np.ndarray:
    """Each pursuer's utility of every evader given the others' choices, (B, I, J).

    ``u_i(j) = q_ij * prod_{k != i, x_k = j} (1 - q_kj) * ||v||_max,j``: pursuer i's marginal
    contribution to the coalition's effectiveness (eq. 43 with eq. 42's joint probability). The
    game is thus an exact potential game whose potential is eq. 43, so improving moves end in a
    pure Nash equilibrium. Inactive evaders are worth ``-inf``.

    :param q: (B, I, J) capture probabilities.
    :param allocation: (B, I) int, -1 for pursuers out of play.
    """
    n_j = q.shape[2]
    onehot = allocation[:, :, None] == np.arange(n_j)[None, None, :]              # (B, I, J)
    log_miss = np.log1p(-np.minimum(q, 1.0 - 1e-12))
    total = np.sum(np.where(onehot, log_miss, 0.0), axis=1, keepdims=True)        # (B, 1, J)
    miss_others = np.exp(total - np.where(onehot, log_miss, 0.0))
    u = q * miss_others * evader_vmax[None, None, :]
    return np.where(e_active[:, None, :], u, -np.inf)


def nash_allocation(q: np.ndarray, p_active: np.ndarray, e_active: np.ndarray, evader_vmax: np.ndarray,
                    max_rounds: int | None = None, tol: float = 1e-9) -> np.ndarray:
    """A pure Nash equilibrium of the pursuers' allocation game, in every world.

    Starts from the optimal one-to-one assignment of the payoff ``q_ij ||v||_max,j``
    (:func:`~agents.baselines.common.max_weight_assignment`: rule 3 lets a pursuer capture at most
    one evader), then runs best-response dynamics on :func:`coalition_utilities`: in each round,
    in every world, the pursuer with the largest gain from switching switches. Each move raises
    the potential (eq. 43) by more than ``tol``, so the dynamics stop at an equilibrium; the
    round cap (default ``4 I``) is a safety net.

    :return: (B, I) int, the evader per pursuer, -1 for inactive pursuers or no active evader.
    """
    n_b, n_i, n_j = q.shape
    valid = p_active[:, :, None] & e_active[:, None, :]
    alloc = max_weight_assignment(q * evader_vmax[None, None, :], valid)
    b_idx = np.arange(n_b)
    for _ in range(4 * n_i if max_rounds is None else max_rounds):
        u = coalition_utilities(q, alloc, evader_vmax, e_active)
        best = np.argmax(u, axis=2)                                               # (B, I)
        best_u = np.take_along_axis(u, best[..., None], axis=2)[..., 0]
        cur_u = np.where(alloc >= 0, np.take_along_axis(u, np.maximum(alloc, 0)[..., None], axis=2)[..., 0], 0.0)
        gain = np.where(p_active & np.isfinite(best_u), best_u - cur_u, -np.inf)
        mover = np.argmax(gain, axis=1)
        moves = gain[b_idx, mover] > tol
        if not moves.any():
            break
        alloc[b_idx[moves], mover[moves]] = best[b_idx[moves], mover[moves]]
    return np.where(p_active & e_active.any(axis=1, keepdims=True), alloc, -1)


def apollonius_pursuit(engine: SwarmEngine, allocation: np.ndarray, e_vel: np.ndarray | None = None) -> np.ndarray:
    """Head at the allocated evader's interception point at full speed, (B, I, 2).

    The interception point ``p_e + v_e t`` with ``t`` from
    :func:`~agents.baselines.common.interception_time` is where the evader's predicted path
    enters the pursuer's Apollonius region: the pursuer's optimal heading in the one-on-one
    differential game against a straight-running evader. Where no such point exists (the evader
    outruns the pursuer), the pursuer heads at the point of the evader's path closest to it,
    cutting the route off as much as it can. Re-planned every step, this is a closed-loop
    pursuit on the evader's observed velocity.

    :param allocation: (B, I) int.
    :param e_vel: (B, J, 2) predicted evader velocities (default:
        :func:`~agents.baselines.common.evader_observed_velocity`).
    """
    alloc = _checked_allocation(engine, allocation)
    safe = np.maximum(alloc, 0)
    has = (alloc >= 0) & np.take_along_axis(engine.e_active, safe, axis=1)
    ev = evader_observed_velocity(engine) if e_vel is None else e_vel
    e_pos = np.take_along_axis(engine.e_pos, safe[..., None], axis=1)                # (B, I, 2)
    e_v = np.take_along_axis(ev, safe[..., None], axis=1)
    t = capture_time(e_pos - engine.p_pos, e_v, engine.p_vmax[None, :], engine.capture_radius[None, :])
    aim_int = e_pos + e_v * np.where(np.isfinite(t), t, 0.0)[..., None]
    # no interception: the closest point of the evader's path (a ray) to the pursuer
    dir_e = unit(e_v)
    s = np.maximum(np.sum((engine.p_pos - e_pos) * dir_e, axis=-1), 0.0)
    aim_cut = e_pos + dir_e * s[..., None]
    aim = np.where(np.isfinite(t)[..., None], aim_int, aim_cut)
    return _head_at(engine, aim, has)


class GameTheoryPursuit(ReallocatingPolicy):
    """Two-coalition pursuit-evasion game, after Liu et al., "distributed" two-coalition
    non-cooperative game [liu2022distributed] (paper Sec. V-B 2).

    Allocation: every H steps (and when a target leaves play) each world's allocation is a pure
    Nash equilibrium of the pursuers' game (:func:`nash_allocation`) on the payoff of
    :func:`interception_payoff`: eq. 41 at the Apollonius interception point, weighted by the
    evader's value (eq. 43). Motion: every step, each pursuer heads at its evader's interception
    point (:func:`apollonius_pursuit`) on the evader's observed velocity, the one-on-one
    differential game's solution against a straight-running evader.

    What is simplified: the evader coalition is not solved for; it is assumed to play its known
    strategy (run at full speed straight at the target, eq. 38 without repulsion) when the
    allocation is solved, and the pursuers' equilibrium is a best response to it; the pursuit
    then tracks the evaders' actual motion. The differential game is reduced to its
    straight-line (Apollonius) solution, re-planned every step. Equilibrium selection: best-
    response dynamics from the optimal one-to-one assignment. Cost per re-allocation: one
    O(n^3) Hungarian solve per world plus at most ``4 I`` best-response rounds, vectorized over
    worlds; per step: one (B, I) interception solve.

    :param horizon: H, steps between two allocations (default: the scenario's interaction_step).
    :param refresh_on_loss: also re-allocate a world when one of its targets leaves play.
    :param fallback: weight of an evader the pursuer cannot intercept before it arrives
        (see :func:`interception_payoff`).
    """

    def __init__(self, horizon: int | None = None, refresh_on_loss: bool = True, fallback: float = 0.05) -> None:
        super().__init__(horizon, refresh_on_loss)
        self.fallback = check_positive("fallback", fallback, allow_zero=True)

    def _allocate_worlds(self, engine: SwarmEngine, worlds: np.ndarray) -> np.ndarray:
        q = interception_payoff(engine, worlds, fallback=self.fallback)
        return nash_allocation(q, engine.p_active[worlds], engine.e_active[worlds], engine.e_vmax)

    def __call__(self, engine: SwarmEngine) -> np.ndarray:
        return apollonius_pursuit(engine, self.allocate(engine))

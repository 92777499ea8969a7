"""Heuristic baseline (paper Sec. V-B 3): a bio-inspired mobile adaptive network with distributed
task allocation, encirclement and flocking, after Xia et al. [xia2023dynamic].

Results: see the calibration tables of docs/calibration.md (a docstring carries no numbers).
"""

from __future__ import annotations

import numpy as np

from agents.baselines.common import check_positive, repulsion, unit
from swarm_gym.engine import SwarmEngine
from swarm_gym.threat import adjacency, bump, stimulus

__all__ = ["AdaptiveNetworkPursuit", "adjacency", "bump", "encirclement_slots", "stimulus", "threshold_choice"]


def threshold_choice(s: np.ndarray, link: np.ndarray, commit: np.ndarray, theta0: float = 0.05,
                     fidelity: float = 0.2) -> np.ndarray:
    """One round of the response-threshold model of division of labour (social insects).

    Pursuer i's threshold for evader j rises with the neighbours that already work on j and
    feel a stronger stimulus from it: ``theta_ij = theta0 * (1 + sum_k a_ik [c_k = j, s_kj > s_ij])``.
    Its response is ``T_ij = s_ij^2 / (s_ij^2 + theta_ij^2)``; it takes the task of largest
    response, and leaves its current task only for a response ``1 + fidelity`` times larger
    (task fidelity). Only the neighbours' current tasks are read: the rule is distributed.

    :param s: (B, I, J) stimuli (:func:`stimulus`).
    :param link: (B, I, I) link weights (:func:`adjacency`).
    :param commit: (B, I) current task per pursuer (-1: none).
    :return: (B, I) the new tasks, -1 where every stimulus is zero.
    """
    n_j = s.shape[2]
    onehot = (commit[:, :, None] == np.arange(n_j)[None, None, :]).astype(np.float64)           # (B, K, J)
    stronger = s[:, None, :, :] > s[:, :, None, :]                                               # (B, I, K, J)
    crowd = np.einsum("bik,bikj,bkj->bij", link, stronger, onehot)
    theta = theta0 * (1.0 + crowd)
    resp = s * s / (s * s + theta * theta)
    best = np.argmax(resp, axis=2)
    best_r = np.take_along_axis(resp, best[..., None], axis=2)[..., 0]
    cur_r = np.take_along_axis(resp, np.maximum(commit, 0)[..., None], axis=2)[..., 0]
    keep = (commit >= 0) & (cur_r > 0.0) & (best_r <= (1.0 + fidelity) * cur_r)
    new = np.where(keep, commit, best)
    return np.where(np.any(s > 0.0, axis=2), new, -1)


def encirclement_slots(engine: SwarmEngine, commit: np.ndarray, centre: np.ndarray, shrink: float = 0.6,
                       standoff: float = 3.0, tolerance: float = np.pi / 6, max_turn: float = np.pi / 3
                       ) -> np.ndarray:
    """Each pursuer's way point towards its slot on the ring around its evader, (B, I, 2).

    The n pursuers of one evader take their slots in the circular order of their bearings from
    it, at angles ``-pi + pi / n + 2 pi r / n`` from the evader's heading to the target (one slot
    straight ahead when n is odd, a pincer when n = 2). A pursuer ``delta`` off its slot circles
    towards it (its way point is at most ``max_turn`` further round). The ring holds at
    ``standoff`` metres while some pursuer of the group is more than ``tolerance`` off its slot
    (the hold shrinks in proportion below that), then contracts: the way point's distance from
    the centre is ``max(shrink * d, hold)``, ``d`` the pursuer's own distance, so that the closed
    ring tightens into a capture. A ring can only be held around an evader the pursuers outrun:
    the hold is scaled by ``max(0, 1 - |v_e| / v_p)``, so a faster evader meets a ring that
    contracts at once (a pincer across its route). A lone pursuer (n = 1) does not hold.

    :param commit: (B, I) evader per pursuer (-1: none).
    :param centre: (B, J, 2) the rings' centres (the evaders' predicted positions).
    """
    safe = np.maximum(commit, 0)
    c = np.take_along_axis(centre, safe[..., None], axis=1)                                     # (B, I, 2)
    front = np.take_along_axis(unit(engine.target - engine.e_pos), safe[..., None], axis=1)
    rel = engine.p_pos - c
    ang_front = np.arctan2(front[..., 1], front[..., 0])
    ang = np.arctan2(rel[..., 1], rel[..., 0])
    bearing = np.mod(ang - ang_front + np.pi, 2.0 * np.pi) - np.pi                            # in [-pi, pi)
    same = (commit[:, :, None] == commit[:, None, :]) & (commit >= 0)[:, :, None] & (commit >= 0)[:, None, :]
    idx = np.arange(engine.n_pursuers)
    before = (bearing[:, None, :] < bearing[:, :, None]) | (
        (bearing[:, None, :] == bearing[:, :, None]) & (idx[None, None, :] < idx[None, :, None]))
    rank = np.sum(same & before, axis=2)
    n = np.maximum(np.sum(same, axis=2), 1)
    slot = -np.pi + np.pi / n + 2.0 * np.pi * rank / n
    delta = np.mod(slot - bearing + np.pi, 2.0 * np.pi) - np.pi
    spread = np.max(np.where(same, np.abs(delta)[:, None, :], 0.0), axis=2)                   # group's worst
    e_speed = np.take_along_axis(np.sqrt(np.sum(engine.e_vel * engine.e_vel, axis=-1)), safe, axis=1)
    outrun = np.clip(1.0 - e_speed / engine.p_vmax[None, :], 0.0, 1.0)
    hold = np.where(n > 1, standoff * outrun * np.minimum(1.0, spread / tolerance), 0.0)
    way = ang + np.clip(delta, -max_turn, max_turn)
    radius = np.maximum(shrink * np.sqrt(np.sum(rel * rel, axis=-1)), hold)
    return c + radius[..., None] * np.stack([np.cos(way), np.sin(way)], axis=-1)


class AdaptiveNetworkPursuit:
    """Distributed swarm confrontation on a bio-inspired mobile adaptive network, after Xia et al.'s
    dynamic adaptive-network model of swarm confrontation [xia2023dynamic] (paper Sec. V-B 3).

    Every step, each pursuer reads only its network neighbours (:func:`adjacency`). Stateful (the
    tasks carry over from step to step): call :meth:`reset` when the engine is reset.

    - allocation: one round of the response-threshold rule (:func:`threshold_choice`) on the
      stimuli of :func:`stimulus`, warm-started from the previous step's tasks (``settle_rounds``
      rounds on the first step): the tasks spread over the evaders as the network negotiates;
    - motion: an encirclement term towards the pursuer's slot on a contracting ring around its
      evader's predicted position (:func:`encirclement_slots`), plus the flocking terms of
      Olfati-Saber: separation from neighbours, velocity alignment with the neighbours that
      encircle the same evader, and repulsion from obstacles.

    What is simplified: the network is pursuers-only with distance-based links (the reference
    also models the evaders' network); the task rule is a deterministic response threshold
    instead of a stochastic one; the dynamics are first-order (velocity commands at v_max), not
    the reference's second-order model. Cost per step: the task round is a (B, I, I, J) array
    operation, the motion terms (B, I, I) and (B, I, K); both run every step (no interaction
    period), which makes this the costliest baseline per step.

    :param comm_range: link range of the network (m).
    :param theta0: base response threshold.
    :param fidelity: task fidelity (see :func:`threshold_choice`).
    :param settle_rounds: negotiation rounds on the first step (default: I).
    :param shrink: ring radius over distance (see :func:`encirclement_slots`).
    :param lead_time: seconds ahead of the evader at which its ring is centred.
    :param separation: weight of the separation term; repels neighbours closer than 1 m.
    :param alignment: weight of the alignment term.
    :param avoid_gain: weight of the obstacle repulsion (inside twice the threat zone of eq. 11).
    """

    def __init__(self, comm_range: float = 8.0, theta0: float = 0.05, fidelity: float = 0.2,
                 settle_rounds: int | None = None, shrink: float = 0.6, lead_time: float = 1.0,
                 separation: float = 0.3, alignment: float = 0.2, avoid_gain: float = 0.3) -> None:
        self.comm_range = check_positive("comm_range", comm_range)
        self.theta0 = check_positive("theta0", theta0)
        self.fidelity = check_positive("fidelity", fidelity, allow_zero=True)
        if settle_rounds is not None and (isinstance(settle_rounds, bool)
                                          or not isinstance(settle_rounds, int | np.integer) or settle_rounds < 1):
            raise ValueError(f"settle_rounds must be a positive integer, got {settle_rounds!r}")
        self.settle_rounds = settle_rounds
        self.shrink = check_positive("shrink", shrink, allow_zero=True)
        if self.shrink >= 1.0:
            raise ValueError(f"shrink must be < 1 (the ring contracts), got {shrink!r}")
        self.lead_time = check_positive("lead_time", lead_time, allow_zero=True)
        self.separation = check_positive("separation", separation, allow_zero=True)
        self.alignment = check_positive("alignment", alignment, allow_zero=True)
        self.avoid_gain = check_positive("avoid_gain", avoid_gain, allow_zero=True)
        self.commit: np.ndarray | None = None
        self._link: np.ndarray | None = None
        self._t: np.ndarray | None = None

    def reset(self) -> None:
        self.commit = None
        self._link = None
        self._t = None

    @property
    def allocation(self) -> np.ndarray | None:
        """The current tasks (B, I) int, under the name the other scripted policies use."""
        return self.commit

    def allocate(self, engine: SwarmEngine) -> np.ndarray:
        """The tasks (B, I) int after this step's negotiation round (evaluated once per engine step)."""
        shape = (engine.n_worlds, engine.n_pursuers)
        fresh = self.commit is None or self.commit.shape != shape
        if not fresh and self._t is not None and np.array_equal(self._t, engine.t):
            return self.commit
        self._link = adjacency(engine, self.comm_range)
        s = stimulus(engine)
        if fresh:
            self.commit = np.full(shape, -1, dtype=np.int64)
        rounds = (self.settle_rounds or engine.n_pursuers) if fresh else 1
        for _ in range(rounds):
            self.commit = threshold_choice(s, self._link, self.commit, self.theta0, self.fidelity)
        self._t = engine.t.copy()
        return self.commit

    def __call__(self, engine: SwarmEngine) -> np.ndarray:
        commit = self.allocate(engine)
        link = self._link
        c = engine.config
        centre = engine.e_pos + self.lead_time * engine.e_vel
        slot = encirclement_slots(engine, commit, centre, self.shrink)
        has = (commit >= 0) & engine.p_active
        heading = unit(slot - engine.p_pos)
        if self.separation > 0.0:
            heading = heading + self.separation * repulsion(engine.p_pos, engine.p_pos, engine.p_active, 1.0,
                                                            exclude_self=True)
        if self.alignment > 0.0:
            same = link * ((commit[:, :, None] == commit[:, None, :]) & has[:, :, None])
            dv = engine.p_vel[:, None, :, :] - engine.p_vel[:, :, None, :]
            heading = heading + self.alignment * np.sum(same[..., None] * dv, axis=2) / (
                np.maximum(np.sum(same, axis=2), 1.0)[..., None] * engine.p_vmax[None, :, None])
        if self.avoid_gain > 0.0 and engine.n_obstacles:
            zone = 2.0 * (c.agent_radius + c.obstacle_radius + c.d_thr)
            heading = heading + self.avoid_gain * repulsion(
                engine.p_pos, engine.o_pos, np.ones(engine.o_pos.shape[:2], dtype=bool), zone)
        return unit(heading) * (engine.p_vmax[None, :, None] * has[..., None])

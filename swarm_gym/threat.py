"""Threat-weighted stimuli and response thresholds: what the allocation of an evader needs.

The pure maths behind the heuristic baseline's task rule (paper Sec. V-B 3, after Xia et al.
[xia2023dynamic]), shared by the scripted allocators of :mod:`agents.baselines` and by the
upper layer's extended candidate rows (:mod:`swarm_gym.observe_ext`), so that a Q-network scoring
those rows can represent the rule (docs/notebook/2026-12-21-extended-rows.md).

- :func:`stimulus`: eq. 41's capture probability times the evader's urgency;
- :func:`adjacency`: the pursuers' links (a bump of their distance within a communication range);
- :func:`crowding`: the linked neighbours already on an evader who feel a stronger stimulus;
- :func:`response`: the response threshold model ``s^2 / (s^2 + theta^2)``;
- :func:`sequential_threshold`: one sequential pass of the rule in pursuer index order, each
  pursuer seeing this round's choices so far and the others' previous tasks (SwarmAlloc-v0's MDP).
"""

from __future__ import annotations

import numpy as np

from swarm_gym.engine import SwarmEngine
from swarm_gym.geometry import pairwise_distance
from swarm_gym.rewards import capture_probability

#: the heuristic's base response threshold, task fidelity and link range (m)
THETA0, FIDELITY, COMM_RANGE = 0.05, 0.2, 8.0


def bump(z: np.ndarray, h: float = 0.2) -> np.ndarray:
    """Olfati-Saber's bump function rho_h: 1 on [0, h), a cosine fall to 0 on [h, 1], 0 beyond."""
    z = np.asarray(z, dtype=np.float64)
    fall = 0.5 * (1.0 + np.cos(np.pi * (z - h) / (1.0 - h)))
    return np.where(z < h, 1.0, np.where(z <= 1.0, fall, 0.0))


def adjacency(engine: SwarmEngine, comm_range: float = COMM_RANGE) -> np.ndarray:
    """Link weights between pursuers, (B, I, I) in [0, 1].

    Active pursuers closer than ``comm_range`` are linked with weight ``bump(d / comm_range)``;
    the links rewire every step as the pursuers move. No self-links.
    """
    d = pairwise_distance(engine.p_pos, engine.p_pos)
    both = engine.p_active[:, :, None] & engine.p_active[:, None, :]
    both &= ~np.eye(engine.n_pursuers, dtype=bool)[None]
    return np.where(both, bump(d / comm_range), 0.0)


def urgency(engine: SwarmEngine) -> np.ndarray:
    """Each evader's urgency, (B, J): its value ``v_max,j`` (its eq. 43 weight) over its time to
    the target in seconds (at least 1)."""
    to_target = np.sqrt(np.sum((engine.target - engine.e_pos) ** 2, axis=-1))
    return engine.e_vmax[None, :] / np.maximum(to_target / engine.e_vmax[None, :], 1.0)


def stimulus(engine: SwarmEngine, q: np.ndarray | None = None) -> np.ndarray:
    """Each pursuer's stimulus from each evader, (B, I, J): eq. 41's capture probability times the
    evader's :func:`urgency`; zero for inactive pairs.

    :param q: eq. 41's (B, I, J) capture probabilities of this state, when the caller has them.
    """
    if q is None:
        q = capture_probability(engine.capture_radius[None, :, None], pairwise_distance(engine.p_pos, engine.e_pos))
    s = q * urgency(engine)[:, None, :]
    return np.where(engine.p_active[:, :, None] & engine.e_active[:, None, :], s, 0.0)


def crowding(s_i: np.ndarray, s: np.ndarray, link_i: np.ndarray, tasks: np.ndarray) -> np.ndarray:
    """Pursuer i's crowding of each evader, (B, J): ``sum_k a_ik [c_k = j, s_kj > s_ij]``.

    :param s_i: (B, J) pursuer i's stimuli.
    :param s: (B, K, J) every pursuer's stimuli.
    :param link_i: (B, K) pursuer i's link weights (zero on itself).
    :param tasks: (B, K) the task each other pursuer is seen on (-1: none).
    """
    onehot = tasks[:, :, None] == np.arange(s.shape[2])[None, None, :]
    stronger = s > s_i[:, None, :]
    return np.einsum("bk,bkj->bj", link_i, (onehot & stronger).astype(np.float64))


def response(s: np.ndarray, crowd: np.ndarray, theta0: float = THETA0) -> np.ndarray:
    """The response threshold model: ``T = s^2 / (s^2 + theta^2)``, ``theta = theta0 (1 + crowd)``;
    0 where the stimulus is 0."""
    theta = theta0 * (1.0 + crowd)
    return s * s / (s * s + theta * theta)


def threshold_score(resp: np.ndarray, previous: np.ndarray, fidelity: float = FIDELITY) -> np.ndarray:
    """The rule's choice as a score per evader, (..., J): the response, times ``1 + fidelity`` on the
    pursuer's previous task (``previous`` (..., J), nonzero there), so that its argmax keeps that task
    unless another's response is more than ``1 + fidelity`` times larger (task fidelity)."""
    return np.where(previous > 0, (1.0 + fidelity) * resp, resp)


def sequential_threshold(engine: SwarmEngine, prev: np.ndarray, theta0: float = THETA0, fidelity: float = FIDELITY,
                         comm_range: float = COMM_RANGE) -> np.ndarray:
    """One sequential pass of the response-threshold rule in pursuer index order, (B, I).

    Pursuer i sees the tasks chosen so far in this pass (pursuers k < i) and the previous tasks of
    the others (k > i); its threshold for evader j rises with its linked neighbours seen on j who
    feel a stronger stimulus (:func:`crowding`), and it takes the evader of largest
    :func:`threshold_score`. Pursuers with no stimulus (inactive, or no evader left) get -1. The loop
    is over pursuers because the decisions are sequential (SwarmAlloc-v0's MDP); each step is
    vectorized over worlds and evaders.

    :param prev: (B, I) int, each pursuer's previous task (-1: none).
    """
    s = stimulus(engine)
    link = adjacency(engine, comm_range)
    tasks = np.array(prev, dtype=np.int64, copy=True)
    if tasks.shape != (engine.n_worlds, engine.n_pursuers):
        raise ValueError(f"prev must have shape {(engine.n_worlds, engine.n_pursuers)}, got {tasks.shape}")
    for i in range(engine.n_pursuers):
        resp = response(s[:, i], crowding(s[:, i], s, link[:, i], tasks), theta0)
        previous = prev[:, i, None] == np.arange(engine.n_evaders)[None, :]
        best = np.argmax(threshold_score(resp, previous, fidelity), axis=1)
        tasks[:, i] = np.where(np.any(s[:, i] > 0.0, axis=1), best, -1)
    return tasks

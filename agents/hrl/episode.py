"""Batched episodes of a swarm policy: the policy protocol the evaluation needs, and the roll-out
that scores it (Re. with the path reward of eq. 13, outcome, captures, arrivals, collisions)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from swarm_gym.engine import SwarmEngine
from swarm_gym.envs.lower import path_rewards
from swarm_gym.observe import nearest_neighbour, nearest_obstacle


class SwarmPolicy(Protocol):
    """What the evaluation needs from a policy on a batched engine.

    ``reset(engine)`` starts new episodes in all worlds; ``step(engine)`` returns the world-frame
    pursuer velocities (B, I, 2) for :meth:`SwarmEngine.step` and the allocation (B, I) int (-1:
    none) that the path reward of eq. 13 measures r_int against; ``decision_seconds`` accumulates
    the wall time of the decisions (Ti.), simulator excluded.
    """

    decision_seconds: float

    def reset(self, engine: SwarmEngine) -> None: ...

    def step(self, engine: SwarmEngine) -> tuple[np.ndarray, np.ndarray]: ...


@dataclass
class EpisodeStats:
    """Per-world results of one batched episode.

    :ivar returns: (B,) Re.: the sum over the episode of the team path reward (eq. 13 summed over
        the pursuers active at each step), r_int measured against the policy's allocation.
    :ivar outcome: (B,) 1 pursuers win, -1 evaders win.
    :ivar captures, arrivals, collisions, steps: (B,) int totals.
    :ivar decision_seconds: wall seconds of the policy's decisions for the whole batch.
    :ivar pursuer_steps: (B,) int, pursuer-steps that earned a reward (the pursuers active at the
        start of each step, summed over the episode): ``returns / pursuer_steps`` is Re. per
        pursuer-step.
    """

    returns: np.ndarray
    outcome: np.ndarray
    captures: np.ndarray
    arrivals: np.ndarray
    collisions: np.ndarray
    steps: np.ndarray
    decision_seconds: float
    pursuer_steps: np.ndarray | None = None


def run_episode(policy: SwarmPolicy, engine: SwarmEngine, reset: bool = True) -> EpisodeStats:
    """Roll every world of ``engine`` out to the end of its episode under ``policy``.

    Worlds whose outcome is decided stop moving (the engine freezes them) while the others go on;
    the loop ends when every world is decided (at most ``max_steps`` steps). The reward of each
    step is computed as SwarmPath-v0 computes it (:func:`swarm_gym.envs.lower.path_rewards`,
    eq. 13) with the allocation the policy acted on; the simulator and the rewards are not timed.

    :param reset: reset the engine's worlds first (from their generators) and the policy.
    """
    if reset:
        engine.reset()
    policy.reset(engine)
    t_before = policy.decision_seconds
    ret = np.zeros(engine.n_worlds)
    pursuer_steps = np.zeros(engine.n_worlds, dtype=np.int64)
    for _ in range(engine.config.max_steps + 1):
        live = engine.outcome == 0
        if not live.any():
            break
        vel, alloc = policy.step(engine)
        active_before = engine.p_active & live[:, None]
        targets_before = engine.e_active.copy()
        engine.step(vel)
        _, nn_dist = nearest_neighbour(engine)
        _, no_dist = nearest_obstacle(engine)
        r = path_rewards(engine, np.asarray(alloc, dtype=np.int64), active_before, nn_dist, no_dist,
                         targets_before)
        ret += r.sum(axis=1)
        pursuer_steps += active_before.sum(axis=1)
    if not np.isfinite(ret).all():
        raise ValueError("episode returns contain NaN or inf")
    return EpisodeStats(returns=ret, outcome=engine.outcome.copy(), captures=engine.e_captured.sum(axis=1),
                        arrivals=engine.e_arrived.sum(axis=1), collisions=engine.collisions.copy(),
                        steps=engine.t.copy(), decision_seconds=policy.decision_seconds - t_before,
                        pursuer_steps=pursuer_steps)

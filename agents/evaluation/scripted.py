"""Scripted policies as swarm policies (allocation + pursuit rules), by name: ours
(:mod:`swarm_gym.policies`) and the paper's baselines (:mod:`agents.baselines`)."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from agents.baselines import BASELINES, REFERENCES
from agents.hrl.episode import SwarmPolicy
from swarm_gym.engine import SwarmEngine
from swarm_gym.policies import (
    GreedyLead,
    GreedyPursuit,
    nearest_evader,
    pure_pursuit,
    stand_still,
)


class ScriptedPolicy:
    """A scripted engine policy (:mod:`swarm_gym.policies`) in the :class:`~agents.hrl.policy.SwarmPolicy` shape.

    :param decide: ``engine -> (velocities (B, I, 2), allocation (B, I) or None)``; timed as the
        policy's decisions (Ti.).
    :param reset_fn: called on reset (for stateful policies).
    :param interaction_step: H of the reference allocation used for Re. when ``decide`` gives none.
    """

    def __init__(self, decide: Callable[[SwarmEngine], tuple[np.ndarray, np.ndarray | None]],
                 reset_fn: Callable[[], None] | None = None, interaction_step: int | None = None) -> None:
        self.decide = decide
        self.reset_fn = reset_fn
        self.interaction_step = interaction_step
        self.decision_seconds = 0.0
        self._ref = GreedyPursuit(horizon=interaction_step, refresh_on_loss=False)

    def reset(self, engine: SwarmEngine) -> None:
        if self.reset_fn is not None:
            self.reset_fn()
        self._ref.reset()

    def step(self, engine: SwarmEngine) -> tuple[np.ndarray, np.ndarray]:
        t0 = time.perf_counter()
        vel, alloc = self.decide(engine)
        self.decision_seconds += time.perf_counter() - t0
        if alloc is None:                     # reference allocation for r_int only, not timed
            alloc = self._ref.allocate(engine)
        return vel, alloc


def stand_still_policy() -> ScriptedPolicy:
    """Pursuers that never move (:func:`swarm_gym.policies.stand_still`)."""
    return ScriptedPolicy(lambda eng: (stand_still(eng), None))


def nearest_chase_policy() -> ScriptedPolicy:
    """Each pursuer heads at its nearest active evader (:func:`swarm_gym.policies.nearest_chase`)."""
    def decide(eng: SwarmEngine) -> tuple[np.ndarray, np.ndarray]:
        alloc = nearest_evader(eng)
        return pure_pursuit(eng, alloc), alloc
    return ScriptedPolicy(decide)


def engine_policy(policy: Any, interaction_step: int | None = None) -> ScriptedPolicy:
    """An engine policy with an allocation (``policy(engine) -> (B, I, 2)`` velocities, then
    ``policy.allocation`` (B, I), ``policy.reset()``: :class:`swarm_gym.policies.GreedyPursuit`,
    the baselines of :mod:`agents.baselines`) as a :class:`ScriptedPolicy`."""
    def decide(eng: SwarmEngine) -> tuple[np.ndarray, np.ndarray]:
        vel = policy(eng)
        return vel, policy.allocation.copy()
    return ScriptedPolicy(decide, reset_fn=policy.reset, interaction_step=interaction_step)


def greedy_pursuit_policy(horizon: int | None = None, refresh_on_loss: bool = True) -> ScriptedPolicy:
    """Greedy allocation on eq. 43 every H steps plus pure pursuit (:class:`swarm_gym.policies.GreedyPursuit`)."""
    return engine_policy(GreedyPursuit(horizon=horizon, refresh_on_loss=refresh_on_loss), horizon)


def greedy_lead_policy(horizon: int | None = None, refresh_on_loss: bool = True) -> ScriptedPolicy:
    """Greedy allocation on eq. 43 as :func:`greedy_pursuit_policy`, but each pursuer heads at its
    evader's predicted position (:class:`swarm_gym.policies.GreedyLead`; ours: the scripted teacher
    of the lower layer's default pre-training)."""
    return engine_policy(GreedyLead(horizon=horizon, refresh_on_loss=refresh_on_loss), horizon)


#: the scripted policies by name (factories: every call gives a fresh, stateless-at-start policy)
SCRIPTED: dict[str, Callable[[], SwarmPolicy]] = {
    "stand_still": stand_still_policy,
    "nearest_chase": nearest_chase_policy,
    "greedy_pursuit": greedy_pursuit_policy,
    "greedy_lead": greedy_lead_policy,
}
#: the paper's baselines (Sec. V-B), under the same names with underscores
SCRIPTED |= {name.replace("-", "_"): (lambda make=make: engine_policy(make())) for name, make in BASELINES.items()}
#: our own stronger references (:data:`agents.baselines.REFERENCES`), shown beside the paper's
SCRIPTED |= {name.replace("-", "_"): (lambda make=make: engine_policy(make(), make().horizon))
             for name, make in REFERENCES.items()}
#: every scripted policy that the evaluation tables and the demo play, ours and the paper's
DEFAULT_SCRIPTED = tuple(SCRIPTED)


def scripted_policy(name: str) -> SwarmPolicy:
    """A fresh scripted policy by name (see :data:`SCRIPTED`)."""
    if name not in SCRIPTED:
        raise ValueError(f"unknown policy {name!r}; scripted policies are {', '.join(SCRIPTED)}")
    return SCRIPTED[name]()

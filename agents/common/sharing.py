"""Actor sharing of the lower layer: which weight set (group) each pursuer's actor uses.

Shared by the torch actors (:mod:`agents.lower.policies`) and their numpy forward
(:mod:`agents.inference`), which must agree on it; torch-free.
"""

from __future__ import annotations

import numpy as np

#: ``"per_agent"``: one actor per pursuer (the paper); ``"level"``: one per ability level
#: (pursuer i has level ``i % n_ability_levels``); ``"all"``: one for every pursuer
SHARE_MODES = ("per_agent", "level", "all")
#: the actor heads of :class:`agents.lower.policies.MultiAgentActor` (see :mod:`agents.lower.heads`)
ACTION_HEADS = ("tanh", "polar", "residual", "intercept")


def n_actor_groups(share_actor: str, n_agents: int, n_ability_levels: int) -> int:
    """The number of distinct actors (weight sets) of a swarm of ``n_agents`` trained pursuers."""
    if share_actor not in SHARE_MODES:
        raise ValueError(f"share_actor must be one of {SHARE_MODES}, got {share_actor!r}")
    return {"per_agent": n_agents, "level": n_ability_levels, "all": 1}[share_actor]


def actor_groups(share_actor: str, n: int, n_ability_levels: int, n_trained: int) -> np.ndarray:
    """The actor group of each of ``n`` pursuers (any swarm size in the shared modes).

    :param n_trained: the swarm size the actors were built for (``"per_agent"`` acts on it only).
    """
    if share_actor == "per_agent":
        if n != n_trained:
            raise ValueError(f"share_actor='per_agent' has {n_trained} actors; got {n} agents "
                             "(use share_actor='level' or 'all' to act on another swarm size)")
        return np.arange(n)
    if share_actor == "level":
        return np.arange(n) % n_ability_levels
    if share_actor == "all":
        return np.zeros(n, dtype=np.int64)
    raise ValueError(f"share_actor must be one of {SHARE_MODES}, got {share_actor!r}")

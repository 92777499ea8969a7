"""The scripted baselines of the paper's Sec. V-B, one module each.

Every baseline is an engine policy with the interface of
:class:`~swarm_gym.policies.GreedyPursuit`: ``reset()``, ``allocate(engine) -> (B, I)`` (evader
per pursuer, -1 none) and ``__call__(engine) -> (B, I, 2)`` world-frame velocities of speed at most
v_max, vectorized over the engine's B worlds. They read the engine's state only, as the project's
scripted policies do, and play through the same evaluation code
(:func:`swarm_gym.calibrate.run_instances`).

- ``"expert-system"``: :class:`~agents.baselines.expert.ExpertSystem` [hou2023hierarchical].
- ``"game-theory"``: :class:`~agents.baselines.game_theory.GameTheoryPursuit` [liu2022distributed].
- ``"heuristic"``: :class:`~agents.baselines.heuristic.AdaptiveNetworkPursuit` [xia2023dynamic].

Our own stronger scripted references (:data:`REFERENCES`) are shown beside them and are not part
of the calibration's bands:

- ``"threshold-intercept"``: :class:`~agents.baselines.threshold_intercept.ThresholdIntercept`,
  the heuristic's threshold allocation as one sequential pass over the interception teacher.

The end-to-end DRL baseline [qu2023pursuit] needs training: :mod:`agents.baselines.e2e_drl` (MADDPG
on an observation of all evaders; not imported here, so that the scripted ones load without torch).
"""

from __future__ import annotations

from collections.abc import Callable

from agents.baselines.expert import ExpertSystem
from agents.baselines.game_theory import GameTheoryPursuit
from agents.baselines.heuristic import AdaptiveNetworkPursuit
from agents.baselines.threshold_intercept import ThresholdIntercept

#: factories of fresh baseline policies by name
BASELINES: dict[str, Callable[[], ExpertSystem | GameTheoryPursuit | AdaptiveNetworkPursuit]] = {
    "expert-system": ExpertSystem,
    "game-theory": GameTheoryPursuit,
    "heuristic": AdaptiveNetworkPursuit,
}

#: our own scripted references, stronger than the paper's baselines (not in the calibration's bands)
REFERENCES: dict[str, Callable[[], ThresholdIntercept]] = {
    "threshold-intercept": ThresholdIntercept,
}

__all__ = ["BASELINES", "REFERENCES", "AdaptiveNetworkPursuit", "ExpertSystem", "GameTheoryPursuit",
           "ThresholdIntercept"]

"""``threshold_intercept`` (ours): the heuristic's threshold allocation as one sequential pass over
the interception teacher. A scripted reference stronger than the paper's baselines, shown beside
them; the calibration's bands are held against the paper's baselines, not against it
(docs/differences.md).

Why it exists: it shows what the paper's sequential per-pursuer MDP can represent with this
project's own parts, and it is the rule that the upper layer imitates
(:mod:`agents.itm.imitation`). Measured: docs/notebook/2026-12-21-threshold-intercept.md.
"""

from __future__ import annotations

import numpy as np

from agents.baselines.common import check_positive
from agents.lower.teachers import InterceptPursuit
from swarm_gym.constants import H_MIN
from swarm_gym.engine import SwarmEngine
from swarm_gym.observe import lower_observation
from swarm_gym.policies import ReallocatingPolicy, action_to_velocity, check_horizon
from swarm_gym.threat import COMM_RANGE, FIDELITY, THETA0, sequential_threshold

#: re-allocation period of the reference (the paper preset's floor h_min of eq. 21)
THRESHOLD_HORIZON = H_MIN


class ThresholdIntercept(ReallocatingPolicy):
    """Sequential response-threshold allocation plus route interception (ours).

    - allocation: :func:`swarm_gym.threat.sequential_threshold`, one pass in pursuer index order
      (SwarmAlloc-v0's order): pursuer i sees this round's choices of pursuers k < i and the
      previous tasks of k > i; its threshold for evader j rises with its linked neighbours
      (within ``comm_range``) seen on j who feel a stronger stimulus (capture probability times
      the evader's urgency), and it keeps its previous task unless another's response is
      ``1 + fidelity`` times larger. Re-allocated every ``horizon`` steps and as soon as a target
      leaves play (:class:`~swarm_gym.policies.ReallocatingPolicy`);
    - motion: the eq. 7 interception teacher (:class:`~agents.lower.teachers.InterceptPursuit`) on
      each pursuer's own observation of its allocated evader.

    :param horizon: H, steps between two allocations.
    :param theta0: base response threshold.
    :param fidelity: task fidelity.
    :param comm_range: link range (m) of the crowding term.
    """

    def __init__(self, horizon: int = THRESHOLD_HORIZON, theta0: float = THETA0, fidelity: float = FIDELITY,
                 comm_range: float = COMM_RANGE) -> None:
        super().__init__(horizon=check_horizon(horizon), refresh_on_loss=True)
        self.theta0 = check_positive("theta0", theta0)
        self.fidelity = check_positive("fidelity", fidelity, allow_zero=True)
        self.comm_range = check_positive("comm_range", comm_range)
        self._teacher: InterceptPursuit | None = None
        self._teacher_for: object = None

    def _allocate_worlds(self, engine: SwarmEngine, worlds: np.ndarray) -> np.ndarray:
        prev = self.allocation if self.allocation is not None else np.full(
            (engine.n_worlds, engine.n_pursuers), -1, dtype=np.int64)
        return sequential_threshold(engine, prev, self.theta0, self.fidelity, self.comm_range)[worlds]

    def __call__(self, engine: SwarmEngine) -> np.ndarray:
        alloc = self.allocate(engine)
        if self._teacher is None or self._teacher_for is not engine.config:
            self._teacher, self._teacher_for = InterceptPursuit.for_scenario(engine.config), engine.config
        action = self._teacher(lower_observation(engine, alloc))
        return action_to_velocity(action, engine.p_vmax) * engine.p_active[..., None]

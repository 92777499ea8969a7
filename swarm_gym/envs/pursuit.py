"""SwarmPursuit: SwarmPath-v0 without an allocation layer, for the end-to-end DRL baseline.

The same batched worlds, actions (eq. 8) and rewards (eq. 13) as :class:`SwarmPathVecEnv`, with two
changes: each pursuer observes every evader (:func:`swarm_gym.observe.all_evaders_observation`,
(I, 12 + 4 n_slots)) instead of an allocated target, and the intrinsic reward r_int (eq. 9) is
measured to the pursuer's nearest active evader, re-chosen every step
(:func:`swarm_gym.policies.nearest_evader`), since no layer allocates targets. The nearest-evader
index enters the reward only; the policy never sees it.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

from swarm_gym.envs.batched import BatchedVecEnv
from swarm_gym.envs.lower import LowerCore
from swarm_gym.envs.path import OBS_BOUND, SwarmPathVecEnv
from swarm_gym.observe import EVADER_SLOT_DIM, OWN_COLUMNS, all_evaders_observation
from swarm_gym.policies import nearest_evader
from swarm_gym.scenario import ScenarioConfig, resolve
from swarm_gym.validation import check_int


def pursuit_obs_dim(n_slots: int) -> int:
    """Columns of one row of :func:`~swarm_gym.observe.all_evaders_observation`."""
    return OWN_COLUMNS.size + EVADER_SLOT_DIM * n_slots


class AllEvadersCore(LowerCore):
    """:class:`LowerCore` whose observation shows every evader (nearest first, ``n_slots`` slots)
    and whose r_int follows the nearest evader (allocator ``nearest_evader``, H = 1)."""

    def __init__(self, config: ScenarioConfig, n_worlds: int, n_slots: int) -> None:
        super().__init__(config, n_worlds, allocator=nearest_evader, interaction_step=1)
        self.n_slots = check_int("n_slots", n_slots)
        self.obs_dim = pursuit_obs_dim(self.n_slots)

    def observe(self) -> np.ndarray:
        nn_idx, no_idx = self._nearest if self._nearest is not None else (None, None)
        return all_evaders_observation(self.engine, self.n_slots, nn_idx=nn_idx, no_idx=no_idx)


class SwarmPursuitVecEnv(SwarmPathVecEnv):
    """``n_envs`` batched worlds of the end-to-end pursuit task (module docstring), with SB3's
    auto-reset and the ``info`` dicts of SwarmPath-v0 (``agent_rewards``, ``agent_active``, ...).

    :param n_slots: evader slots per observation row (default: the scenario's J, every evader).
    :param overrides: ScenarioConfig fields.
    """

    def __init__(self, n_envs: int = 8, scenario: str | ScenarioConfig | None = "V10", n_slots: int | None = None,
                 seed: int | None = None, **overrides: Any) -> None:
        self.config = resolve(scenario, **overrides)
        n_slots = self.config.n_evaders if n_slots is None else n_slots
        core = AllEvadersCore(self.config, check_int("n_envs", n_envs), n_slots)
        obs = spaces.Box(-OBS_BOUND, OBS_BOUND, shape=(self.config.n_pursuers, core.obs_dim), dtype=np.float32)
        act = spaces.Box(-1.0, 1.0, shape=(self.config.n_pursuers, 2), dtype=np.float32)
        BatchedVecEnv.__init__(self, core, obs, act, seed=seed, render_modes=["rgb_array"])
        self._actions = None

    @property
    def n_slots(self) -> int:
        return self.core.n_slots

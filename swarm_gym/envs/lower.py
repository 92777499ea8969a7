"""The lower layer's logic for B worlds at once, shared by every env that runs path planning.

:class:`LowerCore` owns a batched engine, the current allocation and its refresh schedule
(every H steps), turns Box actions into velocities (eq. 8), and computes the per-pursuer path
rewards (eqs. 9-13) and observations (eq. 7). ``SwarmPath-v0`` is its B = 1 case, the batched
``SwarmPathVecEnv`` its B = n case, and ``SwarmHRL-v0`` runs it between two allocations.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from swarm_gym import rewards as R
from swarm_gym.engine import StepEvents, SwarmEngine
from swarm_gym.envs._kernels import lower_step_kernel, pack_reward_constants
from swarm_gym.observe import lower_observation, nearest_neighbour, nearest_obstacle
from swarm_gym.policies import clipped_action_velocity, greedy_allocation
from swarm_gym.scenario import ScenarioConfig
from swarm_gym.validation import check_int

Allocator = Callable[[SwarmEngine], np.ndarray]


def validate_box_action(action: np.ndarray, shape: tuple[int, ...], name: str = "action") -> np.ndarray:
    """Check shape and finiteness of a Box action, then clip it to [-1, 1] (out-of-range = clipped)."""
    a = np.asarray(action, dtype=np.float64)
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{name} contains NaN or inf")
    return np.clip(a, -1.0, 1.0, out=a if a is not action else None)


def path_rewards(engine: SwarmEngine, allocation: np.ndarray, active_before: np.ndarray,
                 nn_dist: np.ndarray, no_dist: np.ndarray, targets_before: np.ndarray) -> np.ndarray:
    """Per-pursuer r_path (eq. 13) after a step, (B, I); zero for pursuers frozen before the step.

    r_int (eq. 9) uses the distance to the allocated evader (to its route, while ahead of it, with
    ``ScenarioConfig.route_reward``: :func:`swarm_gym.rewards.route_distance`); it is 0 where there is none and where
    the allocated evader had left play (captured or arrived) before the step, since the observation
    no longer shows it (ours: zeroed until the next allocation; docs/differences.md).
    The step in which the target leaves play still pays its r_int, capture bonus included. r_avo
    (eqs. 10-12) uses the distances to the nearest obstacle and nearest active neighbour.

    :param targets_before: (B, J) bool, the evaders in play before the step (``e_active``).
    """
    c = engine.config
    safe = np.maximum(allocation, 0)
    has = (allocation >= 0) & np.take_along_axis(targets_before, safe, axis=1)
    tgt = np.take_along_axis(engine.e_pos, safe[..., None], axis=1)
    d_t = np.sqrt(np.sum((tgt - engine.p_pos) ** 2, axis=-1))
    aim = R.route_distance(engine.p_pos, tgt, c.target) if c.route_reward else None
    r_int = np.where(has, R.intrinsic_reward(d_t, engine.capture_radius, c.r_a, aim), 0.0)
    r_obs = R.obstacle_avoidance_reward(no_dist, c.agent_radius, c.obstacle_radius, c.d_thr, c.r_b)
    r_nbr = R.neighbour_avoidance_reward(nn_dist, c.agent_radius, c.d_thr, c.r_c)
    r = R.path_reward(r_int, R.avoidance_reward(r_obs, r_nbr), c.w2)
    return np.where(active_before, r, 0.0)


class LowerCore:
    """Path planning in B worlds: allocation schedule, actions, rewards and observations.

    :param config: the scenario.
    :param n_worlds: B.
    :param allocator: ``engine -> (B, I) int`` allocation (default: greedy on eq. 43).
    :param interaction_step: H, steps between two allocator calls.
    :param ability_obs: append rho_c and v_max to each observation row.
    :param compiled: nearest entities and rewards by the compiled kernel when numba is available
        (the same bytes as the numpy path, which runs otherwise).
    """

    def __init__(self, config: ScenarioConfig, n_worlds: int = 1, allocator: Allocator | None = None,
                 interaction_step: int | None = None, ability_obs: bool = False, compiled: bool = True) -> None:
        self.config = config
        self.engine = SwarmEngine(config, n_worlds=n_worlds)
        if allocator is None:
            allocator = greedy_allocation
        self.allocator = allocator
        self.ability_obs = ability_obs
        self.interaction_step = config.interaction_step if interaction_step is None else interaction_step
        self.set_interaction_step(self.interaction_step)
        self.allocation = np.full((n_worlds, config.n_pursuers), -1, dtype=np.int64)
        self.since_alloc = np.zeros(n_worlds, dtype=np.int64)
        self.obs_dim = 16 + (2 if ability_obs else 0)
        self._nearest: tuple[np.ndarray, np.ndarray] | None = None
        self._kernel = lower_step_kernel() if compiled else None
        self._reward_consts = pack_reward_constants(config)

    def set_interaction_step(self, h: int) -> None:
        self.interaction_step = check_int("interaction_step H", h)

    def reset(self, worlds: np.ndarray | None = None) -> None:
        idx = np.arange(self.engine.n_worlds) if worlds is None else np.asarray(worlds)
        self.engine.reset(idx)
        self._nearest = None
        self.allocate(idx)

    def allocate(self, worlds: np.ndarray) -> None:
        """Refresh the allocation of the given worlds from the allocator."""
        if len(worlds) == 0:
            return
        alloc = np.asarray(self.allocator(self.engine), dtype=np.int64)
        self.allocation[worlds] = alloc[worlds]
        self.since_alloc[worlds] = 0

    def observe(self) -> np.ndarray:
        """Eq. 7 observations (B, I, obs_dim) of the current state."""
        nn_idx, no_idx = self._nearest if self._nearest is not None else (None, None)
        return lower_observation(self.engine, self.allocation, ability=self.ability_obs, nn_idx=nn_idx,
                                 no_idx=no_idx)

    def step(self, action: np.ndarray, worlds: np.ndarray | None = None) -> tuple[np.ndarray, StepEvents, np.ndarray]:
        """One lower step in every world (or in the worlds of the bool mask ``worlds``; the others
        are paused: no move, zero rewards, no allocation refresh, see :meth:`SwarmEngine.step`).

        :param action: (B, I, 2) float64, validated and clipped by the caller (:func:`validate_box_action`).
        :return: (agent rewards (B, I) float64, events, active_before (B, I)).
        """
        eng = self.engine
        live = eng.outcome == 0 if worlds is None else (eng.outcome == 0) & worlds
        active_before = eng.p_active & live[:, None]
        targets_before = eng.e_active.copy()
        events = eng.step(clipped_action_velocity(action, eng.p_vmax), worlds)
        if self._kernel is not None:
            b, i = eng.n_worlds, eng.n_pursuers
            nn_idx, no_idx = np.empty((b, i), dtype=np.int64), np.empty((b, i), dtype=np.int64)
            nn_dist, no_dist, r = np.empty((b, i)), np.empty((b, i)), np.empty((b, i))
            self._kernel(eng.p_pos, eng.p_active, active_before, eng.e_pos, targets_before, self.allocation,
                         eng.o_pos, eng.capture_radius, self._reward_consts, nn_idx, nn_dist, no_idx, no_dist, r)
        else:
            nn_idx, nn_dist = nearest_neighbour(eng)
            no_idx, no_dist = nearest_obstacle(eng)
            r = path_rewards(eng, self.allocation, active_before, nn_dist, no_dist, targets_before)
        self._nearest = (nn_idx, no_idx)          # reused by observe() until the next reset or step
        stepped = np.ones(eng.n_worlds, dtype=bool) if worlds is None else worlds
        self.since_alloc += stepped
        due = np.nonzero(stepped & (eng.outcome == 0) & (self.since_alloc >= self.interaction_step))[0]
        self.allocate(due)
        return r, events, active_before

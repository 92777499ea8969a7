"""SwarmPath-v0: the lower layer's Dec-POMDP (paper Sec. IV-B, eqs. 7-13).

All pursuers act at once: observation (I, 16) (eq. 7 per pursuer), action (I, 2) in [-1, 1]
(eq. 8), team reward = sum of the per-pursuer path rewards (eq. 13), which are also returned in
``info["agent_rewards"]``. The allocation comes from a pluggable allocator (default: greedy on
eq. 43), refreshed every H steps.

Episode end: when rules 4-5 decide the game, at the time limit T_l at the latest. Rule 5 decides
a game still open at T_l, so that step is terminal too (``terminated=True``, ``truncated=False``;
the VecEnv's ``info["TimeLimit.truncated"]`` is False): replay buffers do not bootstrap through it.

:class:`SwarmPathVecEnv` is the natively batched SB3 ``VecEnv`` of the same env: one engine call
steps every world.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn

from swarm_gym.envs.batched import BatchedVecEnv
from swarm_gym.envs.lower import Allocator, LowerCore, validate_box_action
from swarm_gym.scenario import ScenarioConfig, resolve
from swarm_gym.validation import check_int

OBS_BOUND = 10.0


def lower_spaces(config: ScenarioConfig, ability_obs: bool) -> tuple[spaces.Box, spaces.Box]:
    dim = 16 + (2 if ability_obs else 0)
    obs = spaces.Box(-OBS_BOUND, OBS_BOUND, shape=(config.n_pursuers, dim), dtype=np.float32)
    act = spaces.Box(-1.0, 1.0, shape=(config.n_pursuers, 2), dtype=np.float32)
    return obs, act


def step_infos(core: LowerCore, agent_rewards: np.ndarray, events: Any, dones: np.ndarray) -> list[dict[str, Any]]:
    """The documented ``info`` dict of every world after a lower step (docs/interfaces.md).

    Built from whole-batch arrays: one copy or reduction per key for all worlds, then per world a
    dict of Python scalars and row views of those fresh arrays (nothing is shared with the env's
    state, and nothing from one step is reused by the next).
    """
    eng = core.engine
    rewards = agent_rewards.astype(np.float32)
    active, allocation = eng.p_active.copy(), core.allocation.copy()
    captures, arrivals = eng.e_captured.sum(axis=1).tolist(), eng.e_arrived.sum(axis=1).tolist()
    collisions, outcome = eng.collisions.tolist(), eng.outcome.tolist()
    step_captures, step_collisions = events.new_captures.sum(axis=1).tolist(), events.new_collisions.tolist()
    infos = [{"agent_rewards": rewards[b], "agent_active": active[b], "allocation": allocation[b],
              "captures": captures[b], "arrivals": arrivals[b], "collisions": collisions[b],
              "step_captures": step_captures[b], "step_collisions": step_collisions[b], "outcome": outcome[b]}
             for b in range(eng.n_worlds)]
    for b in np.flatnonzero(dones).tolist():
        infos[b]["is_success"] = outcome[b] == 1
    return infos


class SwarmPathEnv(gym.Env):
    """Lower-layer path planning for all pursuers of one world (``gym.make("SwarmPath-v0")``).

    ## Description
    The lower layer's Dec-POMDP of Sec. IV-B: every pursuer moves toward the evader that an
    allocator gave it, avoiding the others and the moving obstacles. The allocation is refreshed
    every H steps (default: greedy on eq. 43); the env steps all I pursuers at once.

    ## Action Space
    ``Box(-1, 1, (I, 2), float32)``: per pursuer, ``a[:, 0]`` gives the speed
    ``(a0 + 1) / 2 * v_max`` and ``a[:, 1]`` the heading ``pi * a1`` (eq. 8). Values outside
    [-1, 1] are clipped; NaN, inf or a wrong shape raise ``ValueError``.

    ## Observation Space
    ``Box(-10, 10, (I, 16), float32)``: eq. 7 per pursuer, ``(p_i, p_j, p_i^n, p_k, v_i, v_j,
    v_i^n, v_k)`` (own position scaled to [-1, 1], the allocated evader, nearest neighbour and
    nearest obstacle relative to it, / 10 m; velocities in m/s). ``ability_obs=True``: (I, 18), rho_c
    and v_max appended. Missing entities and frozen pursuers give zeros.

    ## Rewards
    The team reward, the sum of eq. 13 over the pursuers active at the start of the step; the
    per-pursuer values are ``info["agent_rewards"]`` (I,).

    ## Starting State
    A random instance (:meth:`~swarm_gym.engine.SwarmEngine.reset`), allocated by the allocator.

    ## Episode End
    ``terminated=True`` at the step that decides the game: rule 4 (more than half of the evaders
    captured or arrived, or none left), or at the time limit T_l rule 5 (the pursuers win when at
    most half arrived). ``truncated`` is always False: no game ends undecided, so replay buffers
    never bootstrap through the last step.

    ## Info
    ``agent_rewards``, ``agent_active``, ``allocation``, ``captures``, ``arrivals``,
    ``collisions``, ``step_captures``, ``step_collisions``, ``outcome`` and, at the end,
    ``is_success`` (docs/interfaces.md).

    ## Arguments
    :param scenario: preset name (``"V10"``, ``"V20-O8"``...) or a ScenarioConfig.
    :param allocator: ``engine -> (B, I) int``; default greedy on eq. 43.
    :param interaction_step: H, steps between two allocations (default: the scenario's).
    :param ability_obs: append rho_c and v_max to each row (observation (I, 18)).
    :param render_mode: ``"rgb_array"`` or ``"human"``.
    :param overrides: ScenarioConfig fields, e.g. ``n_obstacles=8, max_steps=100``.

    ## Version History
    * v0: the first version (the step that reaches T_l is terminal, not truncated).
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 8}

    def __init__(self, scenario: str | ScenarioConfig | None = "V10", allocator: Allocator | None = None,
                 interaction_step: int | None = None, ability_obs: bool = False,
                 render_mode: str | None = None, **overrides: Any) -> None:
        self.config = resolve(scenario, **overrides)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.render_mode = render_mode
        self.core = LowerCore(self.config, 1, allocator, interaction_step, ability_obs)
        self.observation_space, self.action_space = lower_spaces(self.config, ability_obs)
        self._done = True

    @property
    def engine(self):  # noqa: ANN201 - the batched engine, B = 1
        return self.core.engine

    def set_interaction_step(self, h: int) -> None:
        self.core.set_interaction_step(h)

    def get_interaction_step(self) -> int:
        return self.core.interaction_step

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self.core.engine.rngs = [self.np_random]
        self.core.reset()
        self._done = False
        return self.core.observe()[0], {"allocation": self.core.allocation[0].copy()}

    def step(self, action: np.ndarray):
        if self._done:
            raise RuntimeError("step() called on a finished episode; call reset() first")
        a = validate_box_action(action, self.action_space.shape)
        r, events, _ = self.core.step(a[None])
        terminated, truncated = bool(events.terminated[0]), bool(events.truncated[0])
        self._done = terminated or truncated
        info = step_infos(self.core, r, events, np.array([self._done]))[0]
        if self.render_mode == "human":
            self.render()
        return self.core.observe()[0], float(r[0].sum()), terminated, truncated, info

    def render(self):
        from swarm_gym import render

        if self.render_mode == "rgb_array":
            return render.render_frame(self.engine, world=0, allocation=self.core.allocation[0])
        if self.render_mode == "human":
            render.render_human(self.engine, world=0, allocation=self.core.allocation[0])
        return None

    def close(self) -> None:
        if self.render_mode == "human":
            from swarm_gym import render

            render.close_human()


class SwarmPathVecEnv(BatchedVecEnv):
    """SwarmPath-v0 for ``n_envs`` worlds in one batched engine, with SB3's auto-reset.

    World b is seeded like ``DummyVecEnv`` seeds its b-th env (``seed + b``), so it follows the
    same trajectory as ``SwarmPathEnv`` reset with that seed.
    """

    def __init__(self, n_envs: int = 8, scenario: str | ScenarioConfig | None = "V10",
                 allocator: Allocator | None = None, interaction_step: int | None = None,
                 ability_obs: bool = False, seed: int | None = None, **overrides: Any) -> None:
        self.config = resolve(scenario, **overrides)
        core = LowerCore(self.config, check_int("n_envs", n_envs), allocator, interaction_step, ability_obs)
        super().__init__(core, *lower_spaces(self.config, ability_obs), seed=seed, render_modes=["rgb_array"])
        self._actions: np.ndarray | None = None

    def reset(self) -> VecEnvObs:
        self._seed_worlds()
        self.core.reset()
        self.reset_infos = [{"allocation": self.core.allocation[b].copy()} for b in range(self.num_envs)]
        return self.core.observe()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = validate_box_action(actions, (self.num_envs, *self.action_space.shape), "actions")

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        r, events, _ = self.core.step(self._actions)
        self._actions = None
        dones = events.terminated | events.truncated
        obs = self.core.observe()
        infos = step_infos(self.core, r, events, dones)
        finished = np.nonzero(dones)[0]
        if finished.size:
            for b in finished:
                infos[b]["terminal_observation"] = obs[b]
                infos[b]["TimeLimit.truncated"] = bool(events.truncated[b])
                infos[b]["episode_outcome"] = int(events.outcome[b])
            self.core.reset(finished)
            obs = self.core.observe()
        return obs, r.sum(axis=1).astype(np.float32), dones, infos

    def set_interaction_step(self, h: int) -> None:
        self.core.set_interaction_step(h)

    def get_interaction_step(self) -> int:
        return self.core.interaction_step

    def get_images(self) -> Sequence[np.ndarray | None]:
        from swarm_gym import render

        return [render.render_frame(self.engine, world=b, allocation=self.core.allocation[b])
                for b in range(self.num_envs)]

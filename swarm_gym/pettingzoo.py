"""A PettingZoo ``ParallelEnv`` view of the lower layer (SwarmPath-v0).

Agents are ``pursuer_0 .. pursuer_{I-1}``; each observes its own row of eq. 7 (16 values, or 18
with ``ability_obs``) and acts with a (2,) Box action in [-1, 1] (eq. 8). A pursuer that captures
an evader freezes (rule 3): it is terminated and leaves ``agents`` for good. When the outcome is
decided every remaining pursuer is terminated, at the time limit T_l too (rule 5 decides the
game there); no agent is ever truncated.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from swarm_gym.envs.lower import Allocator, LowerCore, validate_box_action
from swarm_gym.envs.path import OBS_BOUND
from swarm_gym.scenario import ScenarioConfig, resolve


class SwarmPathParallelEnv(ParallelEnv):
    """Decentralised view of SwarmPath-v0: one observation, action and reward per pursuer."""

    metadata = {"render_modes": ["rgb_array"], "name": "swarm_path_v0", "is_parallelizable": True}

    def __init__(self, scenario: str | ScenarioConfig | None = "V10", allocator: Allocator | None = None,
                 interaction_step: int | None = None, ability_obs: bool = False,
                 render_mode: str | None = None, **overrides: Any) -> None:
        self.config = resolve(scenario, **overrides)
        self.render_mode = render_mode
        self.core = LowerCore(self.config, 1, allocator, interaction_step, ability_obs)
        self.possible_agents = [f"pursuer_{i}" for i in range(self.config.n_pursuers)]
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self._obs_dim = self.core.obs_dim
        self._rng: np.random.Generator | None = None

    @functools.cache  # noqa: B019 - spaces must be the same object each call
    def observation_space(self, agent: str) -> spaces.Box:
        return spaces.Box(-OBS_BOUND, OBS_BOUND, shape=(self._obs_dim,), dtype=np.float32)

    @functools.cache  # noqa: B019
    def action_space(self, agent: str) -> spaces.Box:
        return spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None or self._rng is None:
            self._rng = np.random.default_rng(seed)
        self.core.engine.rngs = [self._rng]
        self.core.reset()
        self.agents = list(self.possible_agents)
        obs = self.core.observe()[0]
        return ({a: obs[i] for i, a in enumerate(self.agents)},
                {a: {"allocation": int(self.core.allocation[0, i])} for i, a in enumerate(self.agents)})

    def step(self, actions: dict[str, np.ndarray]):
        if not self.agents:
            raise RuntimeError("step() called with no live agents; call reset() first")
        unknown = sorted(set(actions) - set(self.agents))
        if unknown:
            raise ValueError(f"actions given for agents not in play: {unknown}")
        joint = np.tile(np.array([-1.0, 0.0]), (self.config.n_pursuers, 1))     # zero speed by default
        for agent, act in actions.items():
            joint[self._index[agent]] = validate_box_action(act, (2,), f"action of {agent}")
        r, events, _ = self.core.step(joint[None])
        obs = self.core.observe()[0]
        eng = self.core.engine
        episode_over = bool(events.terminated[0])           # rules 4-5, the step reaching T_l included
        time_up = bool(events.truncated[0])                 # never, as the engine decides at T_l
        live = self.agents
        observations = {a: obs[self._index[a]] for a in live}
        rewards = {a: float(r[0, self._index[a]]) for a in live}
        terminations = {a: episode_over or not bool(eng.p_active[0, self._index[a]]) for a in live}
        truncations = {a: time_up and not terminations[a] for a in live}
        infos = {a: {"allocation": int(self.core.allocation[0, self._index[a]]),
                     "outcome": int(eng.outcome[0])} for a in live}
        self.agents = [a for a in live if not (terminations[a] or truncations[a])]
        return observations, rewards, terminations, truncations, infos

    def render(self):
        if self.render_mode == "rgb_array":
            from swarm_gym import render

            return render.render_frame(self.core.engine, world=0, allocation=self.core.allocation[0])
        return None

    def state(self) -> np.ndarray:
        """The global state of eq. 6_1 (all pursuers' and evaders' p and v), flattened, float32."""
        eng = self.core.engine
        return np.concatenate([eng.p_pos[0], eng.p_vel[0], eng.e_pos[0], eng.e_vel[0]], axis=0).ravel().astype(
            np.float32)

    def close(self) -> None:
        return None


def parallel_env(**kwargs: Any) -> SwarmPathParallelEnv:
    """PettingZoo-style constructor."""
    return SwarmPathParallelEnv(**kwargs)

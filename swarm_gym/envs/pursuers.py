"""SwarmPursuit with one sub-env per pursuer: the agent-as-env view of the end-to-end task, for a
single-agent learner with parameter sharing (SuperSuit's ``pettingzoo_env_to_vec_env``, MARL
parameter sharing).

Every pursuer of every one of the B batched worlds (:class:`~swarm_gym.envs.pursuit.AllEvadersCore`)
is one env of an SB3 ``VecEnv`` of ``B * I`` envs, pursuer i of world b at index ``b * I + i``. One
``step`` moves every world once; no Python loop runs over the agents except to build SB3's list of
info dicts.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvObs, VecEnvStepReturn

from swarm_gym.envs.batched import BatchedVecEnv
from swarm_gym.envs.lower import validate_box_action
from swarm_gym.envs.path import OBS_BOUND
from swarm_gym.envs.pursuit import AllEvadersCore
from swarm_gym.observe import POS_SCALE
from swarm_gym.policies import nearest_evader
from swarm_gym.rewards import PursuitRewards
from swarm_gym.scenario import ScenarioConfig, resolve
from swarm_gym.validation import check_int


def evader_distance(engine: Any, evader: np.ndarray) -> np.ndarray:
    """Each pursuer's distance to the evader ``evader`` (B, I) names, where that evader is now (in
    play or not), (B, I); inf where ``evader`` is -1."""
    j = np.maximum(evader, 0)[..., None]
    pos = np.take_along_axis(engine.e_pos, np.broadcast_to(j, (*j.shape[:2], 2)), axis=1)        # (B, I, 2)
    return np.where(evader >= 0, np.sqrt(np.sum((engine.p_pos - pos) ** 2, axis=-1)), np.inf)


class PursuerVecEnv(BatchedVecEnv):
    """The end-to-end pursuit task with every pursuer as one env (module docstring).

    ## Description
    The pursuers of B worlds of a scenario defend the target point against the evaders with no
    allocation layer; each pursuer is one env of this VecEnv, so that one policy with shared
    weights plays them all.

    ## Action Space
    ``Box(-1, 1, (2,), float32)`` per env: the pursuer's eq. 8 action, ``(a0 + 1) / 2 * v_max`` the
    speed and ``pi * a1`` the heading. Out-of-range values are clipped; NaN, inf or a wrong shape
    raise ``ValueError``. The actions of pursuers out of play are ignored.

    ## Observation Space
    ``Box(-10, 10, (12 + 4 n_slots,), float32)`` per env: the pursuer's row of
    :func:`~swarm_gym.observe.all_evaders_observation` (12 own columns of eq. 7, then ``n_slots``
    slots of an evader in play, nearest first: relative position / 10 m, velocity). Empty slots
    and the whole row of a pursuer out of play (it captured, rule 3) are zeros.

    ## Rewards
    :class:`~swarm_gym.rewards.PursuitRewards` per env: the team's captures, arrivals and outcome,
    shared by the pursuers in play at the start of the step, plus the pursuer's own progress
    toward its nearest evader. A pursuer out of play gets 0.

    ## Starting State
    A random instance in each world, world b seeded ``seed + b`` at the first reset (as
    :class:`~swarm_gym.envs.batched.BatchedVecEnv`).

    ## Episode End
    When rules 4-5 decide a world's game (at T_l at the latest), all of its I envs are done at
    once (never truncated: ``TimeLimit.truncated`` is False) and the world starts a new game: SB3's
    auto-reset, with each env's last observation in ``info["terminal_observation"]``.

    ## Info
    Every env of a finished world: ``terminal_observation``, ``TimeLimit.truncated``,
    ``episode_outcome`` (1 / -1) and ``is_success``; the first env of the world also
    ``world_episode``: the game's ``outcome``, ``return`` (the mean over its pursuers of their
    episode returns), ``length``, ``captures`` and ``arrivals``.

    ## Arguments
    :param n_worlds: B.
    :param scenario: preset name or ScenarioConfig.
    :param n_slots: evader slots per observation (default: the scenario's J).
    :param rewards: the reward's weights (default :class:`~swarm_gym.rewards.PursuitRewards`).
    :param seed: seed of world 0 (world b: ``seed + b``).
    :param overrides: ScenarioConfig fields, e.g. ``max_steps=40``.

    ## Version History
    * v0: the first version.
    """

    def __init__(self, n_worlds: int = 8, scenario: str | ScenarioConfig | None = "V10", n_slots: int | None = None,
                 rewards: PursuitRewards | None = None, seed: int | None = None, **overrides: Any) -> None:
        self.config = resolve(scenario, **overrides)
        if rewards is not None and not isinstance(rewards, PursuitRewards):
            raise ValueError(f"rewards must be a PursuitRewards, got {type(rewards).__name__}")
        self.rewards = rewards or PursuitRewards()
        n_slots = self.config.n_evaders if n_slots is None else n_slots
        core = AllEvadersCore(self.config, check_int("n_worlds", n_worlds), n_slots)
        obs = spaces.Box(-OBS_BOUND, OBS_BOUND, shape=(core.obs_dim,), dtype=np.float32)
        act = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        super().__init__(core, obs, act, seed=seed)
        self.n_worlds, self.n_pursuers = core.engine.n_worlds, self.config.n_pursuers
        VecEnv.__init__(self, self.n_worlds * self.n_pursuers, obs, act)    # one env per pursuer
        self._actions: np.ndarray | None = None
        self._near: tuple[np.ndarray, np.ndarray] | None = None
        self._returns = np.zeros((self.n_worlds, self.n_pursuers))

    @property
    def n_slots(self) -> int:
        return self.core.n_slots

    def seed(self, seed: int | None = None) -> Sequence[None | int]:
        """Seed world b with ``seed + b`` at the next reset; returns the seed of each env's world."""
        self._seed = seed
        return [None if seed is None else seed + k // self.n_pursuers for k in range(self.num_envs)]

    def _seed_worlds(self) -> None:
        if self._seed is not None:
            self.engine.seed([self._seed + b for b in range(self.n_worlds)])
            self._seed = None

    def _nearest(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Each pursuer's nearest evader in play now and its distance to it (what the next step's
        progress is measured from); None without a progress term."""
        if not self.rewards.shaped:
            return None
        near = nearest_evader(self.engine)
        return near, evader_distance(self.engine, near)

    def _progress(self) -> np.ndarray:
        """The progress term of the step just taken, (B, I), toward the evaders nearest before it."""
        if self._near is None:
            return np.zeros((self.n_worlds, self.n_pursuers))
        near, before = self._near
        return self.rewards.progress(before, evader_distance(self.engine, near), scale=POS_SCALE)

    def _observe(self) -> np.ndarray:
        return self.core.observe().reshape(self.num_envs, -1)

    def reset(self) -> VecEnvObs:
        self._seed_worlds()
        self.core.reset()
        self._near = self._nearest()
        self._returns[:] = 0.0
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return self._observe()

    def step_async(self, actions: np.ndarray) -> None:
        a = validate_box_action(actions, (self.num_envs, 2), "actions")
        self._actions = a.reshape(self.n_worlds, self.n_pursuers, 2)

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        _, events, active_before = self.core.step(self._actions)
        self._actions = None
        done = events.terminated | events.truncated
        team = self.rewards.team(events.new_captures, events.new_arrivals, events.terminated, events.outcome)
        reward = (team[:, None] + self._progress()) * active_before
        self._returns += reward
        obs = self._observe()
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        finished = np.flatnonzero(done)
        if finished.size:
            self._finish(finished, obs, infos, events)
            obs = self._observe()
        self._near = self._nearest()
        dones = np.repeat(done, self.n_pursuers)
        return obs, reward.reshape(-1).astype(np.float32), dones, infos

    def _finish(self, finished: np.ndarray, obs: np.ndarray, infos: list[dict[str, Any]], events: Any) -> None:
        """The infos of the finished worlds' envs (SB3's auto-reset), then new games in them."""
        eng, n = self.engine, self.n_pursuers
        returns = self._returns[finished].mean(axis=1).tolist()
        captures, arrivals = eng.e_captured[finished].sum(axis=1).tolist(), eng.e_arrived[finished].sum(axis=1).tolist()
        for w, b in enumerate(finished.tolist()):              # the finished worlds' envs: SB3's info dicts
            outcome = int(events.outcome[b])
            for k in range(b * n, (b + 1) * n):
                infos[k].update(terminal_observation=obs[k], episode_outcome=outcome, is_success=outcome == 1)
                infos[k]["TimeLimit.truncated"] = bool(events.truncated[b])
            infos[b * n]["world_episode"] = {"outcome": outcome, "return": returns[w], "length": int(eng.t[b]),
                                             "captures": captures[w], "arrivals": arrivals[w]}
        self.core.reset(finished)
        self._returns[finished] = 0.0

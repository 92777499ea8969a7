"""Multi-agent replay buffer for MADDPG (paper Sec. IV-B, eqs. 14-15).

SB3's :class:`~stable_baselines3.common.buffers.ReplayBuffer` stores one scalar reward per
transition. MADDPG trains one critic per agent (eq. 14), so each critic needs its own reward
``R^i``: this buffer also stores ``info["agent_rewards"]`` (I,) and two activity masks,

- ``active`` (I,): the agent was in play at the start of the step; frozen agents (rule 3: a
  pursuer that captured leaves play) contribute neither a reward nor a target to the loss;
- ``next_active`` (I,): the agent is still in play after the step (``info["agent_active"]``);
  an agent that has just captured gets its reward but no bootstrap term.

Terminations (``done`` without ``TimeLimit.truncated``) do not bootstrap; time-limit truncations
do, like SB3's ``handle_timeout_termination``.

With ``n_steps > 1`` (ours, not in the paper; n-step returns as in SB3's ``NStepReplayBuffer``)
a sample at step t carries, per agent i, ``sum_{k<m} gamma^k R^i_{t+k}`` and the bootstrap
discount ``gamma^m`` (0 after a termination or once agent i is frozen), with
``m = min(n, steps to the end of the episode, steps written after t)``, and the next observation
of step t + m - 1. A time-limit truncation ends the sum and still bootstraps. Rows written by
:meth:`MultiAgentReplayBuffer.add_rows` for the batched options wrapper, where the worlds that step
differ from call to call, are linked to the same world's next row, and their n-step sums follow
the links instead of the row order (cross-training keeps the pre-training's n-step returns).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.vec_env import VecNormalize

from swarm_gym.validation import check_int


class MultiAgentReplayBufferSamples(NamedTuple):
    """A batch of B transitions of I agents.

    :ivar observations: (B, I, obs_dim)
    :ivar actions: (B, I, act_dim), scaled to [-1, 1]
    :ivar next_observations: (B, I, obs_dim)
    :ivar dones: (B, 1), 1 where the episode terminated (not truncated): no bootstrap
    :ivar rewards: (B, 1), team reward (sum of the agents' rewards)
    :ivar agent_rewards: (B, I), R^i of eq. 14
    :ivar active: (B, I), 1 where agent i was in play at the start of the step
    :ivar next_active: (B, I), 1 where agent i is still in play after the step (n-step: after the
        last step of its sum)
    :ivar discounts: (B, I), bootstrap factor of agent i's target (gamma^m, 0 without bootstrap);
        None for 1-step samples, whose factor is ``gamma * (1 - dones) * next_active``
    """

    observations: th.Tensor
    actions: th.Tensor
    next_observations: th.Tensor
    dones: th.Tensor
    rewards: th.Tensor
    agent_rewards: th.Tensor
    active: th.Tensor
    next_active: th.Tensor
    discounts: th.Tensor | None = None


class MultiAgentReplayBuffer(ReplayBuffer):
    """Replay buffer with per-agent rewards and activity masks.

    Observations have shape (I, obs_dim) and actions (I, act_dim). ``info["agent_rewards"]`` and
    ``info["agent_active"]`` are read from each env's info dict; an env that gives no
    ``agent_rewards`` is treated as fully cooperative (every agent receives the team reward) and
    one without ``agent_active`` keeps every agent in play.

    :param buffer_size: maximum number of transitions per env.
    :param observation_space: Box of shape (I, obs_dim).
    :param action_space: Box of shape (I, act_dim).
    :param device: torch device of the sampled tensors.
    :param n_envs: number of parallel environments.
    :param optimize_memory_usage: not supported (must be False).
    :param handle_timeout_termination: bootstrap through ``TimeLimit.truncated`` (keep True).
    :param n_steps: length n of the n-step returns (1: the paper's one-step targets of eq. 14).
    :param gamma: discount of the n-step sums (must equal the algorithm's gamma; unused for n = 1).
    """

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: th.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
        n_steps: int = 1,
        gamma: float = 0.99,
    ) -> None:
        check_int("n_steps", n_steps)
        if not 0.0 <= gamma <= 1.0:
            raise ValueError(f"gamma must lie in [0, 1], got {gamma!r}")
        if not isinstance(observation_space, spaces.Box) or len(observation_space.shape) != 2:
            raise ValueError(f"observation_space must be a Box of shape (n_agents, obs_dim), got {observation_space}")
        if not isinstance(action_space, spaces.Box) or len(action_space.shape) != 2:
            raise ValueError(f"action_space must be a Box of shape (n_agents, act_dim), got {action_space}")
        if observation_space.shape[0] != action_space.shape[0]:
            raise ValueError(
                f"observation_space and action_space disagree on n_agents: {observation_space.shape} vs "
                f"{action_space.shape}")
        if optimize_memory_usage:
            raise ValueError("optimize_memory_usage is not supported by MultiAgentReplayBuffer")
        super().__init__(buffer_size, observation_space, action_space, device=device, n_envs=n_envs,
                         optimize_memory_usage=False, handle_timeout_termination=handle_timeout_termination)
        self.n_agents = int(observation_space.shape[0])
        self.n_steps = int(n_steps)
        self.gamma = float(gamma)
        shape = (self.buffer_size, self.n_envs, self.n_agents)
        self.agent_rewards = np.zeros(shape, dtype=np.float32)
        self.active = np.zeros(shape, dtype=np.float32)
        self.next_active = np.zeros(shape, dtype=np.float32)
        # agents in play at the start of the next transition, per env (tracked across add calls)
        self._current_active = np.ones((self.n_envs, self.n_agents), dtype=bool)
        # add_rows: each row's link to its world's next row, valid while that row's write stamp matches
        self.linked = False
        self.next_row = np.full(self.buffer_size, -1, dtype=np.int64)
        self.next_stamp = np.zeros(self.buffer_size, dtype=np.int64)
        self.row_stamp = np.zeros(self.buffer_size, dtype=np.int64)
        self._writes = 0
        self._world_row = np.full(0, -1, dtype=np.int64)
        self._world_stamp = np.zeros(0, dtype=np.int64)

    def reset_active(self, envs: np.ndarray | None = None) -> None:
        """Mark every agent in play (call when the envs were reset outside of an auto-reset)."""
        if envs is None:
            self._current_active[:] = True
        else:
            self._current_active[envs] = True

    def _per_agent(self, infos: list[dict[str, Any]], reward: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n_i = self.n_agents
        rewards = np.empty((self.n_envs, n_i), dtype=np.float32)
        active = np.ones((self.n_envs, n_i), dtype=bool)
        for e, info in enumerate(infos):  # loop over envs (n_envs entries), not over agents
            if "agent_rewards" in info:
                r = np.asarray(info["agent_rewards"], dtype=np.float32)
                if r.shape != (n_i,):
                    raise ValueError(f"info['agent_rewards'] must have shape ({n_i},), got {r.shape}")
            else:
                r = np.full(n_i, float(reward[e]), dtype=np.float32)
            if not np.all(np.isfinite(r)):
                raise ValueError("info['agent_rewards'] contains NaN or inf")
            rewards[e] = r
            if "agent_active" in info:
                a = np.asarray(info["agent_active"], dtype=bool)
                if a.shape != (n_i,):
                    raise ValueError(f"info['agent_active'] must have shape ({n_i},), got {a.shape}")
                active[e] = a
        return rewards, active

    def add(
        self,
        obs: np.ndarray,
        next_obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        """Store one vectorized transition; see the class docstring for the per-agent fields."""
        pos = self.pos
        agent_rewards, next_active = self._per_agent(infos, np.asarray(reward))
        active = self._current_active
        # frozen agents contribute no reward (eq. 13 is paid only to agents in play)
        self.agent_rewards[pos] = agent_rewards * active
        self.active[pos] = active
        self.next_active[pos] = next_active & active
        done_b = np.asarray(done, dtype=bool).reshape(self.n_envs)
        self._current_active = np.where(done_b[:, None], True, next_active & active)
        super().add(obs, next_obs, action, reward, done, infos)

    def add_rows(self, obs: np.ndarray, next_obs: np.ndarray, action: np.ndarray, agent_rewards: np.ndarray,
                 active: np.ndarray, next_active: np.ndarray, terminated: np.ndarray, truncated: np.ndarray,
                 worlds: np.ndarray | None = None) -> None:
        """Store W transitions of W different worlds as W consecutive rows of a one-env buffer.

        For the batched options wrapper, where a different subset of worlds steps each time: the
        activity masks are given (``active`` before the step, ``next_active`` after it) instead of
        being tracked across calls. Row for row the same as :meth:`add` with one env,
        ``reward = agent_rewards.sum()``, ``done = terminated | truncated`` and
        ``TimeLimit.truncated = truncated & ~terminated``. With ``worlds`` each row is linked to its
        world's previous row, and n-step samples follow those links (module docstring); without
        it only one-step samples are possible.

        :param obs, next_obs: (W, I, obs_dim). :param action: (W, I, act_dim).
        :param agent_rewards, active, next_active: (W, I). :param terminated, truncated: (W,).
        :param worlds: (W,) int, the world of each row (distinct).
        """
        if self.n_envs != 1 or (self.n_steps != 1 and worlds is None):
            raise ValueError(f"add_rows needs a one-env buffer, and the rows' worlds for n-step returns; got "
                             f"n_envs={self.n_envs}, n_steps={self.n_steps}, worlds={worlds}")
        w = len(obs)
        if w > self.buffer_size:
            raise ValueError(f"add_rows: {w} rows do not fit a buffer of {self.buffer_size}")
        r = np.asarray(agent_rewards, dtype=np.float64).reshape(w, self.n_agents)
        if not np.all(np.isfinite(r)):
            raise ValueError("add_rows: agent_rewards contains NaN or inf")
        rows = (self.pos + np.arange(w)) % self.buffer_size
        act = np.asarray(active, dtype=bool).reshape(w, self.n_agents)
        term, trunc = np.asarray(terminated, dtype=bool).reshape(w), np.asarray(truncated, dtype=bool).reshape(w)
        self.observations[rows, 0] = np.asarray(obs).reshape(w, *self.obs_shape)
        self.next_observations[rows, 0] = np.asarray(next_obs).reshape(w, *self.obs_shape)
        self.actions[rows, 0] = np.asarray(action).reshape(w, self.action_dim)
        self.rewards[rows, 0] = r.sum(axis=1)
        self.dones[rows, 0] = term | trunc
        self.timeouts[rows, 0] = trunc & ~term
        self.agent_rewards[rows, 0] = r.astype(np.float32) * act
        self.active[rows, 0] = act
        self.next_active[rows, 0] = np.asarray(next_active, dtype=bool).reshape(w, self.n_agents) & act
        if worlds is not None:
            self._link(rows, np.asarray(worlds, dtype=np.int64).reshape(w), term | trunc)
        self.full = self.full or self.pos + w >= self.buffer_size
        self.pos = int((self.pos + w) % self.buffer_size)

    def _link(self, rows: np.ndarray, worlds: np.ndarray, done: np.ndarray) -> None:
        """Link each world's previous row to its new one (unless the previous one ended an episode)."""
        stamps = self._writes + 1 + np.arange(len(rows))
        self._writes += len(rows)
        self.row_stamp[rows] = stamps
        self.next_row[rows] = -1
        if worlds.size and worlds.max() >= self._world_row.size:
            grow = worlds.max() + 1 - self._world_row.size
            self._world_row = np.concatenate([self._world_row, np.full(grow, -1, dtype=np.int64)])
            self._world_stamp = np.concatenate([self._world_stamp, np.zeros(grow, dtype=np.int64)])
        prev = self._world_row[worlds]
        ok = (prev >= 0) & (self.row_stamp[np.maximum(prev, 0)] == self._world_stamp[worlds])
        self.next_row[prev[ok]] = rows[ok]
        self.next_stamp[prev[ok]] = stamps[ok]
        self._world_row[worlds] = np.where(done, -1, rows)
        self._world_stamp[worlds] = stamps
        self.linked = True

    def to_torch(self, array: np.ndarray, copy: bool = False) -> th.Tensor:
        """A tensor on the buffer's device; on the CPU without a copy by default: every sampled array
        is a fresh result of fancy indexing or arithmetic, so it shares no memory with the storage."""
        return super().to_torch(array, copy=copy)

    def _get_samples(self, batch_inds: np.ndarray, env: VecNormalize | None = None) -> MultiAgentReplayBufferSamples:
        # SB3 draws from the global generator seeded by set_random_seed
        env_indices = np.random.randint(0, high=self.n_envs, size=(len(batch_inds),))  # noqa: NPY002
        if self.n_steps > 1 and self.linked:
            return self._get_linked_n_step_samples(batch_inds, env)
        if self.n_steps > 1:
            return self._get_n_step_samples(batch_inds, env_indices, env)
        obs = self._normalize_obs(self.observations[batch_inds, env_indices], env)
        next_obs = self._normalize_obs(self.next_observations[batch_inds, env_indices], env)
        actions = self.actions[batch_inds, env_indices].reshape(len(batch_inds), *self.action_space.shape)
        dones = (self.dones[batch_inds, env_indices] * (1 - self.timeouts[batch_inds, env_indices])).reshape(-1, 1)
        data = (
            obs, actions, next_obs, dones,
            self._normalize_reward(self.rewards[batch_inds, env_indices].reshape(-1, 1), env),
            self._normalize_reward(self.agent_rewards[batch_inds, env_indices], env),
            self.active[batch_inds, env_indices],
            self.next_active[batch_inds, env_indices],
        )
        return MultiAgentReplayBufferSamples(*tuple(map(self.to_torch, data)))

    def _get_n_step_samples(self, batch_inds: np.ndarray, env_indices: np.ndarray,
                            env: VecNormalize | None) -> MultiAgentReplayBufferSamples:
        """n-step samples (see the module docstring), vectorized over (B, n)."""
        n = self.n_steps
        steps = np.arange(n)
        idx = (batch_inds[:, None] + steps) % self.buffer_size                     # (B, n)
        e = env_indices[:, None]
        # transitions written at or after t, in time order, before the write position
        written = ((self.pos - batch_inds - 1) % self.buffer_size) + 1             # (B,)
        done = self.dones[idx, e] > 0                                              # (B, n)
        # step k belongs to the sum while no earlier step of it ended the episode
        done_before = (np.cumsum(done, axis=1) - done) > 0
        included = (steps < written[:, None]) & ~done_before                       # (B, n), column 0 always
        return self._n_step_batch(batch_inds, env_indices, idx, included, env)

    def _get_linked_n_step_samples(self, batch_inds: np.ndarray, env: VecNormalize | None
                                   ) -> MultiAgentReplayBufferSamples:
        """n-step samples of linked rows (:meth:`add_rows` with ``worlds``): step k of a sum is the
        row its step k - 1 links to, while the link is current and no earlier step ended the episode."""
        b, n = len(batch_inds), self.n_steps
        idx = np.empty((b, n), dtype=np.int64)
        included = np.zeros((b, n), dtype=bool)
        idx[:, 0], included[:, 0] = batch_inds, True
        for k in range(1, n):                                                      # over the n steps
            p = idx[:, k - 1]
            nxt = self.next_row[p]
            good = (included[:, k - 1] & (nxt >= 0) & (self.row_stamp[np.maximum(nxt, 0)] == self.next_stamp[p])
                    & (self.dones[p, 0] == 0))
            idx[:, k], included[:, k] = np.where(good, nxt, p), good
        return self._n_step_batch(batch_inds, np.zeros(b, dtype=np.int64), idx, included, env)

    def _n_step_batch(self, batch_inds: np.ndarray, env_indices: np.ndarray, idx: np.ndarray, included: np.ndarray,
                      env: VecNormalize | None) -> MultiAgentReplayBufferSamples:
        """The n-step sums of the rows ``idx`` (B, n) where ``included`` (column 0 always)."""
        b, n = idx.shape
        steps = np.arange(n)
        e = env_indices[:, None]
        length = included.sum(axis=1)                                              # m >= 1
        last = idx[np.arange(b), length - 1]
        weights = (self.gamma ** steps) * included                                 # (B, n)
        agent_r = self._normalize_reward(self.agent_rewards[idx, e], env)          # (B, n, I)
        team_r = self._normalize_reward(self.rewards[idx, e], env)                 # (B, n)
        alive = np.where(included[..., None], self.next_active[idx, e], 1.0).min(axis=1)  # (B, I)
        terminated = self.dones[last, env_indices] * (1 - self.timeouts[last, env_indices])  # (B,)
        discounts = (self.gamma ** length * (1.0 - terminated))[:, None] * alive
        data = (
            self._normalize_obs(self.observations[batch_inds, env_indices], env),
            self.actions[batch_inds, env_indices].reshape(b, *self.action_space.shape),
            self._normalize_obs(self.next_observations[last, env_indices], env),
            terminated.reshape(-1, 1),
            (team_r * weights).sum(axis=1, keepdims=True).astype(np.float32),
            (agent_r * weights[..., None]).sum(axis=1).astype(np.float32),
            self.active[batch_inds, env_indices],
            alive.astype(np.float32),
            discounts.astype(np.float32),
        )
        return MultiAgentReplayBufferSamples(*tuple(map(self.to_torch, data)))

"""Replay buffer with option-length-aware discounts for the options wrapper (SMDP targets).

In ``SwarmHRL-v0`` the decisions inside an allocation round take no time, and a round's last
decision runs an option of k lower steps (``info["option_steps"]``). With ``discounts`` the DQN
target becomes ``r + discount * (1 - done) * V(s')`` (SB3's n-step convention), and this buffer
stores ``discount = gamma ** (k / h_ref)`` per transition: 1 inside a round, ``gamma`` for an
option of ``h_ref`` steps, more discount for longer options (a semi-MDP). The alternative,
SB3's plain buffer, discounts every decision by gamma.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.buffers import DictReplayBuffer
from stable_baselines3.common.type_aliases import DictReplayBufferSamples
from stable_baselines3.common.vec_env import VecNormalize

from swarm_gym.constants import H_BASE


class OptionDictReplayBuffer(DictReplayBuffer):
    """DictReplayBuffer that also returns per-transition ``discounts`` = gamma^(k / h_ref).

    :param gamma: discount of one option of ``h_ref`` lower steps.
    :param h_ref: option length that is discounted by exactly gamma (default eq. 21's H_base,
        :data:`~swarm_gym.constants.H_BASE`, as an ITM run sets it).
    Other parameters as :class:`~stable_baselines3.common.buffers.DictReplayBuffer`.
    """

    def __init__(self, buffer_size: int, observation_space: spaces.Dict, action_space: spaces.Space,
                 device: Any = "auto", n_envs: int = 1, optimize_memory_usage: bool = False,
                 handle_timeout_termination: bool = True, gamma: float = 0.95, h_ref: float = H_BASE) -> None:
        super().__init__(buffer_size, observation_space, action_space, device=device, n_envs=n_envs,
                         optimize_memory_usage=optimize_memory_usage,
                         handle_timeout_termination=handle_timeout_termination)
        if not 0.0 < gamma <= 1.0:
            raise ValueError(f"gamma must lie in (0, 1], got {gamma}")
        if h_ref <= 0:
            raise ValueError(f"h_ref must be > 0, got {h_ref}")
        self.gamma = float(gamma)
        self.h_ref = float(h_ref)
        self.discounts = np.ones((self.buffer_size, self.n_envs), dtype=np.float32)
        self._log_discount_sum = 0.0     # over the stored rows: the running sum behind decision_discount()

    def add(self, obs: dict[str, np.ndarray], next_obs: dict[str, np.ndarray], action: np.ndarray,
            reward: np.ndarray, done: np.ndarray, infos: list[dict[str, Any]]) -> None:
        k = np.array([float(info.get("option_steps", 0)) for info in infos], dtype=np.float64)
        new = (self.gamma ** (k / self.h_ref)).astype(np.float32)
        if self.full:                    # the row being overwritten leaves the sum
            self._log_discount_sum -= float(np.log(self.discounts[self.pos].astype(np.float64)).sum())
        self._log_discount_sum += float(np.log(new.astype(np.float64)).sum())
        self.discounts[self.pos] = new
        super().add(obs, next_obs, action, reward, done, infos)

    def decision_discount(self) -> float:
        """The geometric mean of the stored discounts: the one per-decision discount whose product
        over the stored decisions equals theirs (``gamma`` while the buffer is empty)."""
        n = (self.buffer_size if self.full else self.pos) * self.n_envs
        return self.gamma if n == 0 else float(np.exp(self._log_discount_sum / n))

    def _get_samples(self, batch_inds: np.ndarray, env: VecNormalize | None = None) -> DictReplayBufferSamples:
        # SB3 draws the env index of each sample inside _get_samples; replay that same draw to read
        # the matching discounts (the global generator ends in the same state as without us)
        state = np.random.get_state()  # noqa: NPY002 (SB3 samples with the global generator)
        env_indices = np.random.randint(0, high=self.n_envs, size=(len(batch_inds),))  # noqa: NPY002
        np.random.set_state(state)  # noqa: NPY002
        samples = super()._get_samples(batch_inds, env)
        return samples._replace(discounts=self.to_torch(self.discounts[batch_inds, env_indices].reshape(-1, 1)))

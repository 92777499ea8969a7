"""Base of the natively batched SB3 VecEnvs: B worlds in one :class:`~swarm_gym.envs.lower.LowerCore`.

The "envs" of such a VecEnv are worlds of one object, so attributes and methods of every env live
on the VecEnv itself; world b is seeded with ``seed + b`` at the first reset, as ``DummyVecEnv``
seeds its b-th env.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from swarm_gym.envs.lower import LowerCore


class BatchedVecEnv(VecEnv):
    """A VecEnv over the B worlds of ``core``.

    :param core: the worlds (``core.engine.n_worlds`` is the number of envs).
    :param seed: world b is seeded with ``seed + b`` at the first reset (None: unseeded).
    """

    def __init__(self, core: LowerCore, observation_space: gym.Space, action_space: gym.Space,
                 seed: int | None = None, render_modes: Sequence[str] = ()) -> None:
        self.core = core
        self.render_mode = None
        self.metadata = {"render_modes": list(render_modes)}
        super().__init__(core.engine.n_worlds, observation_space, action_space)
        self._seed = seed

    @property
    def engine(self):  # noqa: ANN201 - the batched engine
        return self.core.engine

    def seed(self, seed: int | None = None) -> Sequence[None | int]:
        self._seed = seed
        return [None if seed is None else seed + b for b in range(self.num_envs)]

    def _seed_worlds(self) -> None:
        """Apply a pending ``seed`` to the worlds' generators (at a reset)."""
        if self._seed is not None:
            self.engine.seed([self._seed + b for b in range(self.num_envs)])
            self._seed = None

    def close(self) -> None:
        return None

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [getattr(self, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        method = getattr(self, method_name)
        return [method(*method_args, **method_kwargs) for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

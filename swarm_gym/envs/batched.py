"""Base of the natively batched SB3 VecEnvs: B worlds in one :class:`~swarm_gym.envs.lower.LowerCore`.

The "envs" of such a VecEnv are worlds of one object, so attributes and methods of every env live
on the VecEnv itself; world b is seeded with ``seed + b`` at the first reset, as ``DummyVecEnv``
seeds its b-th env. With an instance pool (the paper's "episodes in 100 randomly generated
instances"), every reset of a world instead draws one seed of the pool, as
:class:`~agents.upper.pretrain.InstancePool` does for one env.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from swarm_gym.envs.lower import LowerCore


class BatchedVecEnv(VecEnv):
    """A VecEnv over the B worlds of ``core``.

    :param core: the worlds (``core.engine.n_worlds`` is the number of envs).
    :param seed: world b is seeded with ``seed + b`` at the first reset (None: unseeded); with
        ``instance_seeds``, the seed of the draw from the pool.
    :param instance_seeds: a pool of instance seeds: each reset of world b draws one of them at
        random (one generator, worlds in index order) and world b plays the instance
        ``default_rng(drawn seed)`` generates. With B = 1 this is ``InstancePool`` around the
        single-world env, seeded alike.
    """

    def __init__(self, core: LowerCore, observation_space: gym.Space, action_space: gym.Space,
                 seed: int | None = None, render_modes: Sequence[str] = (),
                 instance_seeds: Sequence[int] | None = None) -> None:
        self.core = core
        self.render_mode = None
        self.metadata = {"render_modes": list(render_modes)}
        super().__init__(core.engine.n_worlds, observation_space, action_space)
        self._seed = seed
        if instance_seeds is not None and len(instance_seeds) == 0:
            raise ValueError("instance_seeds must not be empty")
        self.instance_seeds = None if instance_seeds is None else [int(s) for s in instance_seeds]
        self._pool_rng = np.random.default_rng(seed)

    @property
    def engine(self):  # noqa: ANN201 - the batched engine
        return self.core.engine

    def seed(self, seed: int | None = None) -> Sequence[None | int]:
        self._seed = seed
        return [None if seed is None else seed + b for b in range(self.num_envs)]

    def _seed_worlds(self) -> None:
        """Apply a pending ``seed`` to the worlds' generators, or to the pool's draw (at a reset)."""
        if self._seed is not None:
            if self.instance_seeds is None:
                self.engine.seed([self._seed + b for b in range(self.num_envs)])
            else:
                self._pool_rng = np.random.default_rng(self._seed)
            self._seed = None

    def _draw_instances(self, worlds: np.ndarray) -> None:
        """Before ``worlds`` are reset: give each the generator of an instance drawn from the pool."""
        if self.instance_seeds is None:
            return
        for b in worlds.tolist():           # one draw per world reset, worlds in index order
            self.engine.rngs[b] = np.random.default_rng(self.instance_seeds[int(self._pool_rng.integers(
                len(self.instance_seeds)))])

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

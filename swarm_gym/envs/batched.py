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

#: the bit generators a saved generator state may name
BIT_GENERATORS = ("PCG64", "PCG64DXSM", "MT19937", "Philox", "SFC64")


def generator_from_state(state: dict[str, Any]) -> np.random.Generator:
    """A numpy Generator in the state ``generator.bit_generator.state`` gave (a JSON-able dict)."""
    name = state.get("bit_generator") if isinstance(state, dict) else None
    if name not in BIT_GENERATORS:
        raise ValueError(f"generator state: bit_generator must be one of {BIT_GENERATORS}, got {name!r}")
    bit = getattr(np.random, name)()
    bit.state = state
    return np.random.Generator(bit)


def check_like(name: str, value: np.ndarray, current: np.ndarray) -> None:
    """ValueError naming ``name`` unless ``value`` has ``current``'s shape and dtype."""
    value = np.asarray(value)
    if value.shape != current.shape or value.dtype != current.dtype:
        raise ValueError(f"{name}: expected {current.dtype} {current.shape}, got {value.dtype} {value.shape}")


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

    # --- the worlds' state between two steps, for an exact resume (agents.itm.resume) ---------
    def get_state(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """(arrays, JSON-able rest): everything the worlds' next steps depend on, between two steps:
        the engine's arrays, the lower core's allocation schedule and every generator's state."""
        eng, core = self.engine, self.core
        arrays = {f"engine.{k}": v for k, v in eng.state_dict().items()}
        arrays["engine.o_schedule"] = eng.o_schedule.copy()
        arrays["core.allocation"], arrays["core.since_alloc"] = core.allocation.copy(), core.since_alloc.copy()
        if core._nearest is not None:
            arrays["core.nearest_nn"], arrays["core.nearest_no"] = (a.copy() for a in core._nearest)
        rest = {"world_rngs": [g.bit_generator.state for g in eng.rngs], "pool_rng": self._pool_rng.bit_generator.state,
                "interaction_step": int(core.interaction_step)}
        return arrays, rest

    def set_state(self, arrays: dict[str, np.ndarray], rest: dict[str, Any]) -> None:
        """Put the worlds back in the state :meth:`get_state` returned (no reset follows: a pending
        ``seed`` is dropped). ValueError naming the entry for an array of another shape or dtype."""
        eng, core = self.engine, self.core
        for key, value in arrays.items():
            owner, _, name = key.partition(".")
            if owner not in ("engine", "core") or name.startswith("nearest_"):
                continue            # a subclass's entry
            current = getattr(eng if owner == "engine" else core, name)
            check_like(key, value, current)
            setattr(eng if owner == "engine" else core, name, np.array(value, dtype=current.dtype))
        nearest = [arrays.get(f"core.nearest_{k}") for k in ("nn", "no")]
        core._nearest = None if nearest[0] is None else (np.array(nearest[0]), np.array(nearest[1]))
        if len(rest["world_rngs"]) != eng.n_worlds:
            raise ValueError(f"world_rngs: {len(rest['world_rngs'])} generator states for {eng.n_worlds} worlds")
        eng.rngs = [generator_from_state(st) for st in rest["world_rngs"]]
        self._pool_rng = generator_from_state(rest["pool_rng"])
        core.set_interaction_step(int(rest["interaction_step"]))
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

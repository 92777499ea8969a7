"""The three environments: SwarmAlloc-v0 (upper), SwarmPath-v0 (lower), SwarmHRL-v0 (options), the
natively batched VecEnvs of the lower layer and of the options wrapper, and SwarmPursuit (the lower
layer's worlds without an allocation, for the end-to-end baseline).

The modules built on SB3's ``VecEnv`` (``path``, ``hrl_vec``, ``pursuit``) are imported on first use
of their names, so that the numpy-only parts (the allocation round, the lower core and its rewards)
import without SB3, as :class:`agents.deploy.commander.SwarmCommander` on a robot does.
"""

from __future__ import annotations

import importlib
from typing import Any

from swarm_gym.envs.alloc import SwarmAllocEnv
from swarm_gym.envs.hrl import SwarmHRLEnv

_LAZY = {"SwarmHRLVecEnv": "swarm_gym.envs.hrl_vec", "SwarmPathEnv": "swarm_gym.envs.path",
         "SwarmPathVecEnv": "swarm_gym.envs.path", "SwarmPursuitVecEnv": "swarm_gym.envs.pursuit"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'swarm_gym.envs' has no attribute {name!r}")


__all__ = ["SwarmAllocEnv", "SwarmHRLEnv", "SwarmHRLVecEnv", "SwarmPathEnv", "SwarmPathVecEnv", "SwarmPursuitVecEnv"]

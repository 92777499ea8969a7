"""The three environments: SwarmAlloc-v0 (upper), SwarmPath-v0 (lower), SwarmHRL-v0 (options), and
the natively batched VecEnvs of the lower layer and of the options wrapper."""

from swarm_gym.envs.alloc import SwarmAllocEnv
from swarm_gym.envs.hrl import SwarmHRLEnv
from swarm_gym.envs.hrl_vec import SwarmHRLVecEnv
from swarm_gym.envs.path import SwarmPathEnv, SwarmPathVecEnv

__all__ = ["SwarmAllocEnv", "SwarmHRLEnv", "SwarmHRLVecEnv", "SwarmPathEnv", "SwarmPathVecEnv"]

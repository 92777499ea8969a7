"""The three environments: SwarmAlloc-v0 (upper), SwarmPath-v0 (lower), SwarmHRL-v0 (options), the
natively batched VecEnvs of the lower layer and of the options wrapper, and SwarmPursuit (the lower
layer's worlds without an allocation, for the end-to-end baseline)."""

from swarm_gym.envs.alloc import SwarmAllocEnv
from swarm_gym.envs.hrl import SwarmHRLEnv
from swarm_gym.envs.hrl_vec import SwarmHRLVecEnv
from swarm_gym.envs.path import SwarmPathEnv, SwarmPathVecEnv
from swarm_gym.envs.pursuit import SwarmPursuitVecEnv

__all__ = ["SwarmAllocEnv", "SwarmHRLEnv", "SwarmHRLVecEnv", "SwarmPathEnv", "SwarmPathVecEnv", "SwarmPursuitVecEnv"]

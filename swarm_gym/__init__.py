"""swarm_gym: the UQ-HRL swarm-confrontation world and its Gymnasium environments.

``import swarm_gym`` registers ``SwarmAlloc-v0`` (upper layer), ``SwarmPath-v0`` (lower layer)
and ``SwarmHRL-v0`` (the options wrapper); ``gym.make("swarm_gym:SwarmAlloc-v0")`` imports it.
"""

from gymnasium.envs.registration import register, registry

from swarm_gym.scenario import ScenarioConfig, list_presets, preset

__version__ = "0.1.0"

_ENVS = {
    "SwarmAlloc-v0": "swarm_gym.envs.alloc:SwarmAllocEnv",
    "SwarmPath-v0": "swarm_gym.envs.path:SwarmPathEnv",
    "SwarmHRL-v0": "swarm_gym.envs.hrl:SwarmHRLEnv",
}
for _env_id, _entry in _ENVS.items():
    if _env_id not in registry:
        register(id=_env_id, entry_point=_entry)

__all__ = ["ScenarioConfig", "list_presets", "preset", "__version__"]

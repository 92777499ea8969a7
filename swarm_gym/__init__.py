"""swarm_gym: the UQ-HRL swarm-confrontation world and its Gymnasium environments.

``import swarm_gym`` registers ``SwarmAlloc-v0``, ``SwarmPath-v0`` and ``SwarmHRL-v0``.
"""

"""IMVEDQN: the upper layer of UQ-HRL (size-free double DQN with IMVE)."""

from agents.upper.imve_dqn import IMVEDQN, UpperTransitionModel, masked_random_actions, upper_model_inputs
from agents.upper.policies import MultiInputPolicy, SwarmQNetwork, SwarmQPolicy

__all__ = ["IMVEDQN", "MultiInputPolicy", "SwarmQNetwork", "SwarmQPolicy", "UpperTransitionModel",
           "masked_random_actions", "upper_model_inputs"]

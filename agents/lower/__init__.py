"""MADDPG for the lower layer of UQ-HRL (paper Sec. IV-B, eqs. 14-15), in Stable-Baselines3's shape."""

from agents.lower.buffers import MultiAgentReplayBuffer, MultiAgentReplayBufferSamples
from agents.lower.maddpg import MADDPG
from agents.lower.policies import CentralCritic, MADDPGPolicy, MlpPolicy, MultiAgentActor, StackedLinear

__all__ = ["MADDPG", "CentralCritic", "MADDPGPolicy", "MlpPolicy", "MultiAgentActor", "MultiAgentReplayBuffer",
           "MultiAgentReplayBufferSamples", "StackedLinear"]

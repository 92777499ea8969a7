"""The whole hierarchy: the two-layer policy and the integration training method (Algorithm 1)."""

from agents.hrl.episode import EpisodeStats, SwarmPolicy, run_episode
from agents.hrl.policy import HierarchicalPolicy, ensemble_h_fn

__all__ = ["EpisodeStats", "HierarchicalPolicy", "SwarmPolicy", "ensemble_h_fn", "run_episode"]

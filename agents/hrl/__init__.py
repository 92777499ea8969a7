"""The whole hierarchy: the two-layer policy and the integration training method (Algorithm 1)."""

from agents.hrl.policy import EpisodeStats, HierarchicalPolicy, SwarmPolicy, ensemble_h_fn, run_episode

__all__ = ["EpisodeStats", "HierarchicalPolicy", "SwarmPolicy", "ensemble_h_fn", "run_episode"]

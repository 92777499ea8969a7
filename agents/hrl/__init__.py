"""The whole hierarchy at run time: the two-layer policy and batched episodes of any swarm policy
(training is in :mod:`agents.itm`, trained models' files in :mod:`agents.deploy`)."""

from agents.hrl.episode import EpisodeStats, SwarmPolicy, run_episode
from agents.hrl.policy import HierarchicalPolicy, ensemble_h_fn

__all__ = ["EpisodeStats", "HierarchicalPolicy", "SwarmPolicy", "ensemble_h_fn", "run_episode"]

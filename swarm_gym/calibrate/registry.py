"""The scripted policies of the calibration: the built-in ones and those of installed packages."""

from __future__ import annotations

import functools
import importlib.metadata
from collections.abc import Callable, Sequence

import numpy as np

from swarm_gym.engine import SwarmEngine
from swarm_gym.policies import GreedyLead, GreedyPursuit, nearest_chase, stand_still

POLICIES: dict[str, Callable[[], Callable[[SwarmEngine], np.ndarray]]] = {
    "stand-still": lambda: stand_still,
    "nearest-chase": lambda: nearest_chase,
    "greedy-pursuit": lambda: GreedyPursuit(),
    "greedy-lead": lambda: GreedyLead(),
}
#: group of the package entry points that add scripted policies to the calibration (each names a
#: dict name -> factory of engine policies; ``agents.baselines`` registers the paper's baselines)
ENTRY_POINT_GROUP = "swarm_gym.scripted_policies"
#: group of the entry points whose policies the table shows beside the others but the bands do not
#: count (``agents.baselines`` registers ``threshold-intercept``, a reference above the paper's)
REFERENCE_GROUP = "swarm_gym.reference_policies"


@functools.cache
def scripted_policies() -> dict[str, Callable[[], Callable[[SwarmEngine], np.ndarray]]]:
    """Every scripted policy of the calibration: :data:`POLICIES` and those that installed packages
    register under the entry-point group :data:`ENTRY_POINT_GROUP` (loaded once; a plugin that
    fails to import raises, so that no policy is dropped without a word)."""
    out = dict(POLICIES)
    for group in (ENTRY_POINT_GROUP, REFERENCE_GROUP):
        for ep in sorted(importlib.metadata.entry_points(group=group), key=lambda e: e.name):
            for name, factory in ep.load().items():
                if name in out:
                    raise ValueError(f"scripted policy {name!r} of entry point {ep.value!r} is already registered")
                out[name] = factory
    return out


@functools.cache
def reference_policies() -> frozenset[str]:
    """The policies of :data:`REFERENCE_GROUP`: in the table, never the band's "strongest"."""
    return frozenset(name for ep in importlib.metadata.entry_points(group=REFERENCE_GROUP) for name in ep.load())


def check_policies(policies: Sequence[str] | None) -> tuple[str, ...]:
    """The policy names, all of :func:`scripted_policies` when None; unknown names raise."""
    known = scripted_policies()
    if policies is None:
        return tuple(known)
    unknown = [p for p in policies if p not in known]
    if unknown:
        raise ValueError(f"unknown policy name(s) {unknown}; known: {list(known)}")
    return tuple(policies)

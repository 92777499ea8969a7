"""The registered environments document their contract in Gymnasium's sections, as CartPole does."""

from __future__ import annotations

import gymnasium as gym
import pytest

import swarm_gym  # noqa: F401  (registers the envs)
from swarm_gym.envs import SwarmAllocEnv, SwarmHRLEnv, SwarmPathEnv
from swarm_gym.observe import ALLOC_FEATURE_DIM, LOWER_OBS_DIM
from swarm_gym.observe_ext import EXTENDED_FEATURE_DIM

SECTIONS = ("## Description", "## Action Space", "## Observation Space", "## Rewards", "## Starting State",
            "## Episode End", "## Arguments", "## Version History")


@pytest.mark.parametrize("env_id, cls", [("SwarmAlloc-v0", SwarmAllocEnv), ("SwarmPath-v0", SwarmPathEnv),
                                         ("SwarmHRL-v0", SwarmHRLEnv)])
def test_each_registered_env_documents_its_contract_in_gymnasiums_sections(env_id: str, cls: type) -> None:
    env = gym.make(env_id)
    assert type(env.unwrapped) is cls
    doc = cls.__doc__ or ""
    missing = [s for s in SECTIONS if s not in doc]
    assert not missing, f"{cls.__name__}'s docstring lacks {missing}"
    assert [doc.index(s) for s in SECTIONS] == sorted(doc.index(s) for s in SECTIONS)     # in Gymnasium's order
    assert f'gym.make("{env_id}")' in doc
    env.close()


def test_the_documented_shapes_are_the_spaces() -> None:
    for features, width in (("paper", ALLOC_FEATURE_DIM), ("extended", EXTENDED_FEATURE_DIM)):
        env = SwarmAllocEnv("V10", features=features)
        assert env.observation_space["candidates"].shape == (env.config.n_evaders, width)
        assert f"F = {width}" in SwarmAllocEnv.__doc__
    path = SwarmPathEnv("V10")
    assert path.observation_space.shape == (path.config.n_pursuers, LOWER_OBS_DIM)
    assert f"(I, {LOWER_OBS_DIM}), float32" in SwarmPathEnv.__doc__
    assert f"(I, {LOWER_OBS_DIM + 2})" in SwarmPathEnv.__doc__

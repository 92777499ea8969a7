"""The extended candidate rows through the options wrappers and the ITM configuration: the previous
tasks are the last round's allocation, they survive an exact resume, and a run that imitates the
rule must read the extended rows."""

from __future__ import annotations

import numpy as np
import pytest

from agents.itm.config import make_config
from agents.itm.imitation import rule_actions
from swarm_gym.envs.hrl import SwarmHRLEnv
from swarm_gym.envs.hrl_vec import SwarmHRLVecEnv
from swarm_gym.observe_ext import EXTENDED_FEATURE_DIM, EXTENDED_FEATURES

PREV = EXTENDED_FEATURES.index("prev_ij")
CLOCK = EXTENDED_FEATURES.index("clock")


def play_rounds(env: SwarmHRLVecEnv, rounds: int) -> dict[str, np.ndarray]:
    obs = env.reset()
    for _ in range(rounds * env.config.n_pursuers):
        obs, _, _, _ = env.step(rule_actions(obs["candidates"], obs["action_mask"]))
    return obs


def test_vec_wrapper_shows_the_last_rounds_tasks() -> None:
    env = SwarmHRLVecEnv(3, "V10", interaction_step=5, features="extended", seed=7)
    assert env.observation_space["candidates"].shape == (env.config.n_evaders, EXTENDED_FEATURE_DIM)
    obs = env.reset()
    assert np.all(obs["candidates"][..., PREV] == 0.0) and np.all(obs["candidates"][..., CLOCK] == 0.0)
    obs = play_rounds(env, 1)
    # the second round's first decision (pursuer 0): its previous task is flagged, and time has run
    first = env.core.allocation[:, 0]
    flagged = np.argmax(obs["candidates"][..., PREV], axis=1)
    live = (env.rounds.pursuer == 0) & (first >= 0) & env.engine.e_active[np.arange(3), np.maximum(first, 0)]
    assert live.any()
    assert np.array_equal(flagged[live], first[live])
    assert np.all(obs["candidates"][live][..., CLOCK][obs["action_mask"][live] > 0] > 0.0)


def test_vec_wrapper_resumes_its_previous_tasks_exactly() -> None:
    a = SwarmHRLVecEnv(2, "V10", interaction_step=5, features="extended", seed=3)
    play_rounds(a, 2)
    arrays, rest = a.get_state()
    b = SwarmHRLVecEnv(2, "V10", interaction_step=5, features="extended", seed=99)
    b.reset()
    b.set_state(arrays, rest)
    assert np.array_equal(a._observe()["candidates"], b._observe()["candidates"])


def test_single_world_wrapper_takes_the_extended_rows() -> None:
    env = SwarmHRLEnv("V10", interaction_step=4, features="extended")
    obs, _ = env.reset(seed=5)
    assert obs["candidates"].shape[-1] == EXTENDED_FEATURE_DIM
    for _ in range(env.config.n_pursuers):
        obs, *_ = env.step(int(rule_actions(obs["candidates"][None], obs["action_mask"][None])[0]))
    assert obs["candidates"][..., PREV].sum() >= 1.0


def test_itm_config_checks_the_rows_and_the_objective() -> None:
    cfg = make_config("quick", features="extended", upper_pretrain="imitation")
    assert cfg.features == "extended" and cfg.upper_pretrain == "imitation"
    paper = make_config("quick", upper_pretrain="imitation", features="paper")    # the rule reads the play's rows
    assert paper.features == "paper"
    with pytest.raises(ValueError, match="ITMConfig.features"):
        make_config("quick", features="wide")
    with pytest.raises(ValueError, match="ITMConfig.upper_pretrain"):
        make_config("quick", upper_pretrain="bc")

"""The full method end to end on a tiny budget: phase 1 imitates the threshold rule on the extended
rows, the lower actors start at the interception teacher, cross-training runs on the extended rows
with H from the ensemble in [4, 8], and the trained pair plays as it was trained."""

from __future__ import annotations

import json

import numpy as np
import pytest

from agents.evaluation.trained import trained_policy
from agents.hrl.episode import run_episode
from swarm_gym.engine import SwarmEngine
from swarm_gym.observe_ext import EXTENDED_FEATURE_DIM
from swarm_gym.scenario import preset
from tests.test_itm import TINY

FULL = dict(TINY, features="extended", upper_pretrain="imitation", lower_action_head="intercept",
            imitation_iterations=1, imitation_games=2, imitation_updates=20,
            truncation=dict(h_base=8.0, h_min=4, h_max=8, omega3=2.0), cross_guard_instances=6)


@pytest.fixture(scope="module")
def full_run(tmp_path_factory, itm_run):
    """The full method's cross-training (H in [4, 8], the guard) from the suite's tiny pre-training,
    which is the full method's already (the defaults: extended rows, imitation, intercept head)."""
    from agents.itm.branch import cross_train_from
    from agents.itm.config import make_config

    out = tmp_path_factory.mktemp("full") / "run"
    return cross_train_from(itm_run, out, make_config("quick", **FULL), seed=0), out


def test_full_method_trains_every_phase_on_the_extended_rows(full_run) -> None:
    run, out = full_run
    assert run.state.phase == "done"
    assert run.upper.observation_space["candidates"].shape[-1] == EXTENDED_FEATURE_DIM
    assert run.lower.policy.action_head == "intercept"
    rows = (out / "upper_pretrain" / "imitation.csv").read_text().splitlines()
    assert rows[0].startswith("iteration") and len(rows) == 3
    saved = json.loads((out / "config.json").read_text())
    assert saved["features"] == "extended" and saved["upper_pretrain"] == "imitation"


def test_the_guard_keeps_the_q_network_that_wins_more_selection_games(full_run) -> None:
    from agents.deploy.model_files import load_layer

    run, out = full_run
    guard = json.loads((out / "cross_guard.json").read_text())
    assert guard == run.state.cross_guard and guard["n_instances"] == 6 and guard["seed"] == 30000
    assert guard["kept"] == ("pre" if guard["pre"] > guard["cross"] else "cross")
    final = load_layer(out / "upper.zip", "upper").policy.q_net.state_dict()
    phase1 = load_layer(out / "upper_pretrain" / "model.zip", "upper").policy.q_net.state_dict()
    same = all(np.array_equal(final[k].numpy(), phase1[k].numpy()) for k in final)
    assert same == (guard["kept"] == "pre")
    live = run.upper.policy.q_net.state_dict()
    assert all(np.array_equal(final[k].numpy(), live[k].numpy()) for k in final)


def test_full_method_plays_as_trained(full_run) -> None:
    _, out = full_run
    policy = trained_policy(out)
    assert policy.features == "extended" and policy.h_fn is not None and policy.refresh_on_loss
    eng = SwarmEngine(preset("V10", max_steps=40), n_worlds=3, seed=4)
    run_episode(policy, eng)
    assert np.all(eng.outcome != 0)
    assert np.all((policy.horizon >= 4) & (policy.horizon <= 8))

"""Pre-training with the ``"intercept"`` head: the interception teacher's rollouts fill the replay
buffer and nothing is cloned (the actor is that teacher already), the teacher stays the anchor."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch as th

from agents.deploy.model_files import load_layer
from agents.inference import lean_lower
from agents.lower.pretrain import behaviour_clone, pretrain_lower
from agents.lower.teachers import InterceptPursuit
from swarm_gym.envs.path import SwarmPathVecEnv
from tests.test_intercept_head import SCALE, model, teacher, world_obs


def test_the_warm_start_keeps_the_rollouts_and_fits_nothing() -> None:
    m = model()
    before = {k: v.clone() for k, v in m.actor.state_dict().items()}
    env = SwarmPathVecEnv(2, scenario="V10", seed=0)
    assert behaviour_clone(m, teacher(), env, steps=10, fit_updates=50) == 0.0
    assert all(th.equal(before[k], v) for k, v in m.actor.state_dict().items())
    assert m.replay_buffer.size() == 10


def test_pretrain_lower_with_the_intercept_head(tmp_path) -> None:
    m = pretrain_lower("V10", episodes=1, n_envs=2, seed=0, out_dir=tmp_path, action_head="intercept",
                       net_arch=[16], warm_start_steps=20, max_steps=20, model_kwargs=dict(batch_size=32))
    assert m.policy.teacher == teacher().params() and m.actor.residual_scale == SCALE
    assert isinstance(m.anchor_policy, InterceptPursuit) and m.anchor_policy.params() == m.policy.teacher
    meta = json.loads((tmp_path / "config.json").read_text())
    assert (meta["action_head"], meta["warm_start"], meta["anchor"]) == ("intercept", "intercept", "intercept")
    assert meta["model_kwargs"]["anchor_weight"] == 5.0
    back = load_layer(tmp_path / "model.zip", "lower")
    obs = world_obs(10)
    np.testing.assert_array_equal(lean_lower(back)(obs), lean_lower(m)(obs))


def test_cli_pretrain_lower_takes_the_intercept_head(tmp_path, capsys) -> None:
    from agents.cli.main import main

    out = tmp_path / "lower"
    assert main(["pretrain-lower", "--episodes", "1", "--n-envs", "2", "--out", str(out), "--net-arch", "16",
                 "--batch-size", "64", "--action-head", "intercept", "--warm-start", "none",
                 "--eval-instances", "0", "--verbose", "0"]) == 0
    meta = json.loads((out / "config.json").read_text())
    assert (meta["action_head"], meta["warm_start"], meta["anchor"]) == ("intercept", None, "intercept")
    assert load_layer(out / "model.zip", "lower").policy.action_head == "intercept"




def test_the_intercept_head_takes_no_other_warm_start() -> None:
    with pytest.raises(ValueError, match="warm_start must be None or 'intercept' with action_head='intercept'"):
        pretrain_lower("V10", episodes=1, action_head="intercept", warm_start="lead")

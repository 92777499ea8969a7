"""The interaction step's constants have one definition each (``swarm_gym/constants.py``).

Eq. 21, H = floor(-omega_3 V-hat + H_base) in [H_min, H_max]: H_base = 19 and H_min = 13 are the
paper's method as first built here (the ``paper`` ablation), and every default of eq. 21 and of the
option discount's reference length is the same; the full method's range (METHOD_H_MIN,
METHOD_H_MAX) spans the V-hat scale (``ITMConfig.truncation``). Where nothing sets H (the scenario's
``interaction_step``, a HierarchicalPolicy without ``h_fn``) it is H_FIXED, also defined once.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml
from gymnasium import spaces

from agents.hrl.policy import HierarchicalPolicy
from agents.itm.config import ITMConfig, make_config
from agents.upper.buffers import OptionDictReplayBuffer
from agents.upper.truncation import TruncationConfig, interaction_step
from swarm_gym.constants import H_BASE, H_FIXED, H_MAX, H_MIN, METHOD_H_MAX, METHOD_H_MIN, V_HAT_SCALE
from swarm_gym.envs import SwarmPathEnv
from swarm_gym.policies import StraightLinePursuit, greedy_allocation
from swarm_gym.scenario import ScenarioConfig

ROOT = Path(__file__).resolve().parents[1]


def test_eq_21_defaults_are_the_paper_methods() -> None:
    rule = TruncationConfig()
    assert (rule.h_base, rule.h_min, rule.h_max) == (H_BASE, H_MIN, H_MAX)
    # no uncertainty gives H_base, unbounded uncertainty the floor H_min
    np.testing.assert_array_equal(interaction_step(np.array([0.0, np.inf])), [int(H_BASE), H_MIN])
    np.testing.assert_array_equal(rule.h(np.array([0.0, np.inf])), [int(H_BASE), H_MIN])


def test_itm_spans_its_range_over_the_v_hat_scale() -> None:
    """The full method's eq. 21 takes METHOD_H_MAX below the V-hat scale and METHOD_H_MIN at its top,
    and eqs. 23 and 28 move over the same scale (IMVE is not pinned at a bound)."""
    rule = ITMConfig().truncation_rule()
    lo, hi = V_HAT_SCALE
    assert (rule.h_min, rule.h_max) == (METHOD_H_MIN, METHOD_H_MAX)
    np.testing.assert_array_equal(rule.h(np.array([0.5 * lo, hi + 1e-3])), [METHOD_H_MAX, METHOD_H_MIN])
    np.testing.assert_array_equal(rule.n(np.array([0.5 * lo, hi + 1e-3])), [rule.n_max, 1])
    w = rule.w(np.linspace(lo, hi, 5))
    assert np.isclose(w[0], 1.0, atol=1e-3) and np.isclose(w[-1], rule.w_min, atol=1e-3)


def test_paper_ablation_keeps_the_first_truncation() -> None:
    """The paper's method as first built (Tables II and III at 9a9622c): eq. 21 in [13, 19]."""
    cfg = make_config("quick", "paper")
    assert cfg.truncation == {"h_base": 19.0, "omega3": 4.0, "h_min": 13, "h_max": 19}
    assert cfg.truncation_rule() == TruncationConfig(omega3=4.0, h_base=19.0, h_min=13, h_max=19)
    assert (cfg.features, cfg.upper_pretrain, cfg.lower_action_head) == ("paper", "eq4", "residual")


def test_option_discount_counts_an_option_of_h_base_steps_as_one_decision() -> None:
    obs = spaces.Dict({"candidates": spaces.Box(-1, 1, (3, 4), np.float32), "action_mask": spaces.MultiBinary(3)})
    buf = OptionDictReplayBuffer(4, obs, spaces.Discrete(3), device="cpu", gamma=0.9)
    assert buf.h_ref == H_BASE
    sample = {"candidates": np.zeros((1, 3, 4), np.float32), "action_mask": np.ones((1, 3), np.int8)}
    buf.add(sample, sample, np.zeros((1, 1)), np.zeros(1), np.zeros(1), [{"option_steps": int(H_BASE)}])
    assert np.isclose(buf.discounts[0, 0], 0.9)


def test_where_nothing_sets_h_it_is_h_fixed() -> None:
    assert ScenarioConfig().interaction_step == H_FIXED
    env = SwarmPathEnv("V10")
    assert env.get_interaction_step() == H_FIXED
    assert HierarchicalPolicy(greedy_allocation, StraightLinePursuit()).interaction_step == H_FIXED
    assert H_MIN <= H_FIXED <= H_MAX


def test_config_files_repeat_the_constants() -> None:
    """The YAML files cannot import the constants; they must name the same values."""
    zoo = yaml.safe_load((ROOT / "zoo_configs" / "imvedqn.yml").read_text())
    for section in zoo.values():
        trunc = section.get("truncation_kwargs")
        if trunc is not None:
            assert (trunc["h_base"], trunc["h_min"], trunc["h_max"]) == (H_BASE, H_MIN, H_MAX)
    itm = yaml.safe_load((ROOT / "zoo_configs" / "itm.yml").read_text())["itm"]["truncation"]
    assert itm == ITMConfig().truncation and (itm["h_min"], itm["h_max"]) == (METHOD_H_MIN, METHOD_H_MAX)

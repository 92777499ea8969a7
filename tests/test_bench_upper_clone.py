"""bench.upper_clone: demonstrations of the expert system's allocation rules, and DQfD on them."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th

import swarm_gym  # noqa: F401
from agents.baselines.expert import rule_based_allocation
from agents.upper import IMVEDQN
from bench.upper_clone import agreement, clone_allocation, demonstrated_action, expert_demonstrations


def test_demonstrated_action_is_the_rules_evader_or_the_first_in_play():
    mask = np.array([False, True, True])
    assert demonstrated_action(np.array([2, 0]), 0, mask) == 2
    assert demonstrated_action(np.array([0, -1]), 0, mask) == 1          # the rules' evader is out of play
    assert demonstrated_action(np.array([0, -1]), 1, mask) == 1


def test_demonstrations_follow_the_rules_of_the_round_start():
    demos = expert_demonstrations("V10", rounds=3, seed=4, random_start=0)
    env = gym.make("SwarmAlloc-v0", scenario="V10")
    seeds = np.random.default_rng(4).integers(0, 2**31 - 1, 3)
    env.reset(seed=int(seeds[0]))
    rules = rule_based_allocation(env.unwrapped.engine)[0]
    n = int(demos.dones.nonzero()[0][0]) + 1                             # the first round's steps
    assert n == len(rules) and demos.dones[:n].sum() == 1
    np.testing.assert_array_equal(demos.actions[:n], rules)
    assert demos.mask[np.arange(len(demos)), demos.actions].all()       # every demonstrated action is in play


def test_dqfd_moves_the_greedy_allocation_towards_the_rules():
    th.set_num_threads(1)
    demos = expert_demonstrations("V10", rounds=20, seed=0, random_start=50)
    model = IMVEDQN("SwarmQPolicy", gym.make("SwarmAlloc-v0", scenario="V10"), seed=0,
                    policy_kwargs=dict(net_arch=[32, 32]))
    before = agreement(model, demos)
    stats = clone_allocation(model, demos, updates=400, batch_size=64, learning_rate=1e-3)
    assert stats["agreement"] > before + 0.1
    assert np.isfinite(stats["td_loss"]) and stats["margin_loss"] >= 0
    with pytest.raises(ValueError, match="margin"):
        clone_allocation(model, demos, margin=-1.0)

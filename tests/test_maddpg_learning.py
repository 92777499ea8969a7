"""MADDPG learns: a short run on 1 pursuer vs 1 evader raises the mean path reward (eq. 13)."""

from __future__ import annotations

import torch as th

from agents.evaluation.lower import evaluate_lower
from agents.lower import MADDPG
from swarm_gym.envs.path import SwarmPathVecEnv
from swarm_gym.policies import StraightLinePursuit

th.set_num_threads(1)

# 1 vs 1, no obstacles; the evader (almost still: 0.05 m/s) starts about 12 m west of the pursuer,
# so an untrained actor (outputs near 0: heading east, half speed) moves away from it and
# straight-line pursuit (heading west, full speed) is the optimum of eq. 9.
ONE_V_ONE = dict(n_pursuers=1, n_evaders=1, n_obstacles=0, max_steps=40, pursuer_start_x=0.0,
                 evader_start_x=-12.0, evader_vmax_range=(0.05, 0.05))


def test_short_training_raises_path_reward_on_one_vs_one() -> None:
    """Mean eq. 13 reward per pursuer-step on 32 fixed instances, before and after 2000 steps.

    Margin: we require the run to close a quarter of the gap between the untrained actor and
    straight-line pursuit (the optimum here), measured in the same test. In development three
    training seeds closed 54%, 73% and 73% of it (about 3.2 per step); the evaluation is
    deterministic on fixed instances, so a quarter leaves room for seed-to-seed variation while
    an actor that learned nothing (0%) or drifted (< 0%) fails.
    """
    env = SwarmPathVecEnv(4, scenario="V10", seed=0, **ONE_V_ONE)
    model = MADDPG("MlpPolicy", env, seed=0, learning_starts=256, batch_size=128, buffer_size=20_000, gamma=0.9,
                   gradient_steps=4, policy_kwargs=dict(net_arch=[32, 32]))
    pursuit = evaluate_lower(StraightLinePursuit(), "V10", n_instances=32, **ONE_V_ONE)["path_reward_step"]
    before = evaluate_lower(model, "V10", n_instances=32, **ONE_V_ONE)["path_reward_step"]
    assert pursuit > before + 1.0  # the set-up leaves room to learn
    model.learn(2000)
    after = evaluate_lower(model, "V10", n_instances=32, **ONE_V_ONE)["path_reward_step"]
    assert after > before + 0.25 * (pursuit - before), (before, after, pursuit)

"""The lower layer's interception teacher: the expert system's motion rules from eq. 7 alone."""

from __future__ import annotations

import numpy as np
import pytest

from agents.baselines.expert import CHASE, INTERCEPT, ExpertSystem, rule_based_allocation
from agents.deploy.model_files import load_layer
from agents.lower.pretrain import pretrain_lower, teacher_policy
from agents.lower.teachers import InterceptPursuit
from swarm_gym.engine import SwarmEngine
from swarm_gym.observe import POS_SCALE, lower_observation
from swarm_gym.policies import lead_point
from swarm_gym.scenario import resolve


def one_pursuer_obs(pos: tuple[float, float], evader: tuple[float, float], vel: tuple[float, float]) -> np.ndarray:
    obs = np.zeros((1, 16), dtype=np.float32)
    obs[0, 0:2] = np.array(pos) / np.array([20.0, 10.0])
    obs[0, 2:4] = (np.array(evader) - np.array(pos)) / POS_SCALE
    obs[0, 10:12] = vel
    return obs


def heading(action: np.ndarray) -> np.ndarray:
    psi = np.pi * action[..., 1]
    return np.stack([np.cos(psi), np.sin(psi)], axis=-1)


def test_a_pursuer_ahead_of_its_evader_steps_onto_the_route() -> None:
    """Target at (-18, 0), evader at (10, 0) running at it; a pursuer at (0, 5) is ahead of the
    evader and off its route: it heads straight down onto the route (0, 0), not at the evader."""
    t = InterceptPursuit()
    a = t(one_pursuer_obs((0.0, 5.0), (10.0, 0.0), (-1.0, 0.0)))
    assert a[0, 0] == 1.0                                             # full speed
    np.testing.assert_allclose(heading(a)[0], [0.0, -1.0], atol=1e-6)
    # behind the evader (or within chase range) it chases the evader's predicted position instead
    behind = heading(t(one_pursuer_obs((14.0, 2.0), (10.0, 0.0), (-1.0, 0.0))))[0]
    assert behind[0] < -0.8
    near = heading(t(one_pursuer_obs((8.0, 1.0), (10.0, 0.0), (-1.0, 0.0))))[0]
    lead = lead_point(np.array([2.0, -1.0]), np.array([-1.0, 0.0]))   # the evader's predicted position
    np.testing.assert_allclose(near, lead / np.linalg.norm(lead), atol=1e-6)
    # no target: stand (pursuit's convention)
    np.testing.assert_array_equal(t(np.zeros((1, 16), dtype=np.float32)), [[-1.0, 0.0]])


def test_the_teacher_heads_as_the_expert_system_does_without_neighbours_or_obstacles() -> None:
    """On real worlds, with the overlay off in both, the teacher's heading equals the expert
    system's motion rule for every pursuer in state INTERCEPT or CHASE whose lateral distance is
    not at the threshold where the two radii differ."""
    config = resolve("V10", capture_radius_range=(0.6, 0.6))   # one radius: one threshold
    eng = SwarmEngine(config, n_worlds=16)
    eng.seed(list(range(16)))
    eng.reset()
    expert = ExpertSystem(avoid_gain=0.0)
    teacher = InterceptPursuit.for_scenario(config, avoid_gain=0.0)
    agree = total = 0
    for _ in range(60):
        alloc = rule_based_allocation(eng)
        aim, state = expert.aim_points(eng, alloc)
        want = aim - eng.p_pos
        want /= np.maximum(np.linalg.norm(want, axis=-1, keepdims=True), 1e-12)
        got = heading(teacher(lower_observation(eng, alloc)))
        live = eng.p_active & np.isin(state, (INTERCEPT, CHASE)) & (alloc >= 0)
        cos = np.sum(want * got, axis=-1)[live]
        agree += int(np.sum(cos > 0.999))
        total += int(live.sum())
        eng.step(expert(eng))
    assert total > 1000 and agree / total > 0.97


def test_a_model_anchored_to_the_teacher_loads_it_back_without_unpickling(tmp_path) -> None:
    model = pretrain_lower("V10", episodes=1, n_envs=2, seed=0, out_dir=tmp_path, warm_start="intercept",
                           warm_start_steps=20, warm_start_updates=20, max_steps=20)
    assert isinstance(model.anchor_policy, InterceptPursuit)
    loaded = load_layer(tmp_path / "model.zip", "lower")
    assert vars(loaded.anchor_policy) == vars(model.anchor_policy)
    assert model.actor.residual_scale == (1.0, 1.0)                   # headings may turn by up to pi


def test_bad_teacher_names_and_values_are_one_line_errors() -> None:
    with pytest.raises(ValueError, match="warm_start must be None or one of"):
        pretrain_lower("V10", episodes=1, warm_start="intercpt")
    with pytest.raises(ValueError, match="unknown teacher"):
        teacher_policy("nope", resolve("V10"))
    with pytest.raises(ValueError, match="half_x must be > 0"):
        InterceptPursuit(half_x=0.0)
    with pytest.raises(ValueError, match="avoid_gain must be a finite number"):
        InterceptPursuit(avoid_gain=float("nan"))

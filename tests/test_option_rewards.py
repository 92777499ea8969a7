"""The options wrapper's cross-training rewards: what an episode sums to, and options that end
when an allocated evader leaves play."""

from __future__ import annotations

import numpy as np
import pytest

from swarm_gym.envs import SwarmHRLEnv
from swarm_gym.envs.hrl import target_lost
from swarm_gym.envs.hrl_vec import SwarmHRLVecEnv
from swarm_gym.policies import LeadPursuit


def play(env: SwarmHRLVecEnv, episodes: int, seed: int = 0) -> list[dict]:
    """Random valid allocations until ``episodes`` episodes ended; per episode its reward sum,
    captures, arrivals, outcome and the option lengths."""
    rng = np.random.default_rng(seed)
    obs = env.reset()
    acc = [dict(reward=0.0, options=[]) for _ in range(env.num_envs)]
    done_eps: list[dict] = []
    while len(done_eps) < episodes:
        mask = obs["action_mask"].astype(bool)
        obs, r, d, infos = env.step(np.array([rng.choice(np.flatnonzero(m)) for m in mask]))
        for b in range(env.num_envs):
            acc[b]["reward"] += float(r[b])
            if infos[b]["option_steps"]:
                acc[b]["options"].append(infos[b]["option_steps"])
            if d[b]:
                done_eps.append(dict(acc[b], captures=infos[b]["captures"], arrivals=infos[b]["arrivals"],
                                     won=infos[b]["is_success"], h=infos[b]["interaction_step"]))
                acc[b] = dict(reward=0.0, options=[])
    return done_eps


def test_outcome_reward_sums_to_captures_minus_arrivals_plus_the_outcome() -> None:
    env = SwarmHRLVecEnv(4, scenario="V10", lower_policy=LeadPursuit(), seed=3, path_weight=0.0,
                         allo_weight=0.0, arrival_penalty=1.0, outcome_reward=5.0)
    episodes = play(env, 4)
    for ep in episodes:
        expected = ep["captures"] - ep["arrivals"] + (5.0 if ep["won"] else -5.0)
        assert ep["reward"] == pytest.approx(expected, abs=1e-4)
    assert any(ep["captures"] for ep in episodes) and any(ep["arrivals"] for ep in episodes)


def test_paper_reward_is_unchanged_by_the_new_weights_at_their_defaults() -> None:
    kwargs = dict(scenario="V10", lower_policy=LeadPursuit(), seed=1, max_steps=60)
    a = play(SwarmHRLVecEnv(2, **kwargs), 3)
    b = play(SwarmHRLVecEnv(2, allo_weight=1.0, arrival_penalty=0.0, end_on_loss=False, **kwargs), 3)
    assert [ep["reward"] for ep in a] == [ep["reward"] for ep in b]


def test_options_end_when_an_allocated_evader_leaves_play() -> None:
    """With end_on_loss an option stops after the step in which an allocated evader was captured
    or arrived; without it every option but an episode's last runs H steps."""
    kwargs = dict(scenario="V10", lower_policy=LeadPursuit(), max_steps=200)
    short = [o for ep in play(SwarmHRLVecEnv(4, seed=5, end_on_loss=True, **kwargs), 4) for o in ep["options"][:-1]]
    full = [o for ep in play(SwarmHRLVecEnv(4, seed=5, **kwargs), 4) for o in ep["options"][:-1]]
    assert set(full) == {16}
    assert min(short) < 16 and max(short) == 16
    env = SwarmHRLEnv(end_on_loss=True, **kwargs)
    obs, _ = env.reset(seed=5)
    early = 0
    for _ in range(400):                   # every option that ends early ends on a lost target
        obs, _, term, trunc, info = env.step(int(np.argmax(obs["action_mask"])))
        if term or trunc:
            break
        if 0 < info["option_steps"] < env.get_interaction_step():
            assert target_lost(env.engine, env.core.allocation)[0]
            early += 1
    assert early > 0


def test_both_envs_take_their_reward_weights_and_checks_from_one_dataclass() -> None:
    import dataclasses
    import inspect

    from swarm_gym.rewards import OptionRewards

    fields = {f.name: f.default for f in dataclasses.fields(OptionRewards)}
    for cls in (SwarmHRLEnv, SwarmHRLVecEnv):
        params = inspect.signature(cls.__init__).parameters
        assert {name: params[name].default for name in fields} == fields        # one default per weight
    assert SwarmHRLEnv("V10", outcome_reward=5.0).rewards == OptionRewards(outcome_reward=5.0)
    for cls in (SwarmHRLEnv, lambda **kw: SwarmHRLVecEnv(2, **kw)):
        with pytest.raises(ValueError, match="arrival_penalty"):
            cls(arrival_penalty=-1.0)
        with pytest.raises(ValueError, match="path_weight"):
            cls(path_weight=float("nan"))

"""EnsembleCallback: H reaches the inner options wrapper; the fixed-H ablation never changes it."""

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

import swarm_gym  # noqa: F401
from agents.upper import IMVEDQN
from agents.upper.callbacks import EnsembleCallback

SMALL = dict(learning_starts=30, imve_starts=10**9, ensemble_gradient_steps=0, batch_size=32,
             policy_kwargs=dict(net_arch=[16]), seed=0,
             ensemble_kwargs=dict(n_members=3, hidden_sizes=(16, 16)))


def make_hrl():
    # a wrapper on top, as gym.make adds: set_attr would stop there, env_method must not
    return gym.wrappers.RecordEpisodeStatistics(gym.make("SwarmHRL-v0", scenario="V10", max_steps=60))


@pytest.mark.parametrize("vec_cls", [DummyVecEnv, SubprocVecEnv])
def test_h_set_by_callback_reaches_inner_wrapper(vec_cls):
    kwargs = {"start_method": "fork"} if vec_cls is SubprocVecEnv else {}
    venv = vec_cls([make_hrl for _ in range(2)], **kwargs)
    try:
        # omega3 = 0 makes eq. 21 give H_base exactly, distinct from the env's initial H of 16
        model = IMVEDQN("SwarmQPolicy", venv, use_ensemble=True,
                        truncation_kwargs=dict(h_base=18, h_min=13, h_max=19, omega3=0.0), **SMALL)
        cb = EnsembleCallback(min_transitions=30, gradient_steps=2)
        assert venv.env_method("get_interaction_step") == [16, 16]
        model.learn(160, callback=cb)
        assert model.ensemble_updates > 0 and cb.h_history
        read_back = venv.env_method("get_interaction_step")
        for i, h in cb.last_h.items():
            assert read_back[i] == h == 18
        assert set(cb.last_h) == {0, 1}
    finally:
        venv.close()


def test_fixed_h_ablation_never_changes_h():
    venv = DummyVecEnv([make_hrl for _ in range(2)])
    model = IMVEDQN("SwarmQPolicy", venv, use_ensemble=False, **SMALL)
    seen: list[list[int]] = []

    class Spy(EnsembleCallback):
        def _on_step(self) -> bool:
            seen.append(self.training_env.env_method("get_interaction_step"))
            return super()._on_step()

    model.learn(120, callback=Spy(fixed_h=13))
    assert seen and all(h == [13, 13] for h in seen)


def test_callback_without_ensemble_is_a_clear_error():
    venv = DummyVecEnv([make_hrl])
    model = IMVEDQN("SwarmQPolicy", venv, use_ensemble=False, **SMALL)
    with pytest.raises(ValueError, match="use_ensemble=True"):
        model.learn(10, callback=EnsembleCallback())


@pytest.mark.parametrize("kwargs", [dict(train_freq=0), dict(fixed_h=0), dict(gradient_steps=-1)])
def test_bad_callback_arguments(kwargs):
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        EnsembleCallback(**kwargs)


def test_logged_win_rate_and_h_history_are_finite():
    venv = DummyVecEnv([make_hrl])
    model = IMVEDQN("SwarmQPolicy", venv, use_ensemble=True, **SMALL)
    cb = EnsembleCallback(min_transitions=30, gradient_steps=2)
    model.learn(200, callback=cb)
    assert cb.episodes >= 1 and len(cb.wins) == min(cb.episodes, cb.wins.maxlen)
    assert set(cb.wins) <= {0.0, 1.0}                        # one win/loss per finished episode
    assert np.isfinite([v for _, _, v in cb.h_history]).all()
    assert all(13 <= h <= 19 for _, h, _ in cb.h_history)

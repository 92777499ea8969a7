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


def test_fixed_h_ablation_still_trains_the_ensemble_so_imve_runs():
    """H13/H16/H19 differ from adaptive H in H alone: the ensemble trains and IMVE starts."""
    venv = DummyVecEnv([make_hrl for _ in range(2)])
    model = IMVEDQN("SwarmQPolicy", venv, use_ensemble=True, **{**SMALL, "imve_starts": 2})
    cb = EnsembleCallback(fixed_h=13, min_transitions=30, gradient_steps=2)
    calls: list[int] = []
    imve_loss = model.imve_loss
    model.imve_loss = lambda *a: (calls.append(1), imve_loss(*a))[1]      # count the IMVE terms computed
    model.learn(200, callback=cb)
    assert model.ensemble_updates > 2 and not cb.h_history
    assert venv.env_method("get_interaction_step") == [13, 13]
    assert calls


def test_h_comes_from_v_hat_at_the_executed_action():
    """With epsilon = 1 the executed actions are random: each H written equals eq. 21 of V-hat at
    (s, executed a), which differs from V-hat at the greedy action somewhere."""
    venv = DummyVecEnv([make_hrl for _ in range(2)])
    model = IMVEDQN("SwarmQPolicy", venv, use_ensemble=True,
                    truncation_kwargs=dict(h_base=16, h_min=1, h_max=60, omega3=40.0),
                    **{**SMALL, "exploration_initial_eps": 1.0, "exploration_final_eps": 1.0, "learning_starts": 0})
    checked: list[tuple[float, float]] = []

    class Spy(EnsembleCallback):
        def _set_h(self, indices, obs, actions):
            super()._set_h(indices, obs, actions)
            sub = {k: np.asarray(obs[k])[indices] for k in obs}
            v_exec, _ = self.pair_uncertainty(sub, actions[indices])
            v_greedy, greedy = self.pair_uncertainty(sub)
            for n, i in enumerate(indices):
                assert self.last_h[i] == int(self.model.truncation.h(v_exec[n:n + 1])[0])
                if greedy[n] != actions[i]:
                    checked.append((float(v_exec[n]), float(v_greedy[n])))

    model.learn(300, callback=Spy(min_transitions=20, gradient_steps=2))
    assert checked, "no round closed with a non-greedy action"
    assert any(a != b for a, b in checked)


def test_ensemble_normaliser_counts_each_stored_transition_once():
    """The running normalisation holds the statistics of the stored transitions, each counted once,
    however many ensemble steps replayed them (0 or 4 per update)."""
    import torch as th

    updates = []
    for steps in (0, 4):
        env = DummyVecEnv([lambda: gym.make("SwarmAlloc-v0", scenario="V10")])
        model = IMVEDQN("SwarmQPolicy", env, use_ensemble=True, **{**SMALL, "ensemble_gradient_steps": steps})
        model.learn(80)
        rb, n = model.replay_buffer, model.replay_buffer.size()
        t = lambda a, n=n: th.as_tensor(a[:n, 0])  # noqa: E731
        x, y = model.upper_model.dataset({k: t(v) for k, v in rb.observations.items()}, t(rb.actions).reshape(-1),
                                         {k: t(v) for k, v in rb.next_observations.items()}, t(rb.rewards),
                                         t(rb.dones * (1 - rb.timeouts)))
        ens = model.ensemble
        assert float(ens.count) == x.shape[0] > 0
        np.testing.assert_allclose(ens.out_mean.numpy(), y.double().mean(0).numpy(), atol=1e-5)
        np.testing.assert_allclose(ens.in_mean.numpy(), x.double().mean(0).numpy(), atol=1e-5)
        np.testing.assert_allclose(ens.out_m2.numpy(), ((y.double() - y.double().mean(0)) ** 2).sum(0).numpy(),
                                   rtol=1e-4, atol=1e-5)
        updates.append(model.ensemble_updates)
    assert updates[0] == 0 < updates[1]


def test_a_model_saves_while_the_callback_has_its_action_hook_set(tmp_path):
    """ITM checkpoints save the upper model in the middle of learn(): the hook is not saved."""
    venv = DummyVecEnv([make_hrl])
    model = IMVEDQN("SwarmQPolicy", venv, use_ensemble=True, **SMALL)

    class SaveMidway(EnsembleCallback):
        def _on_step(self) -> bool:
            if self.n_calls == 5:
                assert self.model.action_hook is not None
                self.model.save(tmp_path / "mid.zip")
            return super()._on_step()

    model.learn(20, callback=SaveMidway())
    assert model.action_hook is None
    assert IMVEDQN.load(tmp_path / "mid.zip").action_hook is None

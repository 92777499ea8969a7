"""Torch's thread count while the algorithms train: ``n_threads`` of IMVEDQN and MADDPG."""

from __future__ import annotations

import gymnasium as gym
import pytest
import torch as th
from stable_baselines3.common.callbacks import BaseCallback

import swarm_gym  # noqa: F401  (registers the envs)
from agents.common.threads import torch_threads
from agents.lower import MADDPG
from agents.upper import IMVEDQN
from swarm_gym.envs.path import SwarmPathVecEnv

UPPER = dict(policy_kwargs=dict(net_arch=[16]), learning_starts=40, batch_size=16, seed=0)


class ThreadsSeen(BaseCallback):
    """Records torch's thread count at every step of ``learn``."""

    def __init__(self) -> None:
        super().__init__()
        self.seen: set[int] = set()

    def _on_step(self) -> bool:
        self.seen.add(th.get_num_threads())
        return True


@pytest.fixture
def caller_threads():
    """Yields a setter for the caller's thread count; the suite's one thread is back afterwards."""
    before = th.get_num_threads()
    yield th.set_num_threads
    th.set_num_threads(before)


def test_torch_threads_sets_the_count_and_restores_the_callers(caller_threads) -> None:
    caller_threads(1)
    with torch_threads(3):
        assert th.get_num_threads() == 3
    assert th.get_num_threads() == 1
    with pytest.raises(RuntimeError, match="inside"), torch_threads(2):
        raise RuntimeError("inside")
    assert th.get_num_threads() == 1                     # restored after an exception too
    caller_threads(2)
    with torch_threads(None):
        assert th.get_num_threads() == 2                 # None leaves torch alone
    assert th.get_num_threads() == 2


@pytest.mark.parametrize("bad", [0, -1, 1.5, True, "2"])
def test_bad_n_threads_is_refused_naming_the_field(bad: object) -> None:
    with pytest.raises(ValueError, match="n_threads"):
        IMVEDQN("SwarmQPolicy", gym.make("SwarmAlloc-v0"), n_threads=bad, **UPPER)
    with pytest.raises(ValueError, match="n_threads"):
        MADDPG("MlpPolicy", SwarmPathVecEnv(1, scenario="V10", seed=0), n_threads=bad, buffer_size=100)


@pytest.mark.parametrize("algo", ["IMVEDQN", "MADDPG"])
@pytest.mark.parametrize(("n_threads", "expected"), [(1, 1), (3, 3), (None, 2)])
def test_learn_runs_at_n_threads_and_gives_the_callers_count_back(caller_threads, algo: str,
                                                                   n_threads: int | None, expected: int) -> None:
    if algo == "IMVEDQN":
        model = IMVEDQN("SwarmQPolicy", gym.make("SwarmAlloc-v0"), n_threads=n_threads, **UPPER)
    else:
        env = SwarmPathVecEnv(1, scenario="V10", seed=0, n_pursuers=3, n_evaders=3, max_steps=20)
        model = MADDPG("MlpPolicy", env, n_threads=n_threads, learning_starts=8, batch_size=8, buffer_size=100,
                       policy_kwargs=dict(net_arch=[8]), seed=0)
    assert model.n_threads == n_threads
    seen = ThreadsSeen()
    caller_threads(2)
    model.learn(12, callback=seen)
    assert seen.seen == {expected}
    assert th.get_num_threads() == 2


def test_n_threads_is_saved_and_older_files_train_at_one_thread(tmp_path) -> None:
    model = IMVEDQN("SwarmQPolicy", gym.make("SwarmAlloc-v0"), n_threads=None, **UPPER)
    model.save(tmp_path / "none.zip")
    assert IMVEDQN.load(tmp_path / "none.zip").n_threads is None
    del model.n_threads                                  # a file written before the parameter existed
    model.save(tmp_path / "old.zip")
    assert IMVEDQN.load(tmp_path / "old.zip").n_threads == 1
    assert IMVEDQN.load(tmp_path / "old.zip", n_threads=4).n_threads == 4

"""Upper-layer pre-training (Algorithm 1, lines 1-5).

:func:`pretrain_upper` trains :class:`~agents.upper.IMVEDQN` on SwarmAlloc-v0 for ``E_pu``
episodes (one allocation round each, ``T_u = I`` steps) drawn from a pool of randomly generated
instances (the paper: E_pu = 300 episodes over 100 instances), with the static reward of eq. 4
and the loss of eq. 5. It writes the model (``.zip``, atomically), the learning curve of Fig. 4(a)
(PNG and CSV) and TensorBoard logs.

:func:`agents.evaluation.upper.evaluate_allocation` measures the learned allocation against the
exact optimum of eq. 43 on fixed instances.

CLI: ``swarm-hrl pretrain-upper --scenario V10 --episodes 300 --out runs/upper`` (:mod:`agents.cli.pretrain_upper`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.monitor import Monitor

import swarm_gym  # noqa: F401  (registers the envs)
from agents.common import plots
from agents.common.interrupt import StopOnRequest
from agents.upper import IMVEDQN
from agents.upper.hyperparameters import UPPER_DEFAULTS
from swarm_gym.constants import MAX_INSTANCES
from swarm_gym.io import atomic_write
from swarm_gym.scenario import ScenarioConfig, resolve
from swarm_gym.validation import check_int

#: hyperparameters of the pre-training run: IMVEDQN's defaults (:data:`~agents.upper.hyperparameters.UPPER_DEFAULTS`,
#: Table I where it speaks) named here, since cross-training takes its shared ones from this dict, and the
#: pre-training's own: 4 gradient steps per step, the Q-network's widths (ours, see docs/differences.md)
PRETRAIN_DEFAULTS: dict[str, Any] = {
    **{k: getattr(UPPER_DEFAULTS, k) for k in ("learning_rate", "gamma", "tau", "batch_size", "buffer_size",
                                               "learning_starts", "train_freq", "target_update_interval",
                                               "exploration_fraction", "exploration_final_eps")},
    "gradient_steps": 4, "policy_kwargs": dict(net_arch=[64, 64]),
}


class InstancePool(gym.Wrapper):
    """Resets the wrapped env on a fixed pool of instance seeds, drawn at random each episode
    (the paper's "E_pu episodes in 100 randomly generated instances").

    :param env: the environment.
    :param seeds: the instance seeds.
    :param seed: seed of the draw.
    """

    def __init__(self, env: gym.Env, seeds: list[int] | np.ndarray, seed: int | None = None) -> None:
        super().__init__(env)
        if len(seeds) == 0:
            raise ValueError("seeds must not be empty")
        self.seeds = [int(s) for s in seeds]
        self._rng = np.random.default_rng(seed)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        return self.env.reset(seed=self.seeds[int(self._rng.integers(len(self.seeds)))], options=options)


def save_learning_curve(returns: np.ndarray, path: str | Path, window: int = 20, title: str = "") -> None:
    """Fig. 4(a): episode return (eq. 4 summed over the round) per episode, moving mean +- std; PNG + CSV."""
    r = np.asarray(returns, dtype=np.float64)
    if r.ndim != 1 or r.size == 0:
        raise ValueError(f"returns must be a non-empty 1-D array, got shape {r.shape}")
    w = max(1, min(window, r.size))
    mean, std = plots.trailing_mean_std(r, w)
    plots.save_learning_curve(path, r, w, "episode return (eq. 4)",
                              title or "Upper-layer pre-training (target allocation)")
    plots.write_csv(Path(path).with_suffix(".csv"), ["episode", "return", "moving_mean", "moving_std"],
                    zip(np.arange(1, r.size + 1), r, mean, std, strict=True))


def pretrain_upper(scenario: str | ScenarioConfig = "V10", episodes: int = 300, n_instances: int = 100,
                   seed: int = 0, out_dir: str | Path | None = "runs/pretrain_upper", use_ensemble: bool = False,
                   hyperparams: dict[str, Any] | None = None, verbose: int = 0,
                   env_kwargs: dict[str, Any] | None = None,
                   tensorboard_log: str | Path | None = None, progress_bar: bool = False,
                   callbacks: list[BaseCallback] | None = None) -> IMVEDQN:
    """Algorithm 1, lines 1-5: pre-train the upper layer for ``episodes`` (E_pu) allocation rounds.

    :param scenario: preset name or ScenarioConfig (V10 in the paper's Fig. 4a).
    :param episodes: E_pu, episodes of ``T_u = I`` allocation steps each.
    :param n_instances: size of the pool of random training instances (0: a fresh instance every episode).
    :param seed: seed of the model, the instance pool and its draw.
    :param out_dir: where ``model.zip``, ``learning_curve.png/.csv`` and ``tb/`` go (None: write nothing).
    :param use_ensemble: train the ensemble and use IMVE during pre-training (the paper does not).
    :param hyperparams: overrides of :data:`PRETRAIN_DEFAULTS` (IMVEDQN keyword arguments).
    :param env_kwargs: extra ``SwarmAlloc-v0`` arguments, e.g. ``random_start=150``.
    :param tensorboard_log: TensorBoard folder (default ``out_dir/tb``; None without ``out_dir``: none).
    :param progress_bar: show SB3's progress bar.
    :param callbacks: more SB3 callbacks of the run, called before the model is saved (ITM's
        choice of the network by its wins: :class:`agents.itm.selection.WinRateSelection`).
    :return: the trained model.
    """
    check_int("episodes", episodes)
    check_int("n_instances", n_instances, minimum=0, maximum=MAX_INSTANCES)
    cfg = resolve(scenario)
    th.set_num_threads(1)
    env: gym.Env = gym.make("SwarmAlloc-v0", scenario=cfg, **(env_kwargs or {}))
    if n_instances:
        pool = np.random.default_rng(seed).integers(0, 2**31 - 1, n_instances)
        env = InstancePool(env, pool, seed=seed + 1)
    env = Monitor(env)
    kwargs = {**PRETRAIN_DEFAULTS, **(hyperparams or {})}
    out = Path(out_dir) if out_dir is not None else None
    if tensorboard_log is None and out is not None:
        tensorboard_log = out / "tb"
    model = IMVEDQN("SwarmQPolicy", env, use_ensemble=use_ensemble, seed=seed, verbose=verbose,
                    tensorboard_log=None if tensorboard_log is None else str(tensorboard_log), **kwargs)
    # Ctrl-C inside a training run raises Interrupted at the next step (agents.common.interrupt)
    model.learn(total_timesteps=episodes * cfg.n_pursuers, tb_log_name="IMVEDQN_pretrain", progress_bar=progress_bar,
                callback=CallbackList([StopOnRequest("the upper layer's pre-training"), *(callbacks or [])]))
    if out is not None:
        atomic_write(out / "model.zip", lambda tmp: model.save(tmp))
        returns = np.asarray(env.get_episode_rewards(), dtype=np.float64)
        if returns.size:
            save_learning_curve(returns, out / "learning_curve.png", title=f"Upper-layer pre-training, {cfg.name}")
    return model

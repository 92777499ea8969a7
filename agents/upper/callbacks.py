"""EnsembleCallback: the uncertainty-driven interaction step of UQ-HRL (paper IV-C, eqs. 16-21).

During cross-training (Algorithm 1, lines 12-26) the upper layer (:class:`~agents.upper.IMVEDQN`)
learns on ``SwarmHRL-v0``. After every environment step this callback

1. counts the rounds that ended (``info["option_steps"] > 0``) and, every ``train_freq`` rounds,
   trains the model's probabilistic ensemble M_phi on the replay buffer (eq. 18, Algorithm 1
   line 23, "refresh networks Q and M_phi");
2. for each env whose next decision closes a round (``info["decisions_left"] == 1``), computes
   V-hat (eq. 20) of the pair (s, a) about to be played, with a the action the model executes
   there (exploration included: IMVEDQN calls :meth:`before_actions` between choosing the actions
   and stepping the env), turns it into H by eq. 21 and writes it into that env with
   ``training_env.env_method("set_interaction_step", H, indices=[i])``: ``env_method`` reaches
   the inner options wrapper through any Gymnasium wrappers, ``set_attr`` would not;
3. logs ``hrl/H``, ``hrl/V_hat``, ``hrl/N`` (eq. 23 at the same pair), ``hrl/win_rate``,
   ``hrl/captures``, ``hrl/arrivals``, ``hrl/collisions`` and ``hrl/ensemble_nll``, and keeps the
   history of H for the paper's Fig. 8 in :attr:`h_history`.

With ``fixed_h`` it is the paper's fixed-H ablation: H is set once at the start and never changed;
the ensemble still trains (when the model has one), so that IMVE runs as in the adaptive runs and
the ablation compares H alone.
The model's own ``ensemble_gradient_steps`` should be 0 when this callback trains the ensemble.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback

from agents.upper.policies import ACTION_MASK, CANDIDATES


class EnsembleCallback(BaseCallback):
    """Trains the ensemble, sets the interaction step H from its uncertainty, logs both.

    :param train_freq: train the ensemble every ``train_freq`` completed rounds (all envs).
    :param gradient_steps: ensemble NLL steps per training.
    :param batch_size: replay transitions per ensemble step (None: the model's).
    :param min_transitions: replay transitions needed before the ensemble is trained.
    :param fixed_h: fixed-H ablation: set H once and never change it.
    :param win_window: episodes in the rolling win rate.
    :param verbose: 0 silent, 1 info.
    """

    def __init__(self, train_freq: int = 1, gradient_steps: int = 8, batch_size: int | None = None,
                 min_transitions: int = 256, fixed_h: int | None = None, win_window: int = 20,
                 verbose: int = 0) -> None:
        super().__init__(verbose)
        for name, value, lo in (("train_freq", train_freq, 1), ("gradient_steps", gradient_steps, 0),
                                ("min_transitions", min_transitions, 0), ("win_window", win_window, 1)):
            if not isinstance(value, int) or value < lo:
                raise ValueError(f"EnsembleCallback.{name} must be an integer >= {lo}, got {value!r}")
        if fixed_h is not None and (not isinstance(fixed_h, int) or fixed_h < 1):
            raise ValueError(f"EnsembleCallback.fixed_h must be a positive integer, got {fixed_h!r}")
        self.train_freq = train_freq
        self.gradient_steps = gradient_steps
        self.batch_size = batch_size
        self.min_transitions = min_transitions
        self.fixed_h = fixed_h
        self.rounds = 0
        self.episodes = 0
        self.last_nll = float("nan")
        self.wins: deque[float] = deque(maxlen=win_window)
        self.h_history: list[tuple[int, int, float]] = []     # (num_timesteps, H, V-hat)
        self.last_h: dict[int, int] = {}                        # env index -> H last written
        self._closing: list[int] = []                           # envs whose next decision closes a round

    def counters(self) -> dict[str, Any]:
        """What a checkpoint keeps of this callback (JSON): rounds, episodes, H history, H per env, wins."""
        return {"rounds": self.rounds, "episodes": self.episodes, "h_history": self.h_history,
                "last_h": {str(k): v for k, v in self.last_h.items()}, "wins": list(self.wins)}

    def load_counters(self, data: dict[str, Any]) -> None:
        """Continue from :meth:`counters` of a checkpoint."""
        self.rounds, self.episodes = int(data["rounds"]), int(data["episodes"])
        self.h_history = [tuple(x) for x in data["h_history"]]
        self.last_h = {int(k): int(v) for k, v in data["last_h"].items()}
        self.wins.extend(data["wins"])

    # ----------------------------------------------------------------------------------------
    def _on_training_start(self) -> None:
        if self.fixed_h is not None:
            self.training_env.env_method("set_interaction_step", self.fixed_h)
            return
        if getattr(self.model, "upper_model", None) is None:
            raise ValueError("EnsembleCallback needs an IMVEDQN built with use_ensemble=True "
                             "(or fixed_h for the fixed-H ablation)")
        self.model.action_hook = self.before_actions

    def _on_training_end(self) -> None:
        if getattr(self.model, "action_hook", None) == self.before_actions:
            self.model.action_hook = None

    def _on_step(self) -> bool:
        infos: list[dict[str, Any]] = self.locals["infos"]
        dones = np.asarray(self.locals["dones"])
        self._record_episodes(infos, dones)
        ended = sum(1 for info in infos if info.get("option_steps", 0) > 0)
        if ended:
            before = self.rounds // self.train_freq
            self.rounds += ended
            if self.rounds // self.train_freq > before:
                self._train_ensemble()
        if self.fixed_h is None:
            self._closing = [i for i, info in enumerate(infos) if info.get("decisions_left") == 1 and not dones[i]]
        return True

    def before_actions(self, obs: dict[str, np.ndarray], actions: np.ndarray) -> None:
        """IMVEDQN's action hook: set H (eq. 21) in the envs whose round the actions close, from
        V-hat at the executed pairs (s, a)."""
        closing, self._closing = self._closing, []
        if closing and self.model.ensemble_updates > 0:
            self._set_h(closing, obs, np.asarray(actions).reshape(-1))

    # ----------------------------------------------------------------------------------------
    def _record_episodes(self, infos: list[dict[str, Any]], dones: np.ndarray) -> None:
        for info, done in zip(infos, dones, strict=True):
            if not done:
                continue
            self.episodes += 1
            self.wins.append(float(info.get("is_success", info.get("outcome", 0) == 1)))
            for key in ("captures", "arrivals", "collisions"):
                if key in info:
                    self.logger.record_mean(f"hrl/{key}", info[key])
        if self.wins:
            self.logger.record("hrl/win_rate", float(np.mean(self.wins)))
            self.logger.record("hrl/episodes", self.episodes)

    def _train_ensemble(self) -> None:
        if getattr(self.model, "upper_model", None) is None:          # fixed H without an ensemble
            return
        if self.gradient_steps == 0 or self.model.replay_buffer.size() < self.min_transitions:
            return
        self.last_nll = self.model.train_ensemble(self.gradient_steps, self.batch_size)
        self.logger.record("hrl/ensemble_nll", self.last_nll)

    def pair_uncertainty(self, obs: dict[str, np.ndarray], actions: np.ndarray | None = None
                         ) -> tuple[np.ndarray, np.ndarray]:
        """(V-hat (n,), actions (n,)) of eq. 20 for a batch of upper observations and the actions
        taken there (None: the online network's greedy masked actions)."""
        model = self.model
        obs_t, _ = model.policy.obs_to_tensor(obs)
        with th.no_grad():
            if actions is None:
                act = model.policy.q_net._predict(obs_t, deterministic=True).reshape(-1)
            else:
                act = th.as_tensor(np.asarray(actions), device=model.device).long().reshape(-1)
            v_hat = model.upper_model.uncertainty(obs_t[CANDIDATES].float(), obs_t[ACTION_MASK].float(), act)
        return v_hat.cpu().numpy().astype(np.float64), act.cpu().numpy()

    def _set_h(self, indices: list[int], obs: dict[str, np.ndarray], actions: np.ndarray) -> None:
        sub = {k: np.asarray(obs[k])[indices] for k in (CANDIDATES, ACTION_MASK)}
        v_hat, _ = self.pair_uncertainty(sub, actions[indices])
        bad = np.isnan(v_hat)
        if bad.any():                      # a diverged ensemble: the most cautious H, counted and logged
            self.nonfinite_vhat = getattr(self, "nonfinite_vhat", 0) + int(bad.sum())
            self.logger.record("hrl/nonfinite_vhat", self.nonfinite_vhat)
            v_hat = np.where(bad, np.inf, v_hat)
        v_hat = np.maximum(v_hat, 0.0)
        h = np.asarray(self.model.truncation.h(v_hat), dtype=np.int64)           # eq. 21
        n = np.asarray(self.model.truncation.n(v_hat), dtype=np.int64)           # eq. 23
        for i, h_i in zip(indices, h, strict=True):
            self.training_env.env_method("set_interaction_step", int(h_i), indices=[i])
            self.last_h[i] = int(h_i)
        for h_i, v_i in zip(h, v_hat, strict=True):
            self.h_history.append((int(self.num_timesteps), int(h_i), float(v_i)))
        self.logger.record_mean("hrl/H", float(h.mean()))
        self.logger.record_mean("hrl/V_hat", float(v_hat.mean()))
        self.logger.record_mean("hrl/N", float(n.mean()))

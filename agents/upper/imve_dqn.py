"""IMVEDQN: size-free double DQN with improved model-based value expansion (paper IV-A, IV-B).

- Double DQN (eq. 5): ``y = r + gamma_k max Q_target(s', argmax_a Q(s', a))`` with the online network
  choosing and the target network evaluating; ``gamma_k`` is the replay buffer's ``discounts`` when
  it provides them (SB3's n-step buffer, or gamma^k of a semi-MDP option that ran k steps), else
  gamma. MSE loss as in eq. 5 (``loss="huber"`` for SB3's smooth L1).
- Soft target update of eq. 6 with zeta = ``tau`` = 1e-2 after every environment step (with B worlds,
  every vector step of B transitions, SB3's rule; its warning about it is silenced at interval 1).
- Action masks (``obs["action_mask"]``) everywhere: greedy actions, epsilon-exploration, the
  warm-up phase and the bootstrap targets never pick a captured or arrived evader.
- With an ensemble (``use_ensemble=True``) the loss adds the IMVE loss of eqs. 26-27 over N imagined
  steps from the real replay states, each term weighted by w-hat (eq. 28); N (eq. 23) and w-hat
  come from :mod:`agents.upper.truncation`. Without it IMVEDQN is plain double DQN (the HRL/IMVE ablation).

The upper transition model is :class:`~agents.upper.world_model.UpperTransitionModel`.
"""

from __future__ import annotations

import copy
import warnings
from collections.abc import Callable
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, PyTorchObs, Schedule
from stable_baselines3.dqn import DQN
from torch.nn import functional as F

from agents.common.numerics import check_finite
from agents.common.threads import check_threads, torch_threads
from agents.upper.anchor import large_margin_loss
from agents.upper.ensemble import ProbabilisticEnsemble
from agents.upper.hyperparameters import UPPER_DEFAULTS, EnsembleConfig, check_upper
from agents.upper.policies import ACTION_MASK, CANDIDATES, MultiInputPolicy, SwarmQPolicy, masked_random_actions
from agents.upper.truncation import TruncationConfig
from agents.upper.world_model import (
    OBS_BOUND,
    UpperModel,
    UpperTransitionModel,
    sanitize_imagined_step,
    upper_model_inputs,
)

__all__ = ["OBS_BOUND", "IMVEDQN", "UpperModel", "UpperTransitionModel", "masked_random_actions", "upper_model_inputs"]

SelfIMVEDQN = TypeVar("SelfIMVEDQN", bound="IMVEDQN")


class IMVEDQN(DQN):
    """Size-free double DQN with IMVE for the upper layer of UQ-HRL.

    Paper: "Hierarchical Reinforcement Learning for Swarm Confrontation with High Uncertainty"
    (eqs. 5-6, 16-28). Defaults: :data:`~agents.upper.hyperparameters.UPPER_DEFAULTS` (Table I where it
    speaks: Adam, lr 1e-4, gamma 0.95, zeta 1e-2, batch 120). Parameters as :class:`stable_baselines3.DQN`
    (``tau`` is zeta, applied every ``target_update_interval`` = 1 step), plus:

    :param loss: ``"mse"`` (eq. 5) or ``"huber"``.
    :param use_ensemble: build the probabilistic ensemble and add the IMVE loss (eqs. 26-27).
    :param ensemble_kwargs: fields of :class:`~agents.upper.hyperparameters.EnsembleConfig`, all kept and saved.
    :param truncation_kwargs: fields of :class:`~agents.upper.truncation.TruncationConfig` (eqs. 21, 23, 28).
    :param imve_coef: weight of the IMVE loss beside the TD loss (``imve_form="added"``).
    :param imve_form: ``"added"`` (default, ours): the TD loss of eq. 5 on the real transition
        plus ``imve_coef`` times eq. 26; ``"paper"``: eq. 26 replaces eq. 5 once IMVE runs (its
        n = 0 term is the real pair, with the model's N-step target), the paper's "the loss
        function in (5) is improved as follows". Measured: docs/notebook/2026-12-20-imve-loss-form.md.
    :param ensemble_gradient_steps: ensemble NLL steps per ``train`` call (0: trained elsewhere,
        e.g. by a callback calling :meth:`train_ensemble`).
    :param ensemble_batch_size: replay transitions per ensemble step.
    :param imve_starts: ensemble updates before the IMVE loss is switched on.
    :param anchor_coef: weight of the large-margin anchor towards a reference network's greedy
        allocation (:func:`~agents.upper.anchor.large_margin_loss`; 0: none). The reference is set
        with :meth:`set_anchor` (ITM: the pre-trained upper layer) and is not saved with the model.
    :param anchor_margin: its margin m.
    :param n_threads: torch's threads while :meth:`learn` runs, the caller's count restored after it
        (default 1, as the command line; None: leave torch alone). Why: :mod:`agents.common.threads`.
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        "SwarmQPolicy": SwarmQPolicy,
        "MultiInputPolicy": MultiInputPolicy,
    }
    policy: SwarmQPolicy
    upper_model: UpperModel | None
    n_threads: int | None = 1       # models saved before n_threads existed

    def __init__(
        self,
        policy: str | type[SwarmQPolicy],
        env: GymEnv | str,
        learning_rate: float | Schedule = UPPER_DEFAULTS.learning_rate,
        buffer_size: int = UPPER_DEFAULTS.buffer_size,
        learning_starts: int = UPPER_DEFAULTS.learning_starts,
        batch_size: int = UPPER_DEFAULTS.batch_size,
        tau: float = UPPER_DEFAULTS.tau,
        gamma: float = UPPER_DEFAULTS.gamma,
        train_freq: int | tuple[int, str] = UPPER_DEFAULTS.train_freq,
        gradient_steps: int = UPPER_DEFAULTS.gradient_steps,
        replay_buffer_class: type[ReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        optimize_memory_usage: bool = False,
        n_steps: int = UPPER_DEFAULTS.n_steps,
        target_update_interval: int = UPPER_DEFAULTS.target_update_interval,
        exploration_fraction: float = UPPER_DEFAULTS.exploration_fraction,
        exploration_initial_eps: float = UPPER_DEFAULTS.exploration_initial_eps,
        exploration_final_eps: float = UPPER_DEFAULTS.exploration_final_eps,
        max_grad_norm: float = UPPER_DEFAULTS.max_grad_norm,
        loss: str = UPPER_DEFAULTS.loss,
        use_ensemble: bool = False,
        ensemble_kwargs: dict[str, Any] | None = None,
        truncation_kwargs: dict[str, Any] | None = None,
        imve_coef: float = UPPER_DEFAULTS.imve_coef,
        imve_form: str = UPPER_DEFAULTS.imve_form,
        ensemble_gradient_steps: int = UPPER_DEFAULTS.ensemble_gradient_steps,
        ensemble_batch_size: int = UPPER_DEFAULTS.ensemble_batch_size,
        imve_starts: int = UPPER_DEFAULTS.imve_starts,
        anchor_coef: float = UPPER_DEFAULTS.anchor_coef,
        anchor_margin: float = UPPER_DEFAULTS.anchor_margin,
        n_threads: int | None = UPPER_DEFAULTS.n_threads,
        stats_window_size: int = UPPER_DEFAULTS.stats_window_size,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ) -> None:
        check_upper(loss, imve_form, imve_coef, ensemble_gradient_steps, imve_starts, anchor_coef, anchor_margin)
        self.n_threads = check_threads(n_threads)
        self.loss = loss
        self.use_ensemble = bool(use_ensemble)
        self.ensemble_kwargs = EnsembleConfig.from_kwargs(ensemble_kwargs, "IMVEDQN.ensemble_kwargs").kwargs()
        self.truncation_kwargs = dict(truncation_kwargs or {})
        self.imve_coef = float(imve_coef)
        self.imve_form = imve_form
        self.anchor_coef, self.anchor_margin = float(anchor_coef), float(anchor_margin)
        self.anchor_net: th.nn.Module | None = None
        self.ensemble_gradient_steps = int(ensemble_gradient_steps)
        self.ensemble_batch_size = int(ensemble_batch_size)
        self.imve_starts = int(imve_starts)
        self.ensemble_updates = 0
        self.upper_model = None
        super().__init__(
            policy, env, learning_rate=learning_rate, buffer_size=buffer_size, learning_starts=learning_starts,
            batch_size=batch_size, tau=tau, gamma=gamma, train_freq=train_freq, gradient_steps=gradient_steps,
            replay_buffer_class=replay_buffer_class, replay_buffer_kwargs=replay_buffer_kwargs,
            optimize_memory_usage=optimize_memory_usage, n_steps=n_steps,
            target_update_interval=target_update_interval, exploration_fraction=exploration_fraction,
            exploration_initial_eps=exploration_initial_eps, exploration_final_eps=exploration_final_eps,
            max_grad_norm=max_grad_norm, stats_window_size=stats_window_size, tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs, verbose=verbose, seed=seed, device=device, _init_setup_model=False,
        )
        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        if not isinstance(self.observation_space, spaces.Dict) or CANDIDATES not in self.observation_space.spaces:
            raise ValueError(f"IMVEDQN needs a Dict(candidates, action_mask) observation space, "
                             f"got {self.observation_space}")
        with warnings.catch_warnings():
            if self.target_update_interval == 1:       # one soft update per vector step is the intended one
                warnings.filterwarnings("ignore", "The number of environments used is greater than the target")
            super()._setup_model()
        self.truncation = TruncationConfig(**self.truncation_kwargs)
        if self.use_ensemble:
            n_features = self.observation_space[CANDIDATES].shape[1]
            self.upper_model = UpperTransitionModel(n_features, device=self.device, **self.ensemble_kwargs)
        else:
            self.upper_model = None

    #: called with (observations, actions) after each action choice in ``learn`` and before the
    #: env steps (not saved); :class:`~agents.upper.callbacks.EnsembleCallback` sets H there
    action_hook: Callable[[dict[str, np.ndarray], np.ndarray], None] | None = None

    @property
    def ensemble(self) -> ProbabilisticEnsemble | None:
        """The probabilistic ensemble M_phi (None for plain double DQN)."""
        return self.upper_model.ensemble if isinstance(self.upper_model, UpperTransitionModel) else None

    # --- masked acting ---------------------------------------------------------------------------
    def predict(self, observation: dict[str, np.ndarray], state: tuple[np.ndarray, ...] | None = None,
                episode_start: np.ndarray | None = None, deterministic: bool = False,
                ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """Masked epsilon-greedy: exploration draws uniformly among the valid candidates."""
        if not deterministic and np.random.rand() < self.exploration_rate:  # noqa: NPY002 (SB3's seeding)
            vectorized = self.policy.is_vectorized_observation(observation)
            mask = np.asarray(observation[ACTION_MASK])
            action = masked_random_actions(mask if vectorized else mask[None])
            return (action if vectorized else action[0]), state
        return self.policy.predict(observation, state, episode_start, deterministic)

    def _sample_action(self, learning_starts: int, action_noise: Any = None, n_envs: int = 1
                       ) -> tuple[np.ndarray, np.ndarray]:
        if self.num_timesteps < learning_starts:
            action = masked_random_actions(np.asarray(self._last_obs[ACTION_MASK]))  # type: ignore[index]
            buffer_action = action
        else:
            action, buffer_action = super()._sample_action(learning_starts, action_noise, n_envs)
        if self.action_hook is not None:       # e.g. EnsembleCallback: H from V-hat at the executed pair
            self.action_hook(self._last_obs, action)
        return action, buffer_action

    def _store_transition(self, replay_buffer: ReplayBuffer, buffer_action: np.ndarray,
                          new_obs: np.ndarray | dict[str, np.ndarray], reward: np.ndarray, dones: np.ndarray,
                          infos: list[dict[str, Any]]) -> None:
        check_finite(f"IMVEDQN: the environment's step {self.num_timesteps}", observation=new_obs, reward=reward)
        super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)
        if isinstance(self.upper_model, UpperTransitionModel):
            self._fold_stored(replay_buffer)

    def _fold_stored(self, rb: ReplayBuffer) -> None:
        """Fold the transitions just stored (one per env) into the ensemble's normalisation."""
        pos = (rb.pos - 1) % rb.buffer_size
        t = lambda x: th.as_tensor(np.asarray(x), device=self.device)  # noqa: E731
        obs = {k: t(v[pos]) for k, v in rb.observations.items()}      # type: ignore[union-attr]
        nxt = {k: t(v[pos]) for k, v in rb.next_observations.items()}  # type: ignore[union-attr]
        dones = rb.dones[pos] * (1 - rb.timeouts[pos])                 # as sampled: time-outs bootstrap
        self.upper_model.fold(obs, t(rb.actions[pos]).reshape(-1), nxt, t(rb.rewards[pos]), t(dones))

    # --- losses ----------------------------------------------------------------------------------
    def _value(self, obs: PyTorchObs) -> th.Tensor:
        """Double-DQN bootstrap value: target network at the online network's masked argmax (B,);
        0 where no candidate is valid."""
        q_online, mask = self.q_net.q_values(obs)
        best = q_online.argmax(dim=1, keepdim=True)
        q_t = self.q_net_target(obs).gather(1, best).squeeze(1)
        return th.where(mask.any(1), q_t, th.zeros_like(q_t))

    def _regression(self, pred: th.Tensor, target: th.Tensor) -> th.Tensor:
        if self.loss == "mse":
            return (pred - target) ** 2
        return F.smooth_l1_loss(pred, target, reduction="none")

    @th.no_grad()
    def imve_rollout(self, obs: PyTorchObs, actions: th.Tensor) -> dict[str, th.Tensor]:
        """Imagined rollout and targets of eq. 27 from real states (no gradient).

        Step n = 0 is the real pair (s_t, a_t); later actions are the online network's masked
        argmax on the imagined states. With ``N = N(s_t, a_t)`` (eq. 23) per sample,
        ``y_n = sum_{i=n}^{N-1} gamma^{i-n} r_hat_i + gamma^{N-n} V(s_hat_N)``, cut at a predicted
        terminal, where ``V`` is the double-DQN bootstrap value. ``gamma`` is the discount of one
        decision in the TD target (:meth:`imagined_discount`), so that both targets agree.

        :return: dict of ``states (Nmax, B, J, F)``, ``actions (Nmax, B)``, ``targets (Nmax, B)``,
            ``weights (Nmax, B)`` (w-hat of eq. 28), ``valid (Nmax, B)`` and ``horizon (B,)``.
        """
        assert self.upper_model is not None
        cand, mask = obs[CANDIDATES].float(), obs[ACTION_MASK].float()
        a = actions.reshape(-1).long()
        n_max = self.truncation.n_max
        states, acts, rewards, dones, weights = [cand], [a], [], [], []
        horizon: th.Tensor | None = None
        poisoned = th.zeros(a.shape[0], dtype=th.bool, device=cand.device)
        for n in range(n_max):
            nxt, r, d, v = self.upper_model.step(states[n], mask, acts[n])
            nxt, r, d, v, bad = sanitize_imagined_step(states[n], nxt, r, d, v)   # a NaN model never reaches Q
            poisoned |= bad
            if horizon is None:
                horizon = self.truncation.n(v)                           # eq. 23 at the real pair
            weights.append(self.truncation.w(v).float())                 # eq. 28 at (s_hat_n, a_hat_n)
            rewards.append(r.float())
            dones.append(d.float())
            states.append(nxt)
            acts.append(self.q_net(self._obs(nxt, mask)).argmax(dim=1))
        assert horizon is not None
        values = [self._value(self._obs(s, mask)) for s in states[1:]]   # V(s_hat_{n+1}), n = 0..Nmax-1
        targets = [th.zeros_like(rewards[0]) for _ in range(n_max)]
        after = th.zeros_like(rewards[0])
        gamma = self.imagined_discount()
        for n in range(n_max - 1, -1, -1):                               # backward over the (short) horizon
            boot = th.where(horizon == n + 1, values[n], after)
            targets[n] = rewards[n] + gamma * (1.0 - dones[n]) * boot
            after = targets[n]
        alive = th.cumprod(th.stack([th.ones_like(dones[0]), *[1.0 - d for d in dones[:-1]]]), dim=0)
        steps = th.arange(n_max, device=cand.device)[:, None]
        valid = ((steps < horizon[None]).float() * alive) * (~poisoned).float()[None]
        self.imve_skipped = getattr(self, "imve_skipped", 0) + int(poisoned.sum())
        return {"states": th.stack(states[:n_max]), "actions": th.stack(acts[:n_max]), "targets": th.stack(targets),
                "weights": th.stack(weights), "valid": valid, "horizon": horizon}

    def imagined_discount(self) -> float:
        """The discount of one imagined decision (IMVE under semi-MDP discounting): gamma, or, when
        the replay buffer is the semi-MDP one of ``option_discount="option"`` (1 inside a round,
        gamma^(k / h_ref) after an option of k steps), the geometric mean of its stored discounts
        (:meth:`~agents.upper.buffers.OptionDictReplayBuffer.decision_discount`): the one
        per-decision discount whose product over the stored decisions equals the TD targets'. The
        world model does not predict where a round ends, so IMVE discounts every imagined decision
        alike (docs/differences.md)."""
        per_decision = getattr(self.replay_buffer, "decision_discount", None)
        return self.gamma if per_decision is None else float(per_decision())

    @staticmethod
    def _obs(candidates: th.Tensor, mask: th.Tensor) -> dict[str, th.Tensor]:
        return {CANDIDATES: candidates, ACTION_MASK: mask}

    def imve_loss(self, obs: PyTorchObs, actions: th.Tensor) -> tuple[th.Tensor, dict[str, th.Tensor]]:
        """Eq. 26: ``mean_b sum_{n < N} w-hat_n (Q(s_hat_n, a_hat_n) - y_n)^2``."""
        roll = self.imve_rollout(obs, actions)
        n_max, b = roll["actions"].shape
        mask = obs[ACTION_MASK].float()
        states = roll["states"].reshape(n_max * b, *roll["states"].shape[2:])
        q = self.q_net(self._obs(states, mask.repeat(n_max, 1)))
        q = q.gather(1, roll["actions"].reshape(-1, 1)).reshape(n_max, b)
        per = self._regression(q, roll["targets"]) * roll["weights"] * roll["valid"]
        return per.sum(0).mean(), roll

    def train_ensemble(self, gradient_steps: int, batch_size: int | None = None) -> float:
        """Fit the ensemble on replay transitions (eq. 18); returns the mean NLL (nan if no ensemble)."""
        if not isinstance(self.upper_model, UpperTransitionModel) or gradient_steps <= 0:
            return float("nan")
        nlls = []
        for _ in range(gradient_steps):
            d = self.replay_buffer.sample(batch_size or self.ensemble_batch_size, env=self._vec_normalize_env)
            nlls.append(self.upper_model.train_step(d.observations, d.actions, d.next_observations,
                                                    d.rewards, d.dones))
        self.ensemble_updates += gradient_steps
        return float(np.mean(nlls))

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        if self.ensemble_gradient_steps > 0 and isinstance(self.upper_model, UpperTransitionModel):
            self.logger.record("train/ensemble_nll", self.train_ensemble(self.ensemble_gradient_steps))
        use_imve = self.upper_model is not None and self.imve_coef > 0 and self.ensemble_updates >= self.imve_starts
        td_losses, imve_losses, horizons, weights, anchor_losses = [], [], [], [], []
        for _ in range(gradient_steps):
            replay_data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)  # type: ignore[union-attr]
            # n-step / semi-MDP buffers give per-sample discounts (gamma^k), else gamma
            discounts = replay_data.discounts if replay_data.discounts is not None else self.gamma
            with th.no_grad():
                next_v = self._value(replay_data.next_observations).reshape(-1, 1)       # double DQN
                target_q = replay_data.rewards + (1 - replay_data.dones) * discounts * next_v
            current_q = self.q_net(replay_data.observations).gather(1, replay_data.actions.long())
            td_loss = self._regression(current_q, target_q).mean()                        # eq. 5
            loss = td_loss
            td_losses.append(td_loss.item())
            if use_imve:
                imve, roll = self.imve_loss(replay_data.observations, replay_data.actions)   # eqs. 26-27
                loss = imve if self.imve_form == "paper" else loss + self.imve_coef * imve
                imve_losses.append(imve.item())
                horizons.append(roll["horizon"].float().mean().item())
                weights.append((roll["weights"] * roll["valid"]).sum().item() / max(roll["valid"].sum().item(), 1.0))
            if self.anchor_net is not None and self.anchor_coef > 0:
                with th.no_grad():
                    ref = self.anchor_net(replay_data.observations).argmax(dim=1)
                q_all, valid = self.q_net.q_values(replay_data.observations)
                anchor = large_margin_loss(q_all, valid, ref, self.anchor_margin)
                loss = loss + self.anchor_coef * anchor
                anchor_losses.append(anchor.item())
            check_finite("IMVEDQN.train", td_loss=td_loss, loss=loss)
            self.policy.optimizer.zero_grad()
            loss.backward()
            th.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
            self.policy.optimizer.step()
        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/td_loss", np.mean(td_losses))
        if imve_losses and self.imve_form == "paper":
            total = float(np.mean(imve_losses))
        else:
            total = np.mean(td_losses) + (self.imve_coef * np.mean(imve_losses) if imve_losses else 0.0)
        self.logger.record("train/loss", total)
        if anchor_losses:
            self.logger.record("train/anchor_loss", np.mean(anchor_losses))
        if imve_losses:
            self.logger.record("train/imve_skipped", getattr(self, "imve_skipped", 0))
            self.logger.record("train/imve_loss", np.mean(imve_losses))
            self.logger.record("train/imve_N", np.mean(horizons))
            self.logger.record("train/imve_w", np.mean(weights))

    def learn(self: SelfIMVEDQN, total_timesteps: int, callback: MaybeCallback = None, log_interval: int = 4,
              tb_log_name: str = "IMVEDQN", reset_num_timesteps: bool = True, progress_bar: bool = False,
              ) -> SelfIMVEDQN:
        with torch_threads(self.n_threads):
            return super().learn(total_timesteps=total_timesteps, callback=callback, log_interval=log_interval,
                                 tb_log_name=tb_log_name, reset_num_timesteps=reset_num_timesteps,
                                 progress_bar=progress_bar)

    def set_anchor(self, reference: th.nn.Module | None) -> None:
        """Anchor the allocation to ``reference``'s greedy actions (a frozen copy is kept; None: off)."""
        if reference is None:
            self.anchor_net = None
            return
        self.anchor_net = copy.deepcopy(reference).to(self.device)
        self.anchor_net.requires_grad_(False)
        self.anchor_net.eval()

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "upper_model", "truncation", "action_hook", "anchor_net"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, other = super()._get_torch_save_params()
        if isinstance(self.upper_model, UpperTransitionModel):
            state_dicts = [*state_dicts, "upper_model", "upper_model.ensemble.optimizer"]
        return state_dicts, other

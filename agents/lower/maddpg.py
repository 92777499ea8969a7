"""MADDPG as a Stable-Baselines3 off-policy algorithm (paper Sec. IV-B, eqs. 14-15).

Multi-Agent DDPG (Lowe et al., 2017, https://arxiv.org/abs/1706.02275), the lower layer of
UQ-HRL: decentralised actors ``pi_beta^i(z^i)`` trained against centralised critics
``Q_theta^i(z, a)`` that see every agent's observation and action.
"""

from __future__ import annotations

from collections import deque
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise, VectorizedActionNoise
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import safe_mean
from torch.nn import functional as F

from agents.common.memory import retain_freed_memory
from agents.common.numerics import check_finite
from agents.common.threads import check_threads, torch_threads
from agents.lower.buffers import MultiAgentReplayBuffer, MultiAgentReplayBufferSamples
from agents.lower.nn import clip_grad_norm_per_group, masked_agent_mean, polyak_update
from agents.lower.policies import CentralCritic, MADDPGPolicy, MlpPolicy, MultiAgentActor
from swarm_gym.validation import check_int, check_number

SelfMADDPG = TypeVar("SelfMADDPG", bound="MADDPG")


class MADDPG(OffPolicyAlgorithm):
    """Multi-Agent Deep Deterministic Policy Gradient with centralised critics.

    Paper: https://arxiv.org/abs/1706.02275 (MADDPG); UQ-HRL Sec. IV-B uses it for path planning.
    The environment has one Box observation (I, obs_dim) and one Box action (I, act_dim) in
    [-1, 1]; each agent's reward R^i comes from ``info["agent_rewards"]`` and its activity from
    ``info["agent_active"]`` (see :class:`~agents.lower.buffers.MultiAgentReplayBuffer`).

    Critic loss (eq. 14), per agent i over the agents in play at the start of the step:
    ``L^i = E[(Q^i(z, a) - y^i)^2]``, ``y^i = R^i + gamma (1 - d) m'^i Q'^i(z', mu'(z'))``, where
    d is 1 only for terminations (not time-limit truncations) and m'^i is 0 once agent i has been
    frozen by a capture. Actor loss (eq. 15): ``L^i = -E[Q^i(z, a_1, .., mu^i(z^i), .., a_I)]``.
    Targets track the online networks with polyak factor ``tau`` (zeta of Table I). Exploration:
    Gaussian noise whose std decays linearly from ``noise_std`` to ``noise_std_final`` over the
    first ``noise_decay_fraction`` of the run.

    Table I (lower layer) gives the defaults: lr 1e-3, gamma 0.99, zeta = tau 0.01, batch 1256,
    Adam.

    :param policy: the policy model (``"MlpPolicy"`` or a :class:`MADDPGPolicy` subclass).
    :param env: the environment (a VecEnv, or a Gymnasium env / id wrapped in a DummyVecEnv).
    :param learning_rate: learning rate of actors and critics, constant or a schedule.
    :param buffer_size: replay buffer size (transitions per env).
    :param learning_starts: transitions collected with uniform random actions before learning.
    :param batch_size: minibatch size ||D|| of each gradient step.
    :param tau: polyak factor zeta of the target networks.
    :param gamma: discount factor.
    :param train_freq: update the model every ``train_freq`` steps (int or (n, "step"/"episode")).
    :param gradient_steps: gradient steps per update (-1: as many as env steps collected).
    :param action_noise: optional SB3 action noise replacing the decaying Gaussian noise; its
        samples must have shape (n_agents, act_dim) (rl-zoo's ``action_space.shape[0]`` noise is
        rejected).
    :param noise_std: initial std of the Gaussian exploration noise (scaled actions).
    :param noise_std_final: final std of the exploration noise.
    :param noise_decay_fraction: fraction of ``total_timesteps`` over which the std decays.
    :param max_grad_norm: gradient-norm clipping of actors and critics (None: no clipping).
    :param policy_delay: update the actors and targets every ``policy_delay`` critic updates.
    :param actor_warmup_updates: critic updates before the first actor update (lets the critics
        fit a warm-started actor before its gradient is trusted; 0: from the start).
    :param anchor_policy: optional scripted policy ``obs (B, I, D) -> action (B, I, 2)`` (numpy)
        the actors are regularised towards (ours, TD3+BC style, Fujimoto & Gu 2021): the actor loss
        becomes ``-anchor_weight * Q / mean|Q| + ||f(mu(z)) - f(anchor(z))||^2`` with f the critic's
        action features. None (default): the paper's eq. 15 alone.
    :param anchor_weight: alpha of the anchored actor loss.
    :param reward_scale: factor on the per-agent rewards R^i in the critic targets (ours; 1: the
        paper's eq. 14). Eq. 13 rewards are about -5 per pursuer-step on V10, so Q is about -500 at
        gamma 0.99; a scale like 0.05 brings Q to the order of 10, which the critics fit with
        Adam at lr 1e-3. The greedy actions (eq. 15) do not depend on a positive scale.
    :param correction_penalty: weight of ``mean(c^2)`` added to the actor loss for the
        ``"residual"`` and ``"intercept"`` action heads (c the bounded correction to straight-line
        pursuit or to the interception teacher; ours): a correction must earn its keep in Q. 0: none.
    :param retain_memory: keep freed memory in the process (glibc's malloc thresholds, see
        :func:`agents.common.memory.retain_freed_memory`; process-wide, once: at construction,
        or for a loaded model at its first :meth:`train` call, never in ``load()``): each update allocates
        dozens of megabyte-sized activations, which otherwise fault their pages in again on every
        update (docs/performance.md). False leaves the allocator as it is.
    :param n_threads: torch's threads while :meth:`learn` runs, the caller's count restored after it
        (default 1, as the command line; None: leave torch alone). Why: :mod:`agents.common.threads`.
    :param replay_buffer_class: replay buffer class (default :class:`MultiAgentReplayBuffer`).
    :param replay_buffer_kwargs: keyword arguments of the replay buffer.
    :param policy_kwargs: keyword arguments of the policy (``net_arch``, ``share_actor``, ...).
    :param stats_window_size: window of the rollout statistics.
    :param tensorboard_log: TensorBoard log folder (None: no logging).
    :param verbose: 0 silent, 1 info, 2 debug.
    :param seed: seed of the pseudo random generators.
    :param device: torch device.
    :param _init_setup_model: build the networks at construction.
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": MlpPolicy}
    policy: MADDPGPolicy
    actor: MultiAgentActor
    actor_target: MultiAgentActor
    critic: CentralCritic
    critic_target: CentralCritic
    replay_buffer: MultiAgentReplayBuffer
    n_threads: int | None = 1       # models saved before n_threads existed

    def __init__(
        self,
        policy: str | type[MADDPGPolicy],
        env: GymEnv | str,
        learning_rate: float | Schedule = 1e-3,
        buffer_size: int = 1_000_000,
        learning_starts: int = 1256,
        batch_size: int = 1256,
        tau: float = 0.01,
        gamma: float = 0.99,
        train_freq: int | tuple[int, str] = 1,
        gradient_steps: int = 1,
        action_noise: ActionNoise | None = None,
        noise_std: float = 0.3,
        noise_std_final: float = 0.05,
        noise_decay_fraction: float = 0.5,
        max_grad_norm: float | None = 1.0,
        policy_delay: int = 1,
        actor_warmup_updates: int = 0,
        anchor_policy: Any = None,
        anchor_weight: float = 2.5,
        reward_scale: float = 1.0,
        correction_penalty: float = 0.0,
        retain_memory: bool = True,
        n_threads: int | None = 1,
        replay_buffer_class: type[ReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ) -> None:
        check_number("noise_std", noise_std, minimum=0)
        check_number("noise_std_final", noise_std_final, minimum=0)
        if not 0.0 < noise_decay_fraction <= 1.0:
            raise ValueError(f"noise_decay_fraction must lie in (0, 1], got {noise_decay_fraction!r}")
        if not 0.0 < tau <= 1.0:
            raise ValueError(f"tau must lie in (0, 1], got {tau!r}")
        if not 0.0 <= gamma <= 1.0:
            raise ValueError(f"gamma must lie in [0, 1], got {gamma!r}")
        check_int("policy_delay", policy_delay)
        check_int("batch_size", batch_size)               # 0: every update a mean over nothing, loss 0
        check_int("actor_warmup_updates", actor_warmup_updates, minimum=0)
        if max_grad_norm is not None and not max_grad_norm > 0:
            raise ValueError(f"max_grad_norm must be > 0 or None, got {max_grad_norm!r}")
        super().__init__(
            policy,
            env,
            learning_rate,
            buffer_size,
            learning_starts,
            batch_size,
            tau,
            gamma,
            train_freq,
            gradient_steps,
            action_noise=action_noise,
            replay_buffer_class=replay_buffer_class,
            replay_buffer_kwargs=replay_buffer_kwargs,
            policy_kwargs=policy_kwargs,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            device=device,
            seed=seed,
            sde_support=False,
            supported_action_spaces=(spaces.Box,),
            support_multi_env=True,
        )
        self.noise_std = noise_std
        self.noise_std_final = noise_std_final
        self.noise_decay_fraction = noise_decay_fraction
        self.max_grad_norm = max_grad_norm
        self.policy_delay = policy_delay
        self.actor_warmup_updates = actor_warmup_updates
        if anchor_policy is not None and not callable(anchor_policy):
            raise ValueError(f"anchor_policy must be callable obs -> action, got {type(anchor_policy).__name__}")
        if not anchor_weight > 0:
            raise ValueError(f"anchor_weight must be > 0, got {anchor_weight!r}")
        self.anchor_policy = anchor_policy
        self.anchor_weight = anchor_weight
        if not (np.isfinite(reward_scale) and reward_scale > 0):
            raise ValueError(f"reward_scale must be a finite number > 0, got {reward_scale!r}")
        self.reward_scale = float(reward_scale)
        self.correction_penalty = check_number("correction_penalty", correction_penalty, minimum=0)
        self.retain_memory = bool(retain_memory)
        self.n_threads = check_threads(n_threads)
        self._n_critic_updates = 0
        if _init_setup_model:
            if self.retain_memory:  # before the replay buffer is allocated; load() skips this
                retain_freed_memory()
            self._setup_model()

    # ----------------------------------------------------------------------------------------
    def _setup_model(self) -> None:
        obs_space, act_space = self.observation_space, self.action_space
        if not isinstance(obs_space, spaces.Box) or len(obs_space.shape) != 2:
            raise ValueError(f"MADDPG needs a Box observation of shape (n_agents, obs_dim), got {obs_space}")
        if (not isinstance(act_space, spaces.Box) or len(act_space.shape) != 2
                or act_space.shape[0] != obs_space.shape[0]):
            raise ValueError(f"MADDPG needs a Box action of shape (n_agents, act_dim) matching the observation's "
                             f"n_agents {obs_space.shape[0]}, got {act_space}")
        if self.replay_buffer_class is None:
            self.replay_buffer_class = MultiAgentReplayBuffer
        super()._setup_model()
        self._create_aliases()
        self._check_action_noise()
        self._agent_reward_buffer: deque[float] = deque(maxlen=self._stats_window_size * 100)
        self._ep_captures_buffer: deque[float] = deque(maxlen=self._stats_window_size)
        self._ep_collisions_buffer: deque[float] = deque(maxlen=self._stats_window_size)

    def _create_aliases(self) -> None:
        self.actor = self.policy.actor
        self.actor_target = self.policy.actor_target
        self.critic = self.policy.critic
        self.critic_target = self.policy.critic_target

    def _check_action_noise(self) -> None:
        noise = self.action_noise
        if noise is None:
            return
        base = noise.noises[0] if isinstance(noise, VectorizedActionNoise) else noise
        shape = np.shape(base())
        base.reset()
        if shape != self.action_space.shape:
            raise ValueError(
                f"action_noise samples have shape {shape}, the action space needs {self.action_space.shape} "
                "(rl-zoo builds noise from action_space.shape[0]; pass noise_std instead, or noise with "
                "mean=np.zeros(action_space.shape))")

    def current_noise_std(self) -> float:
        """The exploration std now: linear decay over ``noise_decay_fraction`` of the run."""
        progress = 1.0 - self._current_progress_remaining
        frac = min(1.0, progress / self.noise_decay_fraction)
        return float(self.noise_std + frac * (self.noise_std_final - self.noise_std))

    def _sample_action(self, learning_starts: int, action_noise: ActionNoise | None = None,
                       n_envs: int = 1) -> tuple[np.ndarray, np.ndarray]:
        if self.num_timesteps < learning_starts:
            scaled = np.array([self.action_space.sample() for _ in range(n_envs)], dtype=np.float32)
        else:
            assert self._last_obs is not None
            act, _ = self.predict(self._last_obs, deterministic=False)
            scaled = self.policy.scale_action(act)
            if action_noise is not None:
                scaled = scaled + action_noise()
            else:
                scaled = scaled + self.current_noise_std() * np.random.standard_normal(scaled.shape)  # noqa: NPY002
            scaled = np.clip(scaled, -1.0, 1.0).astype(np.float32)
        return self.policy.unscale_action(scaled), scaled

    # ----------------------------------------------------------------------------------------
    def _setup_learn(self, total_timesteps: int, callback: MaybeCallback = None, reset_num_timesteps: bool = True,
                     tb_log_name: str = "run", progress_bar: bool = False) -> Any:
        last_obs = self._last_obs
        out = super()._setup_learn(total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar)
        if self._last_obs is not last_obs and self.replay_buffer is not None:
            self.replay_buffer.reset_active()  # the envs were reset: every agent is in play again
        return out

    def _update_info_buffer(self, infos: list[dict[str, Any]], dones: np.ndarray | None = None) -> None:
        super()._update_info_buffer(infos, dones)
        for k, info in enumerate(infos):  # loop over envs
            if "agent_rewards" in info:
                self._agent_reward_buffer.append(float(np.mean(info["agent_rewards"])))
            if dones is not None and dones[k]:
                if "captures" in info:
                    self._ep_captures_buffer.append(float(info["captures"]))
                if "collisions" in info:
                    self._ep_collisions_buffer.append(float(info["collisions"]))

    def dump_logs(self) -> None:
        if self._agent_reward_buffer:
            self.logger.record("rollout/agent_reward_mean", safe_mean(list(self._agent_reward_buffer)))
        if self._ep_captures_buffer:
            self.logger.record("rollout/ep_captures_mean", safe_mean(list(self._ep_captures_buffer)))
        if self._ep_collisions_buffer:
            self.logger.record("rollout/ep_collisions_mean", safe_mean(list(self._ep_collisions_buffer)))
        self.logger.record("rollout/noise_std", self.current_noise_std())
        super().dump_logs()

    # ----------------------------------------------------------------------------------------
    def critic_targets(self, data: MultiAgentReplayBufferSamples) -> th.Tensor:
        """y^i of eq. 14 for every agent, (B, I): no bootstrap after a termination or a capture
        (rewards times ``reward_scale``). n-step samples (``data.discounts`` set, see
        :class:`~agents.lower.buffers.MultiAgentReplayBuffer`) bootstrap with their own factor
        ``gamma^m`` (0 without bootstrap) instead of gamma."""
        with th.no_grad():
            next_actions = self.actor_target(data.next_observations, dtype=self.critic.compute_dtype)
            next_q = self.critic_target(data.next_observations, next_actions)
            if data.discounts is not None:
                return self.reward_scale * data.agent_rewards + data.discounts * next_q
            not_done = (1.0 - data.dones) * data.next_active                  # (B, 1) * (B, I)
            return self.reward_scale * data.agent_rewards + self.gamma * not_done * next_q

    def _actor_loss(self, data: MultiAgentReplayBufferSamples, first: th.Tensor) -> th.Tensor:
        """Eq. 15 for every agent: agent i's own action from its actor, the others' from the batch.

        :param first: the batch's first-layer critic pre-activations (I, H, B), detached.
        :return: the actor loss summed over agents (anchor and correction penalty included).
        """
        mask = data.active
        raw = self.actor.raw(data.observations, dtype=self.critic.compute_dtype)
        own = self.actor.head(data.observations, raw)
        self.critic.requires_grad_(False)  # the actor loss needs no critic weight gradients
        try:
            q_own = self.critic.q_own_action(data.observations, data.actions, own, base=first)
        finally:
            self.critic.requires_grad_(True)
        if self.anchor_policy is None:
            actor_loss = -masked_agent_mean(q_own, mask)
        else:
            anchor = th.as_tensor(np.asarray(self.anchor_policy(data.observations.cpu().numpy())),
                                  dtype=th.float32, device=self.device)
            feat = self.critic._features
            dev = ((feat(own, data.observations) - feat(anchor, data.observations)) ** 2).sum(-1)
            scale = self.anchor_weight / q_own.detach().abs().mean().clamp(min=1e-6)
            actor_loss = masked_agent_mean(-scale * q_own + dev, mask)
        if self.correction_penalty > 0 and self.actor.action_head in ("residual", "intercept"):
            penalty = (th.tanh(raw) ** 2).sum(-1)
            actor_loss = actor_loss + self.correction_penalty * masked_agent_mean(penalty, mask)
        return actor_loss

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        """Gradient steps of eqs. 14-15 for every agent at once.

        Each step computes the critic loss (eq. 14) and, every ``policy_delay`` steps, the actor
        loss (eq. 15) on the same critics, those before this step's update (simultaneous updates:
        the actor loss reuses the batch's first-layer pre-activations, see
        :meth:`CentralCritic.q_own_action`), then clips every agent's (or actor group's) gradient
        norm to ``max_grad_norm`` on its own, as a per-agent loop does, and steps both optimizers.
        """
        if getattr(self, "retain_memory", True):  # models saved before the flag existed: the default
            retain_freed_memory()
        self.policy.set_training_mode(True)
        self._update_learning_rate([self.actor.optimizer, self.critic.optimizer])
        actor_losses, critic_losses = [], []
        for _ in range(gradient_steps):
            data: MultiAgentReplayBufferSamples = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            mask = data.active
            # eq. 14: every critic at once (stacked weights)
            target = self.critic_targets(data)
            first = self.critic._first(data.observations, data.actions)   # (I, H, B) pre-activations
            q = self.critic._rest(first)
            critic_loss = masked_agent_mean(F.mse_loss(q, target, reduction="none"), mask)
            check_finite("MADDPG.train", critic_loss=critic_loss)
            self._n_critic_updates += 1
            actor_step = self._n_critic_updates % self.policy_delay == 0
            actor_due = actor_step and self._n_critic_updates > self.actor_warmup_updates
            if actor_step:
                actor_loss = self._actor_loss(data, first.detach())
                check_finite("MADDPG.train", actor_loss=actor_loss)
            loss = critic_loss + actor_loss if actor_due else critic_loss
            self.critic.optimizer.zero_grad()
            if actor_due:
                self.actor.optimizer.zero_grad()
            loss.backward()  # the two graphs share no parameters: one backward gives both gradients
            if self.max_grad_norm is not None:
                clip_grad_norm_per_group(self.critic.parameters(), self.max_grad_norm)
            self.critic.optimizer.step()
            critic_losses.append(critic_loss.item() / self.critic.n_agents)
            if actor_step:
                if actor_due:
                    if self.max_grad_norm is not None:
                        clip_grad_norm_per_group(self.actor.parameters(), self.max_grad_norm)
                    self.actor.optimizer.step()
                    polyak_update(self.actor.parameters(), self.actor_target.parameters(), self.tau)
                actor_losses.append(actor_loss.item() / self.critic.n_agents)
                polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)

        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/critic_loss", float(np.mean(critic_losses)))
        if actor_losses:
            self.logger.record("train/actor_loss", float(np.mean(actor_losses)))
        self.logger.record("train/noise_std", self.current_noise_std())

    def _store_transition(self, replay_buffer: Any, buffer_action: np.ndarray, new_obs: Any, reward: np.ndarray,
                          dones: np.ndarray, infos: list[dict[str, Any]]) -> None:
        check_finite(f"MADDPG: the environment's step {self.num_timesteps}", observation=new_obs, reward=reward)
        super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)

    def learn(
        self: SelfMADDPG,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "MADDPG",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfMADDPG:
        with torch_threads(self.n_threads):
            return super().learn(total_timesteps=total_timesteps, callback=callback, log_interval=log_interval,
                                 tb_log_name=tb_log_name, reset_num_timesteps=reset_num_timesteps,
                                 progress_bar=progress_bar)

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "actor", "critic", "actor_target", "critic_target",
                "_agent_reward_buffer", "_ep_captures_buffer", "_ep_collisions_buffer"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        return ["policy", "actor.optimizer", "critic.optimizer"], []

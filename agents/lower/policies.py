"""Actors and centralised critics of MADDPG (paper Sec. IV-B, eqs. 14-15), batched over agents.

Every network is a stack of :class:`StackedLinear` layers: the weights of all agents (or of all
parameter-sharing groups) live in one ``(G, in, out)`` tensor and a layer is one batched matmul
(``torch.baddbmm`` on slot-major ``(G, B, in)`` activations; the critics' first layer, whose input
every critic shares, is one plain matmul), so neither acting nor the update loops over agents.

Actors (``pi_beta^i(z^i)``, eq. 15) see only their own observation row and can be shared:

- ``share_actor="per_agent"``: one actor per pursuer, as the paper describes (size-specific);
- ``share_actor="level"``: one actor per ability level (pursuer i has level ``i % n_ability_levels``,
  ``ScenarioConfig.pursuer_levels``), so rho_c and v_max are implied by the actor a pursuer uses;
- ``share_actor="all"``: one actor for every pursuer; pair it with ``ability_obs=True``
  observations (I, 18) so rho_c and v_max are visible to it.

Default ``"level"``: as good as per-agent actors in our measurement
(docs/notebook/2026-12-13-defaults-measured.md), size-free,
5 actors instead of I, and rho_c and v_max stay implicit in the actor a pursuer uses, so the
observation stays eq. 7's (I, 16).

The two shared modes are size-free: a model trained on V20 acts on V35 (:meth:`MADDPGPolicy.predict`
accepts any number of agent rows). Critics ``Q_theta^i(z, a)`` (eq. 14) are centralised: critic i
sees all observations and all actions; there is one per agent and they are size-specific (they
are needed only in training).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from torch import nn

from agents.common.sharing import SHARE_MODES, actor_groups, n_actor_groups
from agents.lower.heads import (
    CRITIC_FEATURES,
    check_head,
    intercept_action,
    polar_action,
    polar_features,
    relative_polar_features,
    residual_action,
)
from agents.lower.nn import TRAIN_DTYPES, ScalarHead, StackedLinear, activate, resolve_train_dtype
from swarm_gym.validation import check_int


class MultiAgentActor(nn.Module):
    """Deterministic actors pi_beta^i(z^i) in [-1, 1] (eq. 15), one weight set per group.

    :param obs_dim: columns of one observation row.
    :param act_dim: columns of one action row.
    :param net_arch: hidden layer sizes.
    :param n_groups: number of distinct actors.
    :param groups: (I,) group of each agent of the training swarm.
    :param activation_fn: hidden activation.
    :param action_head: ``"tanh"`` (every column squashed by tanh), ``"polar"`` (see
        :func:`polar_action`; act_dim must be 2), ``"residual"`` (see :func:`residual_action`;
        act_dim must be 2, the last layer starts at zero so the initial actor is straight-line pursuit)
        or ``"intercept"`` (see :func:`intercept_action`: the same around the interception teacher,
        which is then the initial actor).
    :param residual_scale: (speed_scale, heading_scale) of the residual and intercept heads.
    :param teacher: the interception teacher's parameters (plain floats) of the intercept head.
    """

    def __init__(self, obs_dim: int, act_dim: int, net_arch: list[int], n_groups: int, groups: np.ndarray,
                 activation_fn: type[nn.Module] = nn.ReLU, action_head: str = "tanh",
                 residual_scale: tuple[float, float] = (1.0, 0.5), teacher: dict[str, float] | None = None) -> None:
        super().__init__()
        self.action_head = action_head
        self.residual_scale = (float(residual_scale[0]), float(residual_scale[1]))
        self.teacher = None if teacher is None else {k: float(v) for k, v in teacher.items()}
        sizes = [obs_dim, *net_arch, act_dim + (1 if action_head == "polar" else 0)]
        self.layers = nn.ModuleList(StackedLinear(n_groups, a, b) for a, b in zip(sizes[:-1], sizes[1:], strict=True))
        if action_head in ("residual", "intercept"):
            with th.no_grad():  # zero correction: the initial actor is straight-line pursuit or the teacher
                self.layers[-1].weight.zero_()
                self.layers[-1].bias.zero_()
        self.activation = activation_fn()
        self.register_buffer("groups", th.as_tensor(np.asarray(groups), dtype=th.long))
        self.n_groups = n_groups
        self.optimizer: th.optim.Optimizer

    def raw(self, obs: th.Tensor, groups: th.Tensor | None = None, dtype: th.dtype | None = None) -> th.Tensor:
        """The last layer's outputs before the head, (B, N, out), float32.

        :param dtype: matmul dtype (None: float32; MADDPG's update passes its ``train_dtype``)."""
        if groups is None:
            groups = None if self.n_groups == self.groups.numel() else self.groups
        if dtype not in (None, th.float32):
            obs = obs.to(dtype)  # cast, then transpose the smaller tensor (a transposing cast is slower)
        x = obs.permute(1, 2, 0).contiguous()        # (N, D, B): feature-major, one baddbmm per layer
        for k, layer in enumerate(self.layers):
            x = layer.forward_t(x, groups)
            if k < len(self.layers) - 1:
                x = activate(self.activation, x)
        return x.permute(2, 0, 1).float()

    def head(self, obs: th.Tensor, x: th.Tensor) -> th.Tensor:
        """Actions in [-1, 1] from the last layer's outputs ``x`` (see ``action_head``)."""
        if self.action_head == "polar":
            return polar_action(x)
        if self.action_head == "residual":
            return residual_action(obs, th.tanh(x), *self.residual_scale)
        if self.action_head == "intercept":
            assert self.teacher is not None
            return intercept_action(obs, th.tanh(x), self.teacher, *self.residual_scale)
        return th.tanh(x)

    def forward(self, obs: th.Tensor, groups: th.Tensor | None = None, dtype: th.dtype | None = None) -> th.Tensor:
        """:param obs: (B, N, obs_dim). :param groups: (N,) or None (the training swarm's).
        :param dtype: matmul dtype (None: float32)."""
        return self.head(obs, self.raw(obs, groups, dtype))


class CentralCritic(nn.Module):
    """Centralised critics Q_theta^i(z, a_1..a_I), one per agent (eq. 14), output (B, I).

    Critic i's input is every observation and every action, flattened: ``[z_1..z_I, a_1..a_I]``.

    :param n_agents: I.
    :param obs_dim: columns of one observation row.
    :param act_dim: columns of one action row.
    :param net_arch: hidden layer sizes.
    :param activation_fn: hidden activation.
    :param action_features: ``"raw"``, ``"polar"`` (:func:`polar_features`, act_dim must be 2) or
        ``"relative"`` (:func:`relative_polar_features`, act_dim 2, obs_dim >= 4).
    :param compute_dtype: dtype of the matmuls of every layer but the last (``th.bfloat16``:
        mixed precision, see :func:`resolve_train_dtype`); weights, gradients, the Q outputs and
        the losses stay float32.
    """

    def __init__(self, n_agents: int, obs_dim: int, act_dim: int, net_arch: list[int],
                 activation_fn: type[nn.Module] = nn.ReLU, action_features: str = "raw",
                 compute_dtype: th.dtype = th.float32) -> None:
        super().__init__()
        self.compute_dtype = compute_dtype
        if not net_arch:
            raise ValueError("net_arch of the critic needs at least one hidden layer")
        self.action_features = action_features
        self.n_agents, self.obs_dim = n_agents, obs_dim
        self.act_dim = act_dim + (0 if action_features == "raw" else 1)     # feature columns per agent
        in_dim = n_agents * (obs_dim + self.act_dim)
        sizes = [in_dim, *net_arch, 1]
        self.layers = nn.ModuleList(StackedLinear(n_agents, a, b) for a, b in zip(sizes[:-1], sizes[1:], strict=True))
        self.activation = activation_fn()
        self.optimizer: th.optim.Optimizer

    def _features(self, actions: th.Tensor, obs: th.Tensor) -> th.Tensor:
        if self.action_features == "polar":
            return polar_features(actions)
        if self.action_features == "relative":
            return relative_polar_features(actions, obs)
        return actions

    def _first(self, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """First-layer pre-activations of every critic, feature-major (I, H, B).

        Every critic sees the same joint input x, so the I first layers are one matmul,
        ``[W_1 b_1 .. W_I b_I]^T [x 1]^T`` (I*H, X+1) @ (X+1, B) (the biases ride along as a column
        of ones, so no full-size bias copy is made)."""
        cd = self.compute_dtype
        z, f = obs.flatten(1), self._features(actions, obs).flatten(1)
        x = obs.new_empty((obs.shape[0], z.shape[1] + f.shape[1] + 1), dtype=cd)  # cast while copying in
        x[:, : z.shape[1]].copy_(z)
        x[:, z.shape[1]: -1].copy_(f)
        x[:, -1] = 1.0
        first = self.layers[0]
        n, x_dim, h = first.weight.shape
        w = th.cat([first.weight.transpose(1, 2).to(cd), first.bias.unsqueeze(-1).to(cd)], dim=2)
        return th.mm(w.reshape(n * h, x_dim + 1), x.t()).view(n, h, -1)

    def _rest(self, h: th.Tensor) -> th.Tensor:
        """:param h: (I, H, B) first-layer pre-activations (compute dtype). :return: (B, I), float32
        (the last layer's output is float32, see :class:`ScalarHead`)."""
        *hidden, last = self.layers[1:]
        for layer in hidden:
            h = layer.forward_t(activate(self.activation, h))
        h = activate(self.activation, h)
        if h.dtype == th.float32:
            return last.forward_t(h).squeeze(1).t()
        return ScalarHead.apply(h, last.weight, last.bias).squeeze(1).t()

    def forward(self, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """:param obs: (B, I, D). :param actions: (B, I, A). :return: Q^i for every i, (B, I)."""
        return self._rest(self._first(obs, actions))

    def q_own_action(self, obs: th.Tensor, actions: th.Tensor, own: th.Tensor,
                     base: th.Tensor | None = None) -> th.Tensor:
        """Q^i(z, a_1, .., own_i, .., a_I) for every i at once (the actor loss, eq. 15).

        Agent i's slot of critic i takes ``own[:, i]`` (differentiable); the other agents' actions
        stay those of the batch. The first layer is linear in the actions, so this is the batch
        pre-activation plus ``(f(own_i) - f(a_i)) W_i,i`` with W_i,i critic i's weights on slot i and
        f the action features.

        :param base: the batch's first-layer pre-activations ``_first(obs, actions)``, (I, H, B),
            detached, when the caller has them already (computed here otherwise).
        """
        n, d, a = self.n_agents, self.obs_dim, self.act_dim
        if base is None:
            with th.no_grad():
                base = self._first(obs, actions)                                # (I, H, B)
        w_act = self.layers[0].weight[:, n * d:, :].reshape(n, n, a, -1)         # (critic, slot, A, H)
        idx = th.arange(n, device=obs.device)
        w_own = w_act[idx, idx]                                                  # (I, A, H)
        delta = (self._features(own, obs) - self._features(actions, obs)).permute(1, 2, 0)  # (I, A, B)
        cd = self.compute_dtype
        return self._rest(th.baddbmm(base, w_own.transpose(1, 2).to(cd), delta.to(cd)))


class MADDPGPolicy(BasePolicy):
    """Actors and centralised critics of MADDPG, with target copies.

    :param observation_space: Box (I, obs_dim).
    :param action_space: Box (I, act_dim) with bounds [-1, 1].
    :param lr_schedule: learning-rate schedule (constant lr 1e-3 in Table I).
    :param net_arch: hidden sizes, a list (both) or ``dict(pi=[...], qf=[...])``.
    :param activation_fn: hidden activation.
    :param share_actor: ``"per_agent"``, ``"level"`` or ``"all"`` (see the module docstring).
    :param n_ability_levels: number of ability levels for ``share_actor="level"``.
    :param action_head: ``"tanh"``, ``"polar"`` (for eq. 8's (|v|, psi) actions: the actor outputs
        a direction vector and the critics see (a0, cos psi, sin psi); see :func:`polar_action`) or
        ``"residual"`` (ours: straight-line pursuit plus a bounded learned correction that starts at
        zero, see :func:`residual_action`; critics as for ``"polar"``) or ``"intercept"`` (ours: the
        route-interception teacher's action plus the same bounded correction, starting at zero, so
        that the actor starts as the teacher; see :func:`intercept_action`; needs obs_dim >= 12).
    :param residual_scale: (speed_scale, heading_scale) of the residual and intercept heads: a
        positive speed correction lowers a0 by up to ``speed_scale`` (1: down to half speed, 2: to
        a stop; a negative one stays at full speed) and the heading turns by up to
        ``heading_scale * pi``.
    :param teacher: the intercept head's :class:`~agents.lower.teachers.InterceptPursuit`
        parameters, a dict of plain floats (:meth:`InterceptPursuit.params`, e.g. of
        ``InterceptPursuit.for_scenario(config)``); None: the teacher's defaults. Only for that head.
    :param critic_features: the critics' action features, ``"raw"``, ``"polar"`` or ``"relative"``
        (headings relative to the bearing of the allocated target, :func:`relative_polar_features`);
        None (default): ``"raw"`` for the tanh head, ``"polar"`` otherwise.
    :param train_dtype: matmul dtype of MADDPG's update (critics, and the actors inside the update),
        ``"auto"`` (default), ``"float32"`` or ``"bfloat16"`` (see :func:`resolve_train_dtype`);
        acting is always float32.
    :param optimizer_class: optimizer (Adam, Table I).
    :param optimizer_kwargs: extra optimizer arguments.
    """

    actor: MultiAgentActor
    actor_target: MultiAgentActor
    critic: CentralCritic
    critic_target: CentralCritic

    def __init__(
        self,
        observation_space: spaces.Box,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        share_actor: str = "level",
        n_ability_levels: int = 5,
        action_head: str = "tanh",
        residual_scale: tuple[float, float] = (1.0, 0.5),
        teacher: dict[str, float] | None = None,
        train_dtype: str = "auto",
        critic_features: str | None = None,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
    ) -> None:
        if not isinstance(observation_space, spaces.Box) or len(observation_space.shape) != 2:
            raise ValueError(f"observation_space must be a Box of shape (n_agents, obs_dim), got {observation_space}")
        if not isinstance(action_space, spaces.Box) or len(action_space.shape) != 2:
            raise ValueError(f"action_space must be a Box of shape (n_agents, act_dim), got {action_space}")
        if observation_space.shape[0] != action_space.shape[0]:
            raise ValueError(f"observation_space {observation_space.shape} and action_space {action_space.shape} "
                             "disagree on n_agents")
        if share_actor not in SHARE_MODES:
            raise ValueError(f"share_actor must be one of {SHARE_MODES}, got {share_actor!r}")
        check_int("n_ability_levels", n_ability_levels)
        teacher_params = check_head(action_head, observation_space.shape, action_space.shape, teacher)
        if train_dtype not in TRAIN_DTYPES:
            raise ValueError(f"train_dtype must be one of {TRAIN_DTYPES}, got {train_dtype!r}")
        if critic_features not in (None, *CRITIC_FEATURES):
            raise ValueError(f"critic_features must be None or one of {CRITIC_FEATURES}, got {critic_features!r}")
        if critic_features in ("polar", "relative") and action_space.shape[1] != 2:
            raise ValueError(f"critic_features={critic_features!r} needs (n_agents, 2) actions, "
                             f"got {action_space.shape}")
        rs = tuple(float(x) for x in residual_scale)
        if len(rs) != 2 or not all(np.isfinite(x) and x > 0 for x in rs):
            raise ValueError(f"residual_scale must be two finite numbers > 0, got {residual_scale!r}")
        super().__init__(observation_space, action_space, optimizer_class=optimizer_class,
                         optimizer_kwargs=optimizer_kwargs, squash_output=True, normalize_images=False)
        if net_arch is None:
            net_arch = [64, 64]
        if isinstance(net_arch, dict):
            actor_arch, critic_arch = list(net_arch["pi"]), list(net_arch["qf"])
        else:
            actor_arch, critic_arch = list(net_arch), list(net_arch)
        for size in (*actor_arch, *critic_arch):          # a width of 0 trains nothing, a negative one fails in torch
            check_int("net_arch: a hidden-layer size", size)
        self.net_arch = net_arch
        self.activation_fn = activation_fn
        self.share_actor = share_actor
        self.n_ability_levels = n_ability_levels
        self.action_head = action_head
        self.residual_scale = rs
        self.teacher = teacher_params
        self.train_dtype = train_dtype
        self.critic_features = critic_features
        self.n_agents, self.obs_dim = (int(x) for x in observation_space.shape)
        self.act_dim = int(action_space.shape[1])
        self._actor_arch, self._critic_arch = actor_arch, critic_arch
        self._build(lr_schedule)

    # ----------------------------------------------------------------------------------------
    def groups_for(self, n_agents: int) -> np.ndarray:
        """The actor group of each of ``n_agents`` pursuers (any swarm size in the shared modes)."""
        return actor_groups(self.share_actor, n_agents, self.n_ability_levels, self.n_agents)

    def _n_groups(self) -> int:
        return n_actor_groups(self.share_actor, self.n_agents, self.n_ability_levels)

    def _make_actor(self) -> MultiAgentActor:
        return MultiAgentActor(self.obs_dim, self.act_dim, self._actor_arch, self._n_groups(),
                               self.groups_for(self.n_agents), self.activation_fn, self.action_head,
                               self.residual_scale, self.teacher).to(self.device)

    def _make_critic(self) -> CentralCritic:
        features = self.critic_features or ("raw" if self.action_head == "tanh" else "polar")
        return CentralCritic(self.n_agents, self.obs_dim, self.act_dim, self._critic_arch, self.activation_fn,
                             features, resolve_train_dtype(self.train_dtype, self.device)).to(self.device)

    def _optimizer_kwargs(self) -> dict[str, Any]:
        """``optimizer_kwargs``, with Adam's fused kernel where the user did not choose (the same update
        rule, faster on a CPU, where the foreach kernel's launches cost more than the maths)."""
        kwargs = dict(self.optimizer_kwargs)
        if self.optimizer_class in (th.optim.Adam, th.optim.AdamW) and not {"fused", "foreach"} & kwargs.keys():
            kwargs["fused"] = True
        return kwargs

    def _build(self, lr_schedule: Schedule) -> None:
        self.actor = self._make_actor()
        self.actor_target = self._make_actor()
        self.actor_target.load_state_dict(self.actor.state_dict())
        self.actor.optimizer = self.optimizer_class(self.actor.parameters(), lr=lr_schedule(1),  # type: ignore[call-arg]
                                                    **self._optimizer_kwargs())
        self.critic = self._make_critic()
        self.critic_target = self._make_critic()
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.critic.optimizer = self.optimizer_class(self.critic.parameters(), lr=lr_schedule(1),  # type: ignore[call-arg]
                                                     **self._optimizer_kwargs())
        self.actor_target.train(False)
        self.critic_target.train(False)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(dict(net_arch=self.net_arch, activation_fn=self.activation_fn, share_actor=self.share_actor,
                         n_ability_levels=self.n_ability_levels, action_head=self.action_head,
                         residual_scale=self.residual_scale, teacher=self.teacher, train_dtype=self.train_dtype,
                         critic_features=self.critic_features,
                         optimizer_class=self.optimizer_class,
                         optimizer_kwargs=self.optimizer_kwargs, lr_schedule=self._dummy_schedule))
        return data

    def forward(self, observation: th.Tensor, deterministic: bool = False) -> th.Tensor:
        return self._predict(observation, deterministic=deterministic)

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        # deterministic policy: exploration noise is added by the algorithm
        return self.actor(observation.reshape(-1, self.n_agents, self.obs_dim))  # type: ignore[union-attr]

    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """SB3's ``predict`` for (I, D) or (n, I, D) observations; in the shared modes also for a
        swarm of another size, (I', D) or (n, I', D) (then actions have shape (I', act_dim))."""
        obs = observation
        if isinstance(obs, np.ndarray) and obs.ndim in (2, 3) and obs.shape[-1] == self.obs_dim \
                and obs.shape[-2] != self.n_agents:
            n = obs.shape[-2]
            groups = th.as_tensor(self.groups_for(n), device=self.device)
            if not np.all(np.isfinite(obs)):
                raise ValueError("observation contains NaN or inf")
            self.set_training_mode(False)
            with th.no_grad():
                x = th.as_tensor(obs.reshape(-1, n, self.obs_dim), dtype=th.float32, device=self.device)
                act = self.actor(x, groups).cpu().numpy()
            return (act if obs.ndim == 3 else act[0]), state
        if isinstance(obs, np.ndarray) and obs.shape[-2:] != self.observation_space.shape:
            raise ValueError(f"observation must have shape {self.observation_space.shape} or (n, "
                             f"{', '.join(map(str, self.observation_space.shape))}), got {obs.shape}")
        return super().predict(observation, state, episode_start, deterministic)

    def set_training_mode(self, mode: bool) -> None:
        self.actor.train(mode)
        self.critic.train(mode)
        self.training = mode


MlpPolicy = MADDPGPolicy

"""Size-free Q policy of the upper layer (paper IV-A, "forward inference structure" of [luo2021learning]).

The observation of SwarmAlloc-v0 is ``Dict(candidates=(J, F), action_mask=(J,))``: one feature row
per candidate evader. :class:`SwarmQNetwork` scores every row with the same weights,

    h_k = phi(row_k),   c = [masked mean_k h_k, masked max_k h_k],   Q(s, a=k) = psi([h_k, c]),

so the pooled context ``c`` lets a row see the rest of the swarm while the parameter count does
not depend on J: one network serves V10, V20 and V35. Invalid (captured, arrived or padded)
candidates get Q = -inf, so greedy actions never pick them.

SB3's ``BasePolicy.obs_to_tensor`` / ``is_vectorized_observation`` check an observation's shape
against ``observation_space`` (fixed J at training time); :class:`SwarmQPolicy` overrides both to
accept any number of candidate rows with the right feature width (F), which is what lets a model
trained on V10 ``predict`` on V20/V35 observations.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from torch import nn
from torch.nn import functional as F

CANDIDATES = "candidates"
ACTION_MASK = "action_mask"


def _mlp(sizes: list[int], activation_fn: type[nn.Module], last_activation: bool) -> nn.Sequential:
    layers: list[nn.Module] = []
    for k in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[k], sizes[k + 1]))
        if k < len(sizes) - 2 or last_activation:
            layers.append(activation_fn())
    return nn.Sequential(*layers)


def masked_pool(h: th.Tensor, mask: th.Tensor) -> th.Tensor:
    """Masked mean and max over candidate rows: h (B, J, d), mask (B, J) bool -> (B, 2d).
    A world without valid rows gets zeros."""
    m = mask.unsqueeze(-1)
    count = m.sum(1).clamp(min=1).to(h.dtype)
    mean = (h * m.to(h.dtype)).sum(1) / count
    mx = h.masked_fill(~m, -th.inf).max(1).values
    mx = th.where(th.isfinite(mx), mx, th.zeros_like(mx))
    return th.cat([mean, mx], dim=-1)


def check_swarm_space(observation_space: spaces.Space) -> int:
    """Feature width F of a SwarmAlloc-style Dict space, else ValueError."""
    if not isinstance(observation_space, spaces.Dict) or set(observation_space.spaces) != {CANDIDATES, ACTION_MASK}:
        raise ValueError(f"observation_space must be Dict(candidates, action_mask), got {observation_space}")
    cand = observation_space[CANDIDATES]
    if not isinstance(cand, spaces.Box) or len(cand.shape) != 2:
        raise ValueError(f"observation_space['candidates'] must be a (J, F) Box, got {cand}")
    return int(cand.shape[1])


class SwarmQNetwork(BasePolicy):
    """Per-candidate Q-network with shared weights and a pooled context (size-free).

    :param observation_space: Dict(candidates=(J, F), action_mask=(J,)).
    :param action_space: Discrete(J).
    :param net_arch: hidden widths; the row encoder phi uses all of them, the scorer psi one
        hidden layer of the last width.
    :param activation_fn: activation.
    :param pooling: ``"meanmax"`` (pooled context, default) or ``"none"`` (rows scored alone).
    """

    def __init__(self, observation_space: spaces.Dict, action_space: spaces.Discrete, net_arch: list[int],
                 activation_fn: type[nn.Module] = nn.ReLU, pooling: str = "meanmax",
                 normalize_images: bool = False) -> None:
        super().__init__(observation_space, action_space, features_extractor=None, normalize_images=normalize_images)
        if pooling not in ("meanmax", "none"):
            raise ValueError(f"pooling must be 'meanmax' or 'none', got {pooling!r}")
        if not net_arch:
            raise ValueError("net_arch must have at least one hidden layer")
        self.n_features = check_swarm_space(observation_space)
        self.net_arch, self.activation_fn, self.pooling = list(net_arch), activation_fn, pooling
        d = self.net_arch[-1]
        self.encoder = _mlp([self.n_features, *self.net_arch], activation_fn, last_activation=True)
        ctx = 2 * d if pooling == "meanmax" else 0
        self.scorer = _mlp([d + ctx, d, 1], activation_fn, last_activation=False)

    def q_values(self, obs: PyTorchObs) -> tuple[th.Tensor, th.Tensor]:
        """(Q (B, J) with -inf on invalid candidates, valid mask (B, J) bool).

        The scorer's first layer runs in two parts, ``W [h_k, c] = W_h h_k + W_c c``: the context
        term once per world (B, d), broadcast over its J rows, instead of copying c to every row
        and multiplying the (B, J, 3d) concatenation by W. Same weights, the same Q up to float
        rounding (bench/reference/concat_qnet.py), a third of that layer's work
        (docs/performance.md, "Torch threads")."""
        x = obs[CANDIDATES].float()
        mask = obs[ACTION_MASK] > 0.5
        h = self.encoder(x)
        if self.pooling == "meanmax":
            first, d = self.scorer[0], h.shape[-1]
            ctx = F.linear(masked_pool(h, mask), first.weight[:, d:])                  # (B, d)
            z = F.linear(h, first.weight[:, :d], first.bias) + ctx.unsqueeze(1)       # (B, J, d)
            q = self.scorer[1:](z).squeeze(-1)
        else:
            q = self.scorer(h).squeeze(-1)
        return q.masked_fill(~mask, -th.inf), mask

    def forward(self, obs: PyTorchObs) -> th.Tensor:
        return self.q_values(obs)[0]

    def _predict(self, observation: PyTorchObs, deterministic: bool = True) -> th.Tensor:
        return self(observation).argmax(dim=1).reshape(-1)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(net_arch=self.net_arch, activation_fn=self.activation_fn, pooling=self.pooling)
        return data


class SwarmQPolicy(BasePolicy):
    """Policy of :class:`~agents.upper.IMVEDQN`: online and target :class:`SwarmQNetwork`.

    Mirrors SB3's ``DQNPolicy`` (``q_net``, ``q_net_target``, one optimizer) and accepts
    observations with any number of candidate rows (see the module docstring).

    :param observation_space: Dict(candidates=(J, F), action_mask=(J,)).
    :param action_space: Discrete(J).
    :param lr_schedule: learning-rate schedule.
    :param net_arch: hidden widths (default [64, 64]).
    :param activation_fn: activation.
    :param pooling: ``"meanmax"`` or ``"none"``.
    :param optimizer_class: optimizer (Adam, Table I).
    :param optimizer_kwargs: its extra keyword arguments.
    """

    q_net: SwarmQNetwork
    q_net_target: SwarmQNetwork

    def __init__(self, observation_space: spaces.Dict, action_space: spaces.Discrete, lr_schedule: Schedule,
                 net_arch: list[int] | None = None, activation_fn: type[nn.Module] = nn.ReLU, pooling: str = "meanmax",
                 normalize_images: bool = False, optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
                 optimizer_kwargs: dict[str, Any] | None = None) -> None:
        super().__init__(observation_space, action_space, optimizer_class=optimizer_class,
                         optimizer_kwargs=optimizer_kwargs, normalize_images=normalize_images)
        self.n_features = check_swarm_space(observation_space)
        self.net_arch = [64, 64] if net_arch is None else list(net_arch)
        self.activation_fn, self.pooling = activation_fn, pooling
        self.net_args = dict(observation_space=observation_space, action_space=action_space, net_arch=self.net_arch,
                             activation_fn=activation_fn, pooling=pooling)
        self._build(lr_schedule)

    def _build(self, lr_schedule: Schedule) -> None:
        self.q_net = self.make_q_net()
        self.q_net_target = self.make_q_net()
        self.q_net_target.load_state_dict(self.q_net.state_dict())
        self.q_net_target.set_training_mode(False)
        self.optimizer = self.optimizer_class(self.q_net.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs)

    def make_q_net(self) -> SwarmQNetwork:
        return SwarmQNetwork(**self.net_args).to(self.device)

    def forward(self, obs: PyTorchObs, deterministic: bool = True) -> th.Tensor:
        return self._predict(obs, deterministic=deterministic)

    def _predict(self, obs: PyTorchObs, deterministic: bool = True) -> th.Tensor:
        return self.q_net._predict(obs, deterministic=deterministic)

    def set_training_mode(self, mode: bool) -> None:
        self.q_net.set_training_mode(mode)
        self.training = mode

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(net_arch=self.net_arch, activation_fn=self.activation_fn, pooling=self.pooling,
                    lr_schedule=self._dummy_schedule, optimizer_class=self.optimizer_class,
                    optimizer_kwargs=self.optimizer_kwargs)
        return data

    # --- size-free observation handling (overrides of SB3's shape checks) ----------------------
    def _split(self, observation: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, bool]:
        if not isinstance(observation, dict) or CANDIDATES not in observation or ACTION_MASK not in observation:
            raise ValueError("observation must be a dict with 'candidates' and 'action_mask'")
        cand = np.asarray(observation[CANDIDATES], dtype=np.float32)
        mask = np.asarray(observation[ACTION_MASK])
        if cand.ndim not in (2, 3) or cand.shape[-1] != self.n_features:
            raise ValueError(f"observation['candidates'] must have shape (J, {self.n_features}) or "
                             f"(n, J, {self.n_features}), got {cand.shape}")
        if mask.shape != cand.shape[:-1]:
            raise ValueError(f"observation['action_mask'] must have shape {cand.shape[:-1]}, got {mask.shape}")
        if not np.all(np.isfinite(cand)):
            raise ValueError("observation['candidates'] contains NaN or inf")
        vectorized = cand.ndim == 3
        if not vectorized:
            cand, mask = cand[None], mask[None]
        return cand, mask, vectorized

    def is_vectorized_observation(self, observation: dict[str, np.ndarray]) -> bool:  # type: ignore[override]
        return self._split(observation)[2]

    def obs_to_tensor(self, observation: dict[str, np.ndarray]) -> tuple[PyTorchObs, bool]:  # type: ignore[override]
        cand, mask, vectorized = self._split(observation)
        obs = {CANDIDATES: th.as_tensor(cand, device=self.device),
               ACTION_MASK: th.as_tensor(mask.astype(np.float32), device=self.device)}
        return obs, vectorized


MultiInputPolicy = SwarmQPolicy


def masked_random_actions(mask: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
    """One uniformly random valid action per row of ``mask (n, J)``; a row without any valid action
    gets 0 (only possible on terminal observations). Without ``rng`` numpy's global generator is
    used, which SB3's ``set_random_seed`` seeds (as DQN's own exploration)."""
    m = np.asarray(mask) > 0.5
    if m.ndim != 2:
        raise ValueError(f"action_mask must have shape (n, J), got {m.shape}")
    u = np.where(m, np.random.random(m.shape) if rng is None else rng.random(m.shape), -1.0)  # noqa: NPY002
    return np.argmax(u, axis=1)

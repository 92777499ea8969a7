"""The fallbacks of the lean forwards: the modules' own ``forward`` under ``torch.inference_mode``."""

from __future__ import annotations

from typing import Any

import numpy as np


class TorchQForward:
    """The Q-network's own ``forward`` under ``torch.inference_mode`` (no SB3 wrapper): the fallback
    of :func:`lean_upper` for networks the numpy forward does not know."""

    def __init__(self, q_net: Any) -> None:
        import torch as th

        self.th, self.q_net = th, q_net
        self.device = next(q_net.parameters()).device

    def q_values(self, candidates: np.ndarray, action_mask: np.ndarray) -> np.ndarray:
        th = self.th
        x = np.asarray(candidates, dtype=np.float32)
        if x.ndim != 3 or not np.isfinite(x).all():
            raise ValueError(f"candidates must be finite, shape (n, J, F), got {x.shape}")
        was = self.q_net.training
        self.q_net.train(False)
        try:
            with th.inference_mode():
                obs = {"candidates": th.as_tensor(x, device=self.device),
                       "action_mask": th.as_tensor(np.asarray(action_mask, dtype=np.float32), device=self.device)}
                return self.q_net(obs).cpu().numpy()
        finally:
            self.q_net.train(was)

    def act(self, candidates: np.ndarray, action_mask: np.ndarray, check: bool = True) -> np.ndarray:
        return np.argmax(self.q_values(candidates, action_mask), axis=1)


class TorchActorForward:
    """The actor module's own ``forward(obs, groups)`` under ``torch.inference_mode`` (no SB3
    wrapper): the fallback of :func:`lean_lower`."""

    def __init__(self, actor: Any, groups_for: Any) -> None:
        import torch as th

        self.th, self.actor, self._groups_for = th, actor, groups_for
        self.device = next(actor.parameters()).device
        self._groups: dict[int, Any] = {}

    def __call__(self, obs: np.ndarray, check: bool = True) -> np.ndarray:
        th = self.th
        x = np.asarray(obs, dtype=np.float32)
        single = x.ndim == 2
        if single:
            x = x[None]
        if x.ndim != 3 or not np.isfinite(x).all():
            raise ValueError(f"observation must be finite, shape (n, N, D), got {np.shape(obs)}")
        n = x.shape[1]
        if n not in self._groups:
            self._groups[n] = th.as_tensor(self._groups_for(n), device=self.device)
        was = self.actor.training
        self.actor.train(False)
        try:
            with th.inference_mode():
                out = self.actor(th.as_tensor(x, device=self.device), self._groups[n]).cpu().numpy()
        finally:
            self.actor.train(was)
        return out[0] if single else out


# --------------------------------------------------------------------------------------------

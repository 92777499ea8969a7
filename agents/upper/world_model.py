"""The upper layer's world model M_phi (eq. 16): a size-free probabilistic ensemble over candidate rows.

The upper transition model (:class:`UpperTransitionModel`) is a per-candidate-row
:class:`~agents.upper.ensemble.ProbabilisticEnsemble`, size-free like the Q-network: for every valid
row k of a state s and chosen candidate a, the input is the flat vector
``[row_k, row_a, mean_rows, max_rows, 1{k = a}]`` (4F + 1 numbers, the pooled rows summarising
the whole state) and the target is ``[row_k(s') - row_k(s), r, done]`` (F + 2 numbers). The
imagined next state is ``s + mean delta`` (the mixture mean of eq. 19), its reward and done flag
are read on the chosen row, and V-hat(s, a) (eq. 20) is the mean over the state's valid rows of
the row's normalised mixture variance averaged over outputs. The action mask is carried over
unchanged into imagined states (an allocation round never changes it; captures between rounds
are left to the real data).
"""

from __future__ import annotations

from typing import Any, Protocol

import torch as th
from stable_baselines3.common.type_aliases import PyTorchObs
from torch import nn

from agents.upper.ensemble import ProbabilisticEnsemble
from agents.upper.hyperparameters import EnsembleConfig
from agents.upper.policies import ACTION_MASK, CANDIDATES

OBS_BOUND = 10.0


class UpperModel(Protocol):
    """What the IMVE loss needs from a model of the upper transition (any deterministic or learned one)."""

    def step(self, candidates: th.Tensor, mask: th.Tensor, actions: th.Tensor
             ) -> tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor]:
        """(next candidates (B, J, F), reward (B,), done (B,) float, V-hat (B,)) for the pairs (s, a)."""
        ...


def upper_model_inputs(candidates: th.Tensor, mask: th.Tensor, actions: th.Tensor) -> th.Tensor:
    """Per-row inputs of the upper transition model: (B, J, F), (B, J), (B,) -> (B, J, 4F + 1).

    Row k: ``[row_k, row_a, masked mean of rows, masked max of rows, 1{k = a}]``."""
    b, j, f = candidates.shape
    m = (mask > 0.5).unsqueeze(-1)
    mean = (candidates * m).sum(1) / m.sum(1).clamp(min=1)
    mx = th.where(m, candidates, th.full_like(candidates, -th.inf)).max(1).values
    mx = th.where(th.isfinite(mx), mx, th.zeros_like(mx))
    a = actions.reshape(-1).long()
    row_a = candidates[th.arange(b, device=candidates.device), a]
    chosen = (th.arange(j, device=candidates.device)[None] == a[:, None]).to(candidates.dtype)
    rep = lambda x: x[:, None].expand(-1, j, -1)  # noqa: E731
    return th.cat([candidates, rep(row_a), rep(mean), rep(mx), chosen[..., None]], dim=-1)


class UpperTransitionModel(nn.Module):
    """M_phi of eq. 16 for the upper layer, size-free (see the module docstring).

    :param n_features: F, the width of a candidate row.
    :param device: torch device.
    :param ensemble_kwargs: fields of :class:`~agents.upper.hyperparameters.EnsembleConfig` (the rest
        its defaults, :data:`~agents.upper.hyperparameters.ENSEMBLE_DEFAULTS`).
    """

    def __init__(self, n_features: int, device: th.device | str = "cpu", **ensemble_kwargs: Any) -> None:
        super().__init__()
        self.n_features = int(n_features)
        config = EnsembleConfig.from_kwargs(ensemble_kwargs)
        self.ensemble = ProbabilisticEnsemble(4 * self.n_features + 1, self.n_features + 2, device=device,
                                              **config.kwargs())

    def dataset(self, obs: PyTorchObs, actions: th.Tensor, next_obs: PyTorchObs, rewards: th.Tensor,
                dones: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """(inputs, targets) of the valid rows of a batch of real transitions."""
        cand, mask = obs[CANDIDATES].float(), obs[ACTION_MASK].float()
        x = upper_model_inputs(cand, mask, actions)
        j = cand.shape[1]
        extra = th.stack([rewards.reshape(-1), dones.reshape(-1).float()], dim=-1)[:, None].expand(-1, j, -1)
        y = th.cat([next_obs[CANDIDATES].float() - cand, extra], dim=-1)
        valid = mask > 0.5
        return x[valid], y[valid]

    def fold(self, obs: PyTorchObs, actions: th.Tensor, next_obs: PyTorchObs, rewards: th.Tensor,
             dones: th.Tensor) -> None:
        """Fold newly stored real transitions into the running input/target normalisation, once
        each (IMVEDQN calls it as it stores them; replayed samples are never folded again)."""
        x, y = self.dataset(obs, actions, next_obs, rewards, dones)
        self.ensemble.update_normalizer(x, y)

    def train_step(self, obs: PyTorchObs, actions: th.Tensor, next_obs: PyTorchObs, rewards: th.Tensor,
                   dones: th.Tensor, batch_size: int | None = None) -> float:
        """One bootstrapped NLL step (eq. 18) on a batch of replayed transitions; returns the NLL.
        The normalisation is left as :meth:`fold` set it: counting a replayed sample again would
        weight old data by how often it was drawn, and the scale of V-hat would drift with the
        length of training."""
        x, y = self.dataset(obs, actions, next_obs, rewards, dones)
        return self.ensemble.train_step(x, y, batch_size=batch_size, update_normalizer=False)

    @th.no_grad()
    def _rows(self, candidates: th.Tensor, mask: th.Tensor, actions: th.Tensor
              ) -> tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor]:
        b, j, f = candidates.shape
        x = upper_model_inputs(candidates, mask, actions).reshape(b * j, -1)
        ens = self.ensemble
        mu_b, logvar_b = ens(ens._norm_in(x))
        mean = mu_b.mean(0)
        var = th.clamp((th.exp(logvar_b) + mu_b**2).mean(0) - mean**2, min=0.0)    # eq. 19, normalised
        std = ens._std(ens.out_m2)
        mean = (mean * std + ens.out_mean).reshape(b, j, -1)
        return mean, var.mean(-1).reshape(b, j), mask > 0.5, actions.reshape(-1).long()

    @th.no_grad()
    def uncertainty(self, candidates: th.Tensor, mask: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """V-hat(s, a) of eq. 20, (B,): the mean over valid rows of the per-row V-hat."""
        _, v_rows, valid, _ = self._rows(candidates, mask, actions)
        return (v_rows * valid).sum(1) / valid.sum(1).clamp(min=1)

    @th.no_grad()
    def step(self, candidates: th.Tensor, mask: th.Tensor, actions: th.Tensor
             ) -> tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor]:
        mean, v_rows, valid, a = self._rows(candidates, mask, actions)
        f = self.n_features
        nxt = (candidates + mean[..., :f]).clamp(-OBS_BOUND, OBS_BOUND) * valid.unsqueeze(-1)
        at_a = mean[th.arange(len(a), device=a.device), a]
        v = (v_rows * valid).sum(1) / valid.sum(1).clamp(min=1)
        return nxt, at_a[:, f], (at_a[:, f + 1] > 0.5).float(), v


def sanitize_imagined_step(state: th.Tensor, nxt: th.Tensor, r: th.Tensor, d: th.Tensor, v: th.Tensor
                   ) -> tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor, th.Tensor]:
    """An imagined step with a non-finite next state, reward, done or V-hat (a diverged ensemble)
    made harmless: that sample's state is kept, the step is terminal, V-hat is +inf (N = 1, the
    lowest w-hat of eqs. 23, 28); ``bad`` (B,) marks the samples, whose IMVE terms are then skipped.
    A negative V-hat (a variance below zero by rounding) is clamped to 0."""
    bad = ~(th.isfinite(nxt).flatten(1).all(1) & th.isfinite(r) & th.isfinite(d) & ~th.isnan(v))
    if bool(bad.any()):
        nxt = th.where(bad[:, None, None], state, nxt)
        r, d = th.where(bad, th.zeros_like(r), r), th.where(bad, th.ones_like(d), d)
        v = th.where(bad, th.full_like(v, float("inf")), v)
    return nxt, r, d, th.clamp(v, min=0.0), bad

"""Probabilistic ensemble M_phi of the upper-layer transition (paper IV-B, eqs. 16-20).

B Gaussian MLP members ``m^b(d | x) = N(mu^b(x), sigma^b(x)^2)`` (eq. 17), computed together
as one batched network (weights of shape (B, in, out), as in PETS / MBPO / mbrl-lib), each
trained by the Gaussian negative log-likelihood of eq. 18 on its own bootstrapped minibatch.
The log-variance is soft-bounded between learned ``min_logvar`` / ``max_logvar`` (mbrl-lib's
``GaussianMLP``), with the small penalty on their gap. Inputs and targets are normalised with
running mean/std buffers (part of ``state_dict``, so a saved ensemble predicts the same).

:meth:`ProbabilisticEnsemble.predict` returns the mixture of eq. 19 with the paper's bracket
slip fixed: ``mu = mean_b mu^b``, ``sigma^2 = mean_b (sigma^b^2 + mu^b^2) - mu^2``.
:meth:`ProbabilisticEnsemble.uncertainty` is V-hat of eq. 20 reduced to one number per sample:
the mean over output dimensions of the mixture variance measured in normalised target units
(each target divided by its running std), so that dimensions of different scale weigh alike
and V-hat is dimensionless (``reduce="max"`` or ``"sum"`` are options).

The ensemble itself is generic (``inputs (n, in) -> targets (n, out)``). What the upper layer
feeds it is defined in :mod:`agents.upper.world_model` (:func:`~agents.upper.world_model.upper_model_inputs`).
"""

from __future__ import annotations

import math

import numpy as np
import torch as th
from torch import nn
from torch.nn import functional as F

from agents.upper.hyperparameters import ENSEMBLE_DEFAULTS
from swarm_gym.validation import check_int

ArrayLike = np.ndarray | th.Tensor


class EnsembleLinear(nn.Module):
    """B independent linear layers applied in one batched matmul: (B, n, in) -> (B, n, out)."""

    def __init__(self, n_members: int, in_features: int, out_features: int) -> None:
        super().__init__()
        self.weight = nn.Parameter(th.empty(n_members, in_features, out_features))
        self.bias = nn.Parameter(th.zeros(n_members, 1, out_features))
        bound = 1.0 / math.sqrt(in_features)
        nn.init.uniform_(self.weight, -bound, bound)
        nn.init.uniform_(self.bias, -bound, bound)

    def forward(self, x: th.Tensor) -> th.Tensor:
        return th.baddbmm(self.bias, x, self.weight)


class ProbabilisticEnsemble(nn.Module):
    """Ensemble of B Gaussian MLPs (eqs. 17-20), trained by NLL (eq. 18) on bootstrapped minibatches.
    Defaults: :data:`~agents.upper.hyperparameters.ENSEMBLE_DEFAULTS`, defined once there.

    :param input_dim: size of the flat state-action input.
    :param output_dim: size of the target (next-state summary and reward).
    :param n_members: B, the number of members.
    :param hidden_sizes: hidden layer widths of every member.
    :param activation_fn: hidden activation.
    :param learning_rate: Adam learning rate.
    :param weight_decay: Adam weight decay.
    :param logvar_bounds: initial (min, max) of the learned soft bounds of log sigma^2 (normalised units).
    :param device: torch device.
    """

    def __init__(self, input_dim: int, output_dim: int, n_members: int = ENSEMBLE_DEFAULTS.n_members,
                 hidden_sizes: tuple[int, ...] | list[int] = ENSEMBLE_DEFAULTS.hidden_sizes,
                 activation_fn: type[nn.Module] = nn.SiLU, learning_rate: float = ENSEMBLE_DEFAULTS.learning_rate,
                 weight_decay: float = ENSEMBLE_DEFAULTS.weight_decay,
                 logvar_bounds: tuple[float, float] | list[float] = ENSEMBLE_DEFAULTS.logvar_bounds,
                 device: th.device | str = "cpu") -> None:
        super().__init__()
        self.input_dim, self.output_dim = check_int("input_dim", input_dim), check_int("output_dim", output_dim)
        self.n_members = check_int("n_members", n_members)
        layers: list[nn.Module] = []
        last = self.input_dim
        for h in hidden_sizes:
            layers += [EnsembleLinear(n_members, last, int(h)), activation_fn()]
            last = int(h)
        self.body = nn.Sequential(*layers)
        self.head = EnsembleLinear(n_members, last, 2 * self.output_dim)
        lo, hi = logvar_bounds
        self.min_logvar = nn.Parameter(th.full((1, 1, self.output_dim), float(lo)))
        self.max_logvar = nn.Parameter(th.full((1, 1, self.output_dim), float(hi)))
        # running normalisation statistics (Chan et al.'s parallel update)
        self.register_buffer("count", th.zeros(()))
        self.register_buffer("in_mean", th.zeros(self.input_dim))
        self.register_buffer("in_m2", th.zeros(self.input_dim))
        self.register_buffer("out_mean", th.zeros(self.output_dim))
        self.register_buffer("out_m2", th.zeros(self.output_dim))
        self.to(device)
        self.optimizer = th.optim.Adam(self.parameters(), lr=learning_rate, weight_decay=weight_decay)

    # ---------------------------------------------------------------------------------------
    @property
    def device(self) -> th.device:
        return self.min_logvar.device

    def _tensor(self, x: ArrayLike, dim: int, name: str) -> th.Tensor:
        t = x if isinstance(x, th.Tensor) else th.as_tensor(np.asarray(x), dtype=th.float32)
        t = t.to(self.device, th.float32)
        if t.ndim != 2 or t.shape[1] != dim:
            raise ValueError(f"{name} must have shape (n, {dim}), got {tuple(t.shape)}")
        if not th.isfinite(t).all():
            raise ValueError(f"{name} contains NaN or inf")
        return t

    def _inputs(self, s: ArrayLike, a: ArrayLike | None) -> th.Tensor:
        if a is not None:
            st = s if isinstance(s, th.Tensor) else th.as_tensor(np.asarray(s), dtype=th.float32)
            at = a if isinstance(a, th.Tensor) else th.as_tensor(np.asarray(a), dtype=th.float32)
            st, at = st.to(self.device, th.float32), at.to(self.device, th.float32)
            if st.ndim == 1:
                st = st[:, None]
            if at.ndim == 1:
                at = at[:, None]
            if st.shape[0] != at.shape[0]:
                raise ValueError(f"s and a must have the same number of rows, got {st.shape[0]} and {at.shape[0]}")
            s = th.cat([st, at], dim=1)
        return self._tensor(s, self.input_dim, "inputs")

    def _std(self, m2: th.Tensor) -> th.Tensor:
        return th.sqrt(m2 / th.clamp(self.count, min=1.0)).clamp(min=1e-6)

    @th.no_grad()
    def update_normalizer(self, inputs: ArrayLike, targets: ArrayLike) -> None:
        """Fold a batch into the running mean/std of inputs and targets."""
        x = self._tensor(inputs, self.input_dim, "inputs")
        y = self._tensor(targets, self.output_dim, "targets")
        n_b = float(x.shape[0])
        if n_b == 0:
            return
        n_a = float(self.count)
        tot = n_a + n_b
        for data, mean, m2 in ((x, self.in_mean, self.in_m2), (y, self.out_mean, self.out_m2)):
            b_mean = data.mean(0)
            b_m2 = ((data - b_mean) ** 2).sum(0)
            delta = b_mean - mean
            mean += delta * (n_b / tot)
            m2 += b_m2 + delta**2 * (n_a * n_b / tot)
        self.count.fill_(tot)

    # ---------------------------------------------------------------------------------------
    def forward(self, x_norm: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """Members' normalised (mean, log-variance), each (B, n, out), from normalised inputs (n, in)
        or per-member inputs (B, n, in)."""
        if x_norm.ndim == 2:
            x_norm = x_norm.unsqueeze(0).expand(self.n_members, -1, -1)
        out = self.head(self.body(x_norm))
        mean, logvar = out[..., : self.output_dim], out[..., self.output_dim:]
        # soft bounds of mbrl-lib / PETS
        logvar = self.max_logvar - F.softplus(self.max_logvar - logvar)
        logvar = self.min_logvar + F.softplus(logvar - self.min_logvar)
        return mean, logvar

    def _norm_in(self, x: th.Tensor) -> th.Tensor:
        return (x - self.in_mean) / self._std(self.in_m2)

    def _norm_out(self, y: th.Tensor) -> th.Tensor:
        return (y - self.out_mean) / self._std(self.out_m2)

    def nll(self, inputs: ArrayLike, targets: ArrayLike) -> float:
        """Mean Gaussian NLL of eq. 18 (normalised units, without the constant) over members and samples."""
        x = self._tensor(inputs, self.input_dim, "inputs")
        y = self._tensor(targets, self.output_dim, "targets")
        with th.no_grad():
            mean, logvar = self(self._norm_in(x))
            return float(self._nll(mean, logvar, self._norm_out(y)[None]).mean())

    @staticmethod
    def _nll(mean: th.Tensor, logvar: th.Tensor, y: th.Tensor) -> th.Tensor:
        # eq. 18: log(sigma^2)/2 + (d - mu)^2 / (2 sigma^2), per member (B,)
        return (0.5 * logvar + 0.5 * (y - mean) ** 2 * th.exp(-logvar)).mean(dim=(1, 2))

    def train_step(self, inputs: ArrayLike, targets: ArrayLike, batch_size: int | None = None,
                   update_normalizer: bool = True, generator: th.Generator | None = None) -> float:
        """One Adam step of eq. 18 where each member sees its own bootstrap minibatch (drawn with
        replacement from ``inputs``/``targets``).

        :param batch_size: minibatch size per member (default: all rows).
        :param update_normalizer: fold this data into the running normalisation first.
        :return: the mean NLL of the step (before the update).
        """
        x = self._tensor(inputs, self.input_dim, "inputs")
        y = self._tensor(targets, self.output_dim, "targets")
        if x.shape[0] != y.shape[0]:
            raise ValueError(f"inputs and targets must have the same number of rows, got {x.shape[0]} and {y.shape[0]}")
        if x.shape[0] == 0:
            raise ValueError("inputs must not be empty")
        if update_normalizer:
            self.update_normalizer(x, y)
        n = x.shape[0]
        bs = n if batch_size is None else int(batch_size)
        idx = th.randint(n, (self.n_members, bs), generator=generator).to(self.device)
        xb = self._norm_in(x)[idx]                      # (B, bs, in)
        yb = self._norm_out(y)[idx]
        self.train()
        mean, logvar = self(xb)
        nll = self._nll(mean, logvar, yb).sum()
        loss = nll + 0.01 * (self.max_logvar.sum() - self.min_logvar.sum())
        self.optimizer.zero_grad()
        loss.backward()
        self.optimizer.step()
        return float(nll.item()) / self.n_members

    def fit(self, inputs: ArrayLike, targets: ArrayLike, epochs: int = 50, batch_size: int = 256,
            seed: int | None = None) -> list[float]:
        """Train for ``epochs`` passes over the data (each pass n / batch_size bootstrap steps).

        :return: the mean NLL of each epoch.
        """
        x = self._tensor(inputs, self.input_dim, "inputs")
        y = self._tensor(targets, self.output_dim, "targets")
        self.update_normalizer(x, y)
        gen = th.Generator().manual_seed(seed) if seed is not None else None
        steps = max(1, x.shape[0] // batch_size)
        history = []
        for _ in range(epochs):
            history.append(float(np.mean([self.train_step(x, y, batch_size, False, gen) for _ in range(steps)])))
        return history

    # ---------------------------------------------------------------------------------------
    def member_predict(self, s: ArrayLike, a: ArrayLike | None = None) -> tuple[th.Tensor, th.Tensor]:
        """Every member's (mean, variance) in target units, each (B, n, out)."""
        x = self._inputs(s, a)
        mean, logvar = self(self._norm_in(x))
        std = self._std(self.out_m2)
        return mean * std + self.out_mean, th.exp(logvar) * std**2

    def predict(self, s: ArrayLike, a: ArrayLike | None = None) -> tuple[ArrayLike, ArrayLike]:
        """Mixture mean and variance of eq. 19 (bracket slip fixed), each (n, out), in target units.

        :param s: (n, ds) states, or the full (n, input_dim) inputs when ``a`` is None.
        :param a: optional (n, da) actions, concatenated after ``s``.
        :return: numpy arrays for numpy input, tensors (no grad) for tensor input.
        """
        with th.no_grad():
            mu_b, var_b = self.member_predict(s, a)
            mean = mu_b.mean(0)
            var = (var_b + mu_b**2).mean(0) - mean**2
            var = th.clamp(var, min=0.0)
        if isinstance(s, th.Tensor):
            return mean, var
        return mean.cpu().numpy(), var.cpu().numpy()

    def uncertainty(self, s: ArrayLike, a: ArrayLike | None = None, reduce: str = "mean") -> ArrayLike:
        """V-hat of eq. 20, one number per sample: the mixture variance in normalised target units
        (variance / running target variance) reduced over output dimensions by ``reduce``
        (``"mean"`` default, ``"max"`` or ``"sum"``).

        :return: (n,) numpy array for numpy input, tensor (no grad) for tensor input.
        """
        if reduce not in ("mean", "max", "sum"):
            raise ValueError(f"reduce must be 'mean', 'max' or 'sum', got {reduce!r}")
        with th.no_grad():
            x = self._inputs(s, a)
            mu_b, logvar_b = self(self._norm_in(x))
            mean = mu_b.mean(0)
            var = th.clamp((th.exp(logvar_b) + mu_b**2).mean(0) - mean**2, min=0.0)
            v = {"mean": var.mean(1), "max": var.max(1).values, "sum": var.sum(1)}[reduce]
        return v if isinstance(s, th.Tensor) else v.cpu().numpy()

"""Adaptive truncation of the hierarchical interaction (paper IV-B, eqs. 21, 23, 28).

Small pure functions, vectorized over samples; each maps the ensemble's uncertainty V-hat
(eq. 20, one number per sample, see :meth:`agents.upper.ensemble.ProbabilisticEnsemble.uncertainty`)
to an integer or a weight that decreases as V-hat grows:

- :func:`interaction_step`: H(s, a) = floor(-omega_3 V-hat + H_base), clipped to [H_min, H_max] (eq. 21);
- :func:`imve_horizon`:     N(s, a) = floor(-omega_4 V-hat + N_base), clipped to [1, N_max] (eq. 23);
- :func:`imve_weight`:      w-hat   = -omega_5 V-hat + w-hat_base, clipped to [w-hat_min, 1] (eq. 28;
  the paper's text names the weight omega_4 there, a slip for omega_5).

Accepts numpy arrays or torch tensors (the result has the input's kind); NaN in V-hat is a
``ValueError`` rather than a silent NaN horizon.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch as th

from swarm_gym.constants import H_BASE, H_MAX, H_MIN

Array = np.ndarray | th.Tensor


def _check_finite(v_hat: Array) -> None:
    bad = th.isnan(v_hat).any().item() if isinstance(v_hat, th.Tensor) else np.isnan(np.asarray(v_hat)).any()
    if bad:
        raise ValueError("v_hat contains NaN")


def _floor_clip(x: Array, lo: float, hi: float) -> Array:
    if isinstance(x, th.Tensor):
        return th.clamp(th.floor(x), lo, hi).long()
    return np.clip(np.floor(np.asarray(x, dtype=np.float64)), lo, hi).astype(np.int64)


def _check_bounds(name_lo: str, lo: float, name_hi: str, hi: float) -> None:
    if lo > hi:
        raise ValueError(f"{name_lo}={lo} must not exceed {name_hi}={hi}")


def interaction_step(v_hat: Array, omega3: float = 1.0, h_base: float = H_BASE, h_min: int = H_MIN,
                     h_max: int = H_MAX) -> Array:
    """Eq. 21: the interaction step H(s, a) = floor(-omega_3 V-hat(s, a) + H_base) in [H_min, H_max].

    Defaults: H_base, H_min and H_max of :mod:`swarm_gym.constants` (19 in [13, 19], the trained
    runs' values; the bounds are the paper's fixed-H ablation, Fig. 7).

    :param v_hat: (n,) uncertainty per sample (V-hat >= 0; inf gives H_min).
    :return: (n,) int H.
    """
    _check_bounds("h_min", h_min, "h_max", h_max)
    if h_min < 1:
        raise ValueError(f"h_min must be >= 1, got {h_min}")
    _check_finite(v_hat)
    return _floor_clip(-omega3 * v_hat + h_base, h_min, h_max)


def imve_horizon(v_hat: Array, omega4: float = 1.0, n_base: float = 4.0, n_max: int = 4) -> Array:
    """Eq. 23: the IMVE horizon N(s, a) = floor(-omega_4 V-hat(s, a) + N_base) in [1, N_max].

    :param v_hat: (n,) uncertainty per sample.
    :return: (n,) int N.
    """
    if n_max < 1:
        raise ValueError(f"n_max must be >= 1, got {n_max}")
    _check_finite(v_hat)
    return _floor_clip(-omega4 * v_hat + n_base, 1, n_max)


def imve_weight(v_hat: Array, omega5: float = 1.0, w_base: float = 1.0, w_min: float = 0.1) -> Array:
    """Eq. 28: the IMVE weight w-hat(s-hat, a-hat) = -omega_5 V-hat + w-hat_base in [w-hat_min, 1].

    :param v_hat: (n,) uncertainty of the imagined pairs.
    :return: (n,) float weight.
    """
    if not 0.0 <= w_min <= 1.0:
        raise ValueError(f"w_min must lie in [0, 1], got {w_min}")
    _check_finite(v_hat)
    x = -omega5 * v_hat + w_base
    if isinstance(x, th.Tensor):
        return th.clamp(x, w_min, 1.0)
    return np.clip(np.asarray(x, dtype=np.float64), w_min, 1.0)


@dataclass(frozen=True)
class TruncationConfig:
    """The constants of eqs. 21, 23 and 28 in one place (what IMVEDQN and the callback share)."""

    omega3: float = 1.0
    h_base: float = H_BASE
    h_min: int = H_MIN
    h_max: int = H_MAX
    omega4: float = 1.0
    n_base: float = 4.0
    n_max: int = 4
    omega5: float = 1.0
    w_base: float = 1.0
    w_min: float = 0.1

    def __post_init__(self) -> None:
        _check_bounds("h_min", self.h_min, "h_max", self.h_max)
        if self.h_min < 1 or self.n_max < 1:
            raise ValueError("h_min and n_max must be >= 1")
        if not 0.0 <= self.w_min <= 1.0:
            raise ValueError(f"w_min must lie in [0, 1], got {self.w_min}")

    @classmethod
    def spanning(cls, v_lo: float, v_hi: float, h_min: int, h_max: int, n_max: int = 4,
                 w_min: float = 0.1) -> TruncationConfig:
        """The constants that put eqs. 21, 23 and 28 on a measured scale of V-hat (ours): over
        ``[v_lo, v_hi]`` (e.g. V-hat's 5th and 95th percentiles in cross-training) H falls from
        ``h_max`` to ``h_min``, N from ``n_max`` to 1 and w-hat from 1 to ``w_min``, linearly, as
        the paper's forms are; outside it they stay at their bounds. Constants set without the
        scale leave all three pinned at a bound (w-hat at w_min: IMVE inert;
        docs/notebook/2026-12-21-full-method-v10.md).
        """
        if not (np.isfinite(v_lo) and np.isfinite(v_hi) and 0.0 <= v_lo < v_hi):
            raise ValueError(f"the V-hat scale must satisfy 0 <= v_lo < v_hi, got {v_lo!r}, {v_hi!r}")
        span = v_hi - v_lo
        omega3 = (h_max - h_min) / span
        omega4 = (n_max - 1) / span
        omega5 = (1.0 - w_min) / span
        return cls(omega3=omega3, h_base=h_max + omega3 * v_lo, h_min=h_min, h_max=h_max,
                   omega4=omega4, n_base=n_max + omega4 * v_lo, n_max=n_max,
                   omega5=omega5, w_base=1.0 + omega5 * v_lo, w_min=w_min)

    def h(self, v_hat: Array) -> Array:
        return interaction_step(v_hat, self.omega3, self.h_base, self.h_min, self.h_max)

    def n(self, v_hat: Array) -> Array:
        return imve_horizon(v_hat, self.omega4, self.n_base, self.n_max)

    def w(self, v_hat: Array) -> Array:
        return imve_weight(v_hat, self.omega5, self.w_base, self.w_min)

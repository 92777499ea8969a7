"""The upper layer's settings, one default each: IMVEDQN's hyperparameters and its ensemble's.

Typed, frozen records beside :class:`~agents.upper.truncation.TruncationConfig` (eqs. 21, 23, 28):

- :class:`UpperHyperparameters`: the keywords of :class:`~agents.upper.IMVEDQN` that set how it
  learns (``IMVEDQN``'s signature reads its defaults from :data:`UPPER_DEFAULTS`);
- :class:`EnsembleConfig`: the probabilistic ensemble M_phi of eqs. 16-18 (the defaults of
  :class:`~agents.upper.ensemble.ProbabilisticEnsemble` and of the world model built on it,
  :class:`~agents.upper.world_model.UpperTransitionModel`, are :data:`ENSEMBLE_DEFAULTS`).

Where two definitions disagreed, the default is the value every ITM run was measured with:
the ensemble's (64, 64) hidden layers, ``imve_starts`` 20 and ``exploration_final_eps`` 0.02
(docs/notebook/2026-12-21-one-default.md). A run's own choices over these defaults are dicts
at the JSON boundary (``ITMConfig.upper_kwargs``, ``.ensemble``, ``.truncation``; each run's
``config.json``): a dict names keys, the dataclass gives the rest (:meth:`UpperHyperparameters.from_kwargs`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any


def check_keys(where: str, mapping: Mapping[str, Any], cls: type) -> None:
    """A one-line ``ValueError`` naming ``where`` when ``mapping`` has a key that is no field of ``cls``."""
    allowed = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(mapping) - allowed)
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {unknown}; allowed: {sorted(allowed)}")


def check_upper(loss: str, imve_form: str, imve_coef: float, ensemble_gradient_steps: int, imve_starts: int,
                anchor_coef: float, anchor_margin: float) -> None:
    """IMVEDQN's own choices and weights (:class:`~agents.upper.IMVEDQN`), a one-line ``ValueError`` for a bad one."""
    if loss not in ("mse", "huber"):
        raise ValueError(f"loss must be 'mse' or 'huber', got {loss!r}")
    if imve_form not in ("added", "paper"):
        raise ValueError(f"imve_form must be 'added' or 'paper', got {imve_form!r}")
    if not (anchor_coef >= 0 and anchor_margin >= 0):
        raise ValueError(f"anchor_coef and anchor_margin must be >= 0, got {anchor_coef!r}, {anchor_margin!r}")
    if imve_coef < 0 or ensemble_gradient_steps < 0 or imve_starts < 0:
        raise ValueError("imve_coef, ensemble_gradient_steps and imve_starts must be >= 0")


@dataclass(frozen=True)
class UpperHyperparameters:
    """How :class:`~agents.upper.IMVEDQN` learns: its keyword arguments other than the policy, the
    environment, the ensemble (:class:`EnsembleConfig`), the truncation
    (:class:`~agents.upper.truncation.TruncationConfig`) and SB3's plumbing (replay buffer class,
    logging, seed, device). Table I of the paper where it speaks (Adam, lr 1e-4, gamma 0.95,
    zeta = ``tau`` 1e-2 every step, batch 120); the rest ours (docs/differences.md). Each field is
    documented at :class:`~agents.upper.IMVEDQN`.
    """

    learning_rate: float = 1e-4
    buffer_size: int = 100_000
    learning_starts: int = 200
    batch_size: int = 120
    tau: float = 1e-2
    gamma: float = 0.95
    train_freq: int | tuple[int, str] = 1
    gradient_steps: int = 1
    n_steps: int = 1
    target_update_interval: int = 1
    exploration_fraction: float = 0.3
    exploration_initial_eps: float = 1.0
    exploration_final_eps: float = 0.02
    max_grad_norm: float = 10
    loss: str = "mse"
    imve_coef: float = 1.0
    imve_form: str = "added"
    ensemble_gradient_steps: int = 1
    ensemble_batch_size: int = 120
    imve_starts: int = 20
    anchor_coef: float = 0.0
    anchor_margin: float = 0.5
    n_threads: int | None = 1
    stats_window_size: int = 100
    policy_kwargs: dict[str, Any] | None = None

    def __post_init__(self) -> None:
        check_upper(self.loss, self.imve_form, self.imve_coef, self.ensemble_gradient_steps, self.imve_starts,
                    self.anchor_coef, self.anchor_margin)

    @classmethod
    def from_kwargs(cls, kwargs: Mapping[str, Any] | None, where: str = "upper_kwargs") -> UpperHyperparameters:
        """``kwargs`` over the defaults; a one-line ``ValueError`` naming ``where`` for a bad or unknown key."""
        kwargs = dict(kwargs or {})
        check_keys(where, kwargs, cls)
        try:
            return cls(**kwargs)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{where}: {exc}") from None

    def kwargs(self) -> dict[str, Any]:
        """Every field, as IMVEDQN keyword arguments."""
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class EnsembleConfig:
    """The probabilistic ensemble M_phi (eqs. 16-18) of the upper layer's world model.

    :param n_members: B, the number of Gaussian members.
    :param hidden_sizes: hidden layer widths of every member.
    :param learning_rate: Adam learning rate of the NLL of eq. 18.
    :param weight_decay: Adam weight decay.
    :param logvar_bounds: initial (min, max) of the learned soft bounds of log sigma^2 (normalised units).
    """

    n_members: int = 5
    hidden_sizes: tuple[int, ...] | list[int] = (64, 64)
    learning_rate: float = 1e-3
    weight_decay: float = 1e-5
    logvar_bounds: tuple[float, float] | list[float] = (-10.0, 0.5)

    @classmethod
    def from_kwargs(cls, kwargs: Mapping[str, Any] | None, where: str = "ensemble_kwargs") -> EnsembleConfig:
        """``kwargs`` over the defaults; a one-line ``ValueError`` naming ``where`` for an unknown key."""
        kwargs = dict(kwargs or {})
        check_keys(where, kwargs, cls)
        return cls(**kwargs)

    def kwargs(self) -> dict[str, Any]:
        """Every field, as the keyword arguments of :class:`~agents.upper.ensemble.ProbabilisticEnsemble`."""
        return dataclasses.asdict(self)


#: IMVEDQN's defaults (the signature of :class:`~agents.upper.IMVEDQN` reads them)
UPPER_DEFAULTS = UpperHyperparameters()
#: the ensemble's defaults (:class:`~agents.upper.ensemble.ProbabilisticEnsemble`,
#: :class:`~agents.upper.world_model.UpperTransitionModel`, ``ITMConfig.ensemble``)
ENSEMBLE_DEFAULTS = EnsembleConfig()

__all__ = ["ENSEMBLE_DEFAULTS", "UPPER_DEFAULTS", "EnsembleConfig", "UpperHyperparameters", "check_keys",
           "check_upper"]

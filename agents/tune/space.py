"""The search space of ``swarm-hrl tune``: the method's own knobs, each a flat Optuna parameter
with the place it goes in an ITM configuration.

| parameter | goes to | paper |
|---|---|---|
| ``omega1``, ``omega2`` | ``overrides.w1``, ``overrides.w2`` | eqs. 4 and 13 (reward weights) |
| ``omega3``, ``h_base``, ``h_min``, ``h_max`` | ``truncation`` | eq. 21 (interaction step H) |
| ``omega4``, ``n_base``, ``n_max`` | ``truncation`` | eq. 23 (IMVE horizon N) |
| ``omega5`` | ``truncation`` | eq. 28 (IMVE weight) |
| ``n_members``, ``ensemble_learning_rate`` | ``ensemble`` | eqs. 17-20 (ensemble M_phi) |
| ``upper_learning_rate``, ``upper_batch_size`` | ``upper_kwargs`` (cross-training) | Table I |
| ``lower_noise``, ``lower_train_freq`` | the same fields | Algorithm 1, l. 15-17 |
| ``lower_learning_rate``, ``lower_batch_size`` | the same fields (cross-training) | Table I |
| ``round_path_weight``, ``outcome_reward``, ``upper_reward_scale`` | the same fields | eq. 22 (cross-training reward) |

The lower layer's learning rate and batch size are tuned for cross-training; its pre-training
keeps ``LOWER_MODEL_DEFAULTS`` (``swarm-hrl zoo optimize --algo maddpg`` tunes those on
SwarmPath-v0).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any

import optuna


@dataclass(frozen=True)
class Knob:
    """One tuned parameter: its Optuna distribution and where its value goes.

    :param path: keys into the ``itm:`` settings, e.g. ``("truncation", "omega3")``.
    """

    name: str
    path: tuple[str, ...]
    low: float = 0.0
    high: float = 1.0
    log: bool = False
    integer: bool = False
    choices: tuple[Any, ...] = ()

    def suggest(self, trial: optuna.Trial, low: float | None = None) -> Any:
        lo = self.low if low is None else low
        if self.choices:
            return trial.suggest_categorical(self.name, list(self.choices))
        if self.integer:
            return trial.suggest_int(self.name, int(lo), int(self.high), log=self.log)
        return trial.suggest_float(self.name, lo, self.high, log=self.log)


KNOBS: tuple[Knob, ...] = (
    Knob("omega1", ("overrides", "w1"), 0.0, 1.0),
    Knob("omega2", ("overrides", "w2"), 0.0, 1.0),
    Knob("omega3", ("truncation", "omega3"), 0.1, 8.0, log=True),
    Knob("h_base", ("truncation", "h_base"), 10.0, 24.0),
    Knob("h_min", ("truncation", "h_min"), 4, 16, integer=True),
    Knob("h_max", ("truncation", "h_max"), 13, 25, integer=True),          # suggested from h_min up
    Knob("omega4", ("truncation", "omega4"), 0.1, 4.0, log=True),
    Knob("n_base", ("truncation", "n_base"), 1.0, 6.0),
    Knob("n_max", ("truncation", "n_max"), 1, 6, integer=True),
    Knob("omega5", ("truncation", "omega5"), 0.1, 4.0, log=True),
    Knob("n_members", ("ensemble", "n_members"), 2, 7, integer=True),
    Knob("ensemble_learning_rate", ("ensemble", "learning_rate"), 1e-4, 1e-2, log=True),
    Knob("upper_learning_rate", ("upper_kwargs", "learning_rate"), 1e-5, 1e-3, log=True),
    Knob("upper_batch_size", ("upper_kwargs", "batch_size"), choices=(32, 64, 120, 256)),
    Knob("lower_noise", ("lower_noise",), 0.0, 0.2),
    Knob("lower_train_freq", ("lower_train_freq",), choices=(4, 8, 16)),
    Knob("lower_learning_rate", ("lower_learning_rate",), 1e-4, 3e-3, log=True),
    Knob("lower_batch_size", ("lower_batch_size",), choices=(64, 256, 1256)),
    Knob("round_path_weight", ("round_path_weight",), 0.0, 1.0),
    Knob("outcome_reward", ("outcome_reward",), 0.0, 50.0),
    Knob("upper_reward_scale", ("upper_reward_scale",), 1e-3, 1.0, log=True),
)
KNOB_NAMES = tuple(k.name for k in KNOBS)


def suggest_params(trial: optuna.Trial, knobs: tuple[Knob, ...] = KNOBS) -> dict[str, Any]:
    """Suggest every knob of ``knobs`` for ``trial`` (H_max from H_min up, so H_min <= H_max)."""
    params: dict[str, Any] = {}
    for knob in knobs:
        low = max(knob.low, params["h_min"]) if knob.name == "h_max" and "h_min" in params else None
        params[knob.name] = knob.suggest(trial, low)
    return params


def settings_from_params(params: dict[str, Any], base: dict[str, Any],
                         knobs: tuple[Knob, ...] = KNOBS) -> dict[str, Any]:
    """The ``itm:`` settings of a trial: ``base`` (the study's fixed settings, complete dicts for
    ``overrides``, ``truncation``, ``ensemble`` and ``upper_kwargs``) with each parameter put at its
    knob's path (``knobs``: another learner's knobs, over its own settings). Pure: ``base`` is not
    changed."""
    by_name = {k.name: k for k in knobs}
    out = copy.deepcopy(base)
    for name, value in params.items():
        if name not in by_name:
            raise ValueError(f"unknown tuning parameter {name!r}; choose from {', '.join(by_name)}")
        *parents, leaf = by_name[name].path
        node = out
        for key in parents:
            node = node.setdefault(key, {})
        node[leaf] = value
    return out

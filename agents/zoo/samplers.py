"""Optuna samplers of rl-zoo3's ``-optimize`` mode for the two layers, in the shape of
``rl_zoo3.hyperparams_opt``: ``sample_<algo>_params(trial, n_actions, n_envs, additional_args)``
suggests the trial's parameters and returns their conversion to constructor keywords, and
``convert_<algo>_params(params)`` is that conversion alone (rl-zoo3's ``--trial-id`` reloads a
trial's ``params`` through it).

The ranges are around Table I of the paper (upper: lr 1e-4, gamma 0.95, tau 1e-2, batch 120;
lower: lr 1e-3, gamma 0.99, tau 1e-2, batch 1256).
"""

from __future__ import annotations

from typing import Any

import optuna

#: hidden layers by name (the same sizes for both layers)
NET_ARCH: dict[str, list[int]] = {"small": [64, 64], "medium": [128, 128], "big": [256, 256]}


def convert_imvedqn_params(params: dict[str, Any]) -> dict[str, Any]:
    """An IMVEDQN trial's ``params`` -> IMVEDQN keywords."""
    out = {k: v for k, v in params.items() if k not in ("one_minus_gamma", "net_arch", "pooling")}
    out["gamma"] = 1.0 - params["one_minus_gamma"]
    out["policy_kwargs"] = {"net_arch": list(NET_ARCH[params["net_arch"]]), "pooling": params["pooling"]}
    return out


def sample_imvedqn_params(trial: optuna.Trial, n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
    """IMVEDQN (upper layer) hyperparameters for one trial."""
    trial.suggest_float("learning_rate", 1e-5, 1e-3, log=True)
    trial.suggest_float("one_minus_gamma", 0.01, 0.2, log=True)
    trial.suggest_categorical("batch_size", [32, 64, 120, 256])
    trial.suggest_float("tau", 1e-3, 0.1, log=True)
    trial.suggest_int("gradient_steps", 1, 4)
    trial.suggest_float("exploration_fraction", 0.05, 0.5)
    trial.suggest_float("exploration_final_eps", 0.0, 0.1)
    trial.suggest_categorical("net_arch", list(NET_ARCH))
    trial.suggest_categorical("pooling", ["meanmax", "none"])
    return convert_imvedqn_params(trial.params)


def convert_maddpg_params(params: dict[str, Any]) -> dict[str, Any]:
    """A MADDPG trial's ``params`` -> MADDPG keywords."""
    out = {k: v for k, v in params.items() if k not in ("one_minus_gamma", "net_arch", "share_actor")}
    out["gamma"] = 1.0 - params["one_minus_gamma"]
    out["policy_kwargs"] = {"net_arch": list(NET_ARCH[params["net_arch"]]), "share_actor": params["share_actor"]}
    return out


def sample_maddpg_params(trial: optuna.Trial, n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
    """MADDPG (lower layer) hyperparameters for one trial."""
    trial.suggest_float("learning_rate", 1e-4, 3e-3, log=True)
    trial.suggest_float("one_minus_gamma", 0.003, 0.05, log=True)
    trial.suggest_categorical("batch_size", [256, 512, 1256])
    trial.suggest_float("tau", 1e-3, 0.05, log=True)
    trial.suggest_float("noise_std", 0.05, 0.5)
    trial.suggest_float("noise_std_final", 0.0, 0.1)
    trial.suggest_categorical("net_arch", list(NET_ARCH))
    trial.suggest_categorical("share_actor", ["level", "all"])
    return convert_maddpg_params(trial.params)

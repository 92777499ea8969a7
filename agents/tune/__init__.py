"""Hyperparameter tuning with Optuna (``swarm-hrl tune``): UQ-HRL's own knobs, or with
``--algo e2e-ppo`` the end-to-end PPO baseline's (:mod:`agents.tune.ppo`); the win rate on a fixed
instance set as the objective, reported in stages for pruning, on any storage that Optuna takes
(SQLite by default, PostgreSQL for many workers)."""

from agents.tune.objective import Diverged, Objective, report_points
from agents.tune.ppo import PPO_KNOB_NAMES, PPO_KNOBS, PPOObjective, best_json
from agents.tune.space import KNOB_NAMES, KNOBS, Knob, settings_from_params, suggest_params
from agents.tune.study import best_yaml, default_storage, make_pruner, make_sampler, open_study, run_worker

__all__ = ["KNOBS", "KNOB_NAMES", "PPO_KNOBS", "PPO_KNOB_NAMES", "Diverged", "Knob", "Objective", "PPOObjective",
           "best_json", "best_yaml", "default_storage", "make_pruner", "make_sampler", "open_study", "report_points",
           "run_worker", "settings_from_params", "suggest_params"]

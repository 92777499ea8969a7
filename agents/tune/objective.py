"""One tuning trial: an ITM run in stages, each stage's models scored by their win rate on a fixed
instance set and reported to Optuna, so that a pruner can stop a poor trial early."""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import optuna
import torch as th

from agents.evaluation.evaluate import evaluate
from agents.hrl.policy import HierarchicalPolicy, ensemble_h_fn
from agents.itm.config import ITMConfig
from agents.itm.config_file import config_from_settings
from agents.itm.run import ITMRun
from agents.tune.space import KNOBS, Knob, settings_from_params, suggest_params
from swarm_gym.constants import H_FIXED, TUNE_SEED
from swarm_gym.scenario import resolve

#: what the library's own errors say of a non-finite number (e.g. "non-finite loss inf in IMVEDQN.train",
#: "v_hat contains NaN"); any other error of a trial is a bug and stops the worker
NON_FINITE = re.compile(r"\b(nan|inf|infinite|infinity|non-finite|not finite)\b", re.IGNORECASE)


class Diverged(ValueError):
    """A trial's training went non-finite (NaN or inf weights, losses or win rates)."""


def report_points(e_c: int, stages: int) -> list[int]:
    """Cross-training episode counts after which a trial reports: ``stages`` points up to E_c."""
    if stages < 1 or e_c < 1:
        raise ValueError(f"stages and e_c must be >= 1, got stages={stages}, e_c={e_c}")
    return sorted({max(1, math.ceil(e_c * k / stages)) for k in range(1, stages + 1)})


def check_finite(run: ITMRun) -> None:
    """:raises Diverged: a weight of the upper model, its ensemble or the lower model is not finite."""
    for name, module in (("upper", run.upper.policy), ("ensemble", getattr(run.upper, "upper_model", None)),
                         ("lower", run.lower.policy)):
        if module is None:
            continue
        for pname, p in module.named_parameters():
            if not bool(th.isfinite(p).all()):
                raise Diverged(f"non-finite weights in the {name} model ({pname})")


def policy_of(run: ITMRun) -> HierarchicalPolicy:
    """The run's two layers in memory as UQ-HRL (H from the ensemble unless H is fixed)."""
    if run.config.fixed_h or getattr(run.upper, "upper_model", None) is None:
        return HierarchicalPolicy(run.upper, run.lower, interaction_step=int(run.config.fixed_h or H_FIXED),
                                  refresh_on_loss=run.config.end_on_loss)
    return HierarchicalPolicy(run.upper, run.lower, h_fn=ensemble_h_fn(run.upper),
                              refresh_on_loss=run.config.end_on_loss)


@dataclass
class Objective:
    """The objective of a study: win rate (a fraction) of the trial's UQ-HRL on ``n_instances``
    fixed instances (seeds ``eval_seed + k``), reported after every stage of cross-training.

    :param base: the study's fixed ``itm:`` settings (complete dicts, see
        :func:`~agents.tune.space.settings_from_params`).
    :param out: folder of the trials' runs (``trial_<number>/``).
    :param progress: called as ``progress(trial number, episodes, E_c, win rate)`` when a trial
        starts (0 episodes), after each of its cross-training episodes and after each of its
        evaluations (the win rate of the last one, None before the first).
    """

    base: dict[str, Any]
    out: Path
    n_instances: int = 20
    eval_seed: int = TUNE_SEED
    stages: int = 3
    seed: int = 0
    knobs: tuple[Knob, ...] = KNOBS
    worker: str = ""
    history: list[tuple[int, float]] = field(default_factory=list)
    progress: Callable[[int, int, int, float | None], None] | None = None

    def config(self, params: dict[str, Any]) -> ITMConfig:
        return config_from_settings(settings_from_params(params, self.base))

    def win_rate(self, run: ITMRun) -> float:
        scenario = resolve(run.config.scenario, **run.config.overrides)
        result = evaluate(policy_of(run), scenario, self.n_instances, self.eval_seed)
        rate = result.win_rate / 100.0
        if not np.isfinite(rate) or not np.all(np.isfinite(result.returns)):
            raise Diverged("non-finite returns on the tuning instances")
        return rate

    def __call__(self, trial: optuna.Trial) -> float:
        params = suggest_params(trial, self.knobs)
        if self.worker:
            trial.set_user_attr("worker", self.worker)
        try:
            config = self.config(params)
        except ValueError as exc:                      # a sampled combination the method rejects
            trial.set_user_attr("pruned_because", str(exc))
            raise optuna.TrialPruned(str(exc)) from exc
        out = self.out / f"trial_{trial.number}"
        rate = 0.0
        shown: dict[str, float | None] = {"rate": None}

        def show(episodes: int) -> None:
            if self.progress is not None:
                self.progress(trial.number, episodes, config.e_c, shown["rate"])

        show(0)
        for k, episodes in enumerate(report_points(config.e_c, self.stages)):
            try:
                run = ITMRun(config, out, seed=self.seed)
                run.on_episode = show
                with np.errstate(all="ignore"):
                    run.run(resume=k > 0, until_episodes=episodes)
                check_finite(run)
                rate = self.win_rate(run)
            except (Diverged, FloatingPointError) as exc:
                raise self._diverged(trial, exc) from exc
            except (ValueError, RuntimeError) as exc:
                if NON_FINITE.search(str(exc)):
                    raise self._diverged(trial, exc) from exc
                raise
            trial.report(rate, episodes)
            shown["rate"] = rate
            show(episodes)
            if trial.should_prune():
                trial.set_user_attr("pruned_because", f"win rate {rate:.3f} after {episodes} episodes")
                raise optuna.TrialPruned()
        return rate

    @staticmethod
    def _diverged(trial: optuna.Trial, exc: Exception) -> optuna.TrialPruned:
        trial.set_user_attr("pruned_because", f"diverged: {exc}")
        return optuna.TrialPruned(f"diverged: {exc}")

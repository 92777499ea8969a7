"""The Optuna study of the end-to-end PPO baseline (``swarm-hrl tune --algo e2e-ppo``): its own
search space, and an objective that trains it in stages on a fixed small budget and reports its
win rate on selection instances after each, for the median pruner.

| parameter | goes to (:func:`~agents.baselines.e2e_ppo.train_e2e_ppo`) |
|---|---|
| ``learning_rate``, ``n_steps``, ``batch_size``, ``n_epochs``, ``gamma`` | ``ppo`` (PPO's arguments) |
| ``gae_lambda``, ``ent_coef``, ``clip_range`` | ``ppo`` |
| ``capture_reward``, ``arrival_penalty``, ``outcome_reward`` | ``reward`` (``PursuitRewards``) |
| ``progress_shaping`` | ``reward`` (the progress toward the nearest evader) |
| ``width`` | ``width`` (set features, actor and critic) |

A trial's settings are ``train_e2e_ppo``'s keyword arguments, with PPO's under ``ppo``; the best
trial's are written as JSON (:func:`best_json`), which ``bench.e2e_ppo --params`` reads.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import optuna
import torch as th
from optuna.trial import TrialState

from agents.baselines.e2e_ppo import (
    PPO_DEFAULTS,
    REWARD_DEFAULTS,
    WIDTH,
    EndToEndPPOPolicy,
    load_e2e_ppo,
    ppo_settings,
    reward_weights,
    train_e2e_ppo,
)
from agents.common.threads import torch_threads
from agents.evaluation.evaluate import evaluate
from agents.evaluation.table import markdown_table
from agents.tune.objective import NON_FINITE, Diverged
from agents.tune.space import Knob, settings_from_params, suggest_params
from swarm_gym.constants import HELD_OUT_SEED, SELECT_SEED
from swarm_gym.scenario import resolve

PPO_KNOBS: tuple[Knob, ...] = (
    Knob("learning_rate", ("ppo", "learning_rate"), 5e-5, 3e-3, log=True),
    Knob("n_steps", ("ppo", "n_steps"), choices=(64, 128, 256)),
    Knob("batch_size", ("ppo", "batch_size"), choices=(256, 512, 1024)),           # divide every rollout
    Knob("n_epochs", ("ppo", "n_epochs"), 2, 10, integer=True),
    Knob("gamma", ("ppo", "gamma"), choices=(0.98, 0.99, 0.995)),
    Knob("gae_lambda", ("ppo", "gae_lambda"), 0.8, 0.99),
    Knob("ent_coef", ("ppo", "ent_coef"), 1e-6, 1e-2, log=True),
    Knob("clip_range", ("ppo", "clip_range"), 0.1, 0.3),
    Knob("capture_reward", ("reward", "capture"), 0.0, 5.0),
    Knob("arrival_penalty", ("reward", "arrival"), 0.0, 5.0),
    Knob("outcome_reward", ("reward", "outcome"), 0.0, 20.0),
    Knob("progress_shaping", ("reward", "shaping"), 0.0, 4.0),
    Knob("width", ("width",), choices=(32, 64, 128)),
)
PPO_KNOB_NAMES = tuple(k.name for k in PPO_KNOBS)
#: a study's fixed settings unless it sets them: V10, 8 worlds, three minutes of training per trial
PPO_BASE: dict[str, Any] = dict(scenario="V10", n_worlds=8, wall_seconds=180.0)
#: the settings a study may fix (``--set KEY=VALUE``): train_e2e_ppo's, PPO's under ``ppo``
PPO_SETTINGS = ("scenario", "n_worlds", "wall_seconds", "env_steps", "width", "overrides", "reward", "ppo")
#: the claims' held-out instances (1,000 from seed 20000, docs/experiments.md): never a tuning set
HELD_OUT = range(HELD_OUT_SEED, HELD_OUT_SEED + 1000)


def study_settings(items: dict[str, Any]) -> dict[str, Any]:
    """A study's fixed settings: :data:`PPO_BASE` with ``items`` over it (``"ppo.KEY"`` and
    ``"reward.KEY"``, ``"overrides.FIELD"`` set one key of a dict), checked as a run would check them."""
    out: dict[str, Any] = json.loads(json.dumps(PPO_BASE))
    for key, value in items.items():
        head, _, leaf = key.partition(".")
        if head not in PPO_SETTINGS or (leaf and head not in ("ppo", "reward", "overrides")):
            raise ValueError(f"--set {key}: not a setting of the end-to-end PPO study; choose from "
                             f"{', '.join(PPO_SETTINGS)} (ppo.KEY, reward.KEY, overrides.FIELD for one key)")
        if leaf:
            out.setdefault(head, {})[leaf] = value
        else:
            out[head] = value
    if out.get("wall_seconds") is None and out.get("env_steps") is None:
        raise ValueError("--set: the study needs a budget per trial, wall_seconds or env_steps")
    ppo_settings(out.get("ppo", {}))
    reward_weights(out.get("reward"))
    resolve(out["scenario"], **out.get("overrides", {}))
    return out


def default_params(knobs: tuple[Knob, ...] = PPO_KNOBS) -> dict[str, Any]:
    """The learner's own defaults as the knobs' values (the study's first trial measures them)."""
    defaults = {"ppo": PPO_DEFAULTS, "reward": REWARD_DEFAULTS, "width": WIDTH}
    out: dict[str, Any] = {}
    for knob in knobs:
        head, *rest = knob.path
        out[knob.name] = defaults[head][rest[0]] if rest else defaults[head]
    return out


def stage_budget(base: dict[str, Any], stage: int, stages: int) -> dict[str, Any]:
    """The budgets of a trial after ``stage`` of ``stages`` stages (a fraction of the study's)."""
    out: dict[str, Any] = {}
    if base.get("wall_seconds") is not None:
        out["wall_seconds"] = float(base["wall_seconds"]) * stage / stages
    if base.get("env_steps") is not None:
        out["env_steps"] = max(1, -(-int(base["env_steps"]) * stage // stages))
    return out


def train_kwargs(settings: dict[str, Any]) -> dict[str, Any]:
    """``train_e2e_ppo``'s keyword arguments from a trial's settings (PPO's unpacked), less the
    budget (a stage's, :func:`stage_budget`, or the caller's)."""
    kwargs = {k: v for k, v in settings.items() if k not in ("ppo", "wall_seconds", "env_steps")}
    return {**kwargs, **settings.get("ppo", {})}


def score(wins: int, captured: float, n_instances: int) -> float:
    """A trial's value: its win rate, ties broken by the fraction of evaders it captured.

    ``wins / n + captured / (n + 1)``, with ``captured`` in [0, 1]: the second term is below one
    win's ``1 / n``, so no number of captures outranks a win, but a small budget after which no
    trial wins yet still ranks the trials by what they learned to do."""
    return wins / n_instances + captured / (n_instances + 1)


@dataclass
class PPOObjective:
    """The objective of the end-to-end PPO study: the win rate (a fraction) of the trial's model
    on ``n_instances`` selection instances (seeds ``eval_seed + k``, 30000 up by default; the
    held-out set from 20000 is refused), ties broken by its captures (:func:`score`), after each
    of ``stages`` equal parts of the budget.

    :param base: the study's fixed settings (:func:`study_settings`).
    :param out: folder of the trials' runs (``trial_<number>/``); a stage resumes the last one.
    :param progress: called as ``progress(trial number, stage, stages, win rate)`` when a trial
        starts (stage 0, None) and after each stage.
    """

    base: dict[str, Any]
    out: Path
    n_instances: int = 20
    eval_seed: int = SELECT_SEED
    stages: int = 3
    seed: int = 0
    knobs: tuple[Knob, ...] = PPO_KNOBS
    worker: str = ""
    progress: Callable[[int, int, int, float | None], None] | None = None

    def __post_init__(self) -> None:
        seeds = range(self.eval_seed, self.eval_seed + self.n_instances)
        if seeds.start < HELD_OUT.stop and HELD_OUT.start < seeds.stop:
            raise ValueError(f"eval_seed: instances {seeds.start}..{seeds.stop - 1} overlap the held-out set "
                             f"{HELD_OUT.start}..{HELD_OUT.stop - 1}; tune on the selection seeds ({SELECT_SEED} up)")

    def play(self, model_path: str, settings: dict[str, Any]) -> tuple[int, float]:
        """(wins, mean fraction of the evaders captured) of the model on the tuning instances."""
        model = load_e2e_ppo(model_path)
        for name, p in model.policy.named_parameters():
            if not bool(th.isfinite(p).all()):
                raise Diverged(f"non-finite weights in the end-to-end PPO model ({name})")
        scenario = resolve(settings["scenario"], **settings.get("overrides", {}))
        with torch_threads(1):
            result = evaluate(EndToEndPPOPolicy(model), scenario, self.n_instances, self.eval_seed)
        captured = float(np.mean(result.captures)) / scenario.n_evaders
        if not np.isfinite(captured):
            raise Diverged("non-finite captures on the tuning instances")
        return result.wins, captured

    def __call__(self, trial: optuna.Trial) -> float:
        settings = settings_from_params(suggest_params(trial, self.knobs), self.base, self.knobs)
        if self.worker:
            trial.set_user_attr("worker", self.worker)
        out = self.out / f"trial_{trial.number}"
        rate = 0.0
        if self.progress is not None:
            self.progress(trial.number, 0, self.stages, None)
        for stage in range(1, self.stages + 1):
            try:
                with np.errstate(all="ignore"):
                    result = train_e2e_ppo(**train_kwargs(settings), **stage_budget(self.base, stage, self.stages),
                                           seed=self.seed, out_dir=out, resume=True)
                wins, captured = self.play(result["model"], settings)
            except Diverged as exc:
                raise self._pruned(trial, f"diverged: {exc}") from exc
            except ValueError as exc:         # torch's distribution refuses a NaN mean: "... constraint Real()"
                if NON_FINITE.search(str(exc)) or "constraint" in str(exc):
                    raise self._pruned(trial, f"diverged: {exc}") from exc
                raise
            rate = score(wins, captured, self.n_instances)
            trial.set_user_attr(f"stage_{stage}", {"world_steps": int(result["trained_steps"]),
                                                   "wins": int(wins), "captured": round(captured, 4)})
            trial.report(rate, stage)
            if self.progress is not None:
                self.progress(trial.number, stage, self.stages, rate)
            if trial.should_prune():
                raise self._pruned(trial, f"value {rate:.5f} after stage {stage} of {self.stages}")
        return rate

    @staticmethod
    def _pruned(trial: optuna.Trial, why: str) -> optuna.TrialPruned:
        trial.set_user_attr("pruned_because", why)
        return optuna.TrialPruned(why)


def best_json(study: optuna.Study, base: dict[str, Any]) -> str | None:
    """The best completed trial's settings as JSON (``train_e2e_ppo``'s keyword arguments, PPO's
    under ``ppo``, without the study's budget) with its value (:func:`score`); None when no trial
    completed."""
    done = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    if not done:
        return None
    best = max(done, key=lambda t: (t.value, -t.number))
    settings = settings_from_params(best.params, base, PPO_KNOBS)
    for key in ("wall_seconds", "env_steps"):
        settings.pop(key, None)
    return json.dumps({"study": study.study_name, "trial": best.number, "value": best.value,
                       "stages": {k: v for k, v in best.user_attrs.items() if k.startswith("stage_")},
                       "settings": settings}, indent=2) + "\n"


def summary_markdown(study: optuna.Study, base: dict[str, Any]) -> str:
    """The study as Markdown: its fixed settings, the best completed trial's parameters, and one row
    per trial (state, value, the last stage's wins, captured fraction and world steps, parameters)."""
    trials = study.get_trials(deepcopy=False)
    names = [k.name for k in PPO_KNOBS if any(k.name in t.params for t in trials)]
    rows = []
    for t in trials:
        stages = sorted((k for k in t.user_attrs if k.startswith("stage_")), key=lambda k: int(k.split("_")[1]))
        last = t.user_attrs[stages[-1]] if stages else {}
        rows.append([t.number, t.state.name.lower(), "" if t.value is None else f"{t.value:.5f}",
                     f"{len(stages)}", last.get("wins", ""), last.get("captured", ""), last.get("world_steps", ""),
                     *(_short(t.params.get(n, "")) for n in names)])
    done = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    best = max(done, key=lambda t: (t.value, -t.number)) if done else None
    lines = [f"# Study {study.study_name!r}: the end-to-end PPO baseline", "",
             f"Fixed settings: `{json.dumps(base, sort_keys=True)}`. Value: the win rate on the tuning instances, "
             "ties broken by the fraction of evaders captured (below one win's worth); wins, captured and "
             "world steps are those of each trial's last stage.", ""]
    if best is not None:
        lines += [f"Best trial: {best.number} (value {best.value:.5f}): "
                  + ", ".join(f"`{k}` = {_short(v)}" for k, v in best.params.items()), ""]
    lines += [*markdown_table(["trial", "state", "value", "stages", "wins", "captured", "world steps", *names],
                              rows), ""]
    return "\n".join(lines)


def _short(value: Any) -> str:
    return f"{value:.4g}" if isinstance(value, float) else str(value)

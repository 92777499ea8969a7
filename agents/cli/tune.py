"""``swarm-hrl tune``: an Optuna study over UQ-HRL's own knobs (see :mod:`agents.tune`), or with
``--algo e2e-ppo`` over the end-to-end PPO baseline's (:mod:`agents.tune.ppo`)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from agents.common.cli import defer_arguments
from swarm_gym.constants import MAX_INSTANCES, SELECT_SEED, TUNE_SEED
from swarm_gym.validation import check_int


def base_settings(args: argparse.Namespace) -> dict[str, Any]:
    """The study's fixed settings: preset (or ``--config``), ablation, scenario and ``--set``, as
    complete ITMConfig fields."""
    from agents.itm.config import parse_overrides
    from agents.itm.config_file import checked_config, read_config_file

    settings: dict[str, Any] = {"preset": "quick", "ablation": "none", "scenario": "V10"}
    if args.config:
        settings.update(read_config_file(args.config))
    settings.update({k: getattr(args, k) for k in ("scenario", "preset", "ablation") if getattr(args, k) is not None})
    settings.update(parse_overrides(args.set))
    config = checked_config(settings, "--set" if args.set else "tune")
    return {"preset": settings["preset"], "ablation": settings["ablation"], **config.to_json()}


class TrialBar:
    """``swarm-hrl tune``'s second bar: the trial under way over its cross-training episodes (UQ-HRL)
    or its stages (``unit="stage"``, the end-to-end PPO), with what it does (pre-training,
    cross-training, training) or its last win rate (``Objective.progress``)."""

    def __init__(self, disable: bool = False, unit: str = "episode") -> None:
        from tqdm.auto import tqdm

        self.bar = tqdm(total=1, desc="trial", unit=unit, position=1, leave=False, disable=disable)
        self.unit = unit
        self.number: int | None = None

    def __call__(self, number: int, episodes: int, total: int, rate: float | None) -> None:
        if number != self.number:
            self.number = number
            self.bar.reset(total=total)
            self.bar.set_description(f"trial {number}", refresh=False)
        doing = "training" if self.unit == "stage" else "pre-training" if episodes == 0 else "cross-training"
        what = doing if rate is None else f"W.R. {rate:.3f}"
        self.bar.set_postfix_str(what, refresh=False)
        self.bar.n = episodes
        self.bar.refresh()

    def close(self) -> None:
        self.bar.close()


#: the learners ``--algo`` names: UQ-HRL (the ITM's knobs) and the end-to-end PPO baseline
ALGOS = ("uq-hrl", "e2e-ppo")


def chosen_knobs(text: str | None, knobs: tuple[Any, ...]) -> tuple[Any, ...]:
    """The knobs ``--knobs`` names (all when it is not given)."""
    if not text:
        return knobs
    names = [n.strip() for n in text.split(",") if n.strip()]
    known = [k.name for k in knobs]
    if not names or any(n not in known for n in names):
        raise ValueError(f"--knobs {text!r}: choose from {', '.join(known)}")
    return tuple(k for k in knobs if k.name in names)


def _objective(args: argparse.Namespace, out: Path) -> tuple[Any, Any, dict[str, Any] | None]:
    """The study's objective, the writer of its best trial's file and its first trial's parameters
    (the learner's defaults, for e2e-ppo), for ``--algo``."""
    if args.algo == "e2e-ppo":
        from agents.tune.ppo import PPO_KNOBS, PPOObjective, best_json, default_params, study_settings

        given = [f"--{k}" for k in ("config", "preset", "ablation") if getattr(args, k) is not None]
        if given:
            raise ValueError(f"{', '.join(given)}: not settings of --algo e2e-ppo (use --scenario and --set)")
        items = _parsed_set(args.set)
        if args.scenario is not None:
            items["scenario"] = args.scenario
        objective = PPOObjective(study_settings(items), out / "trials", n_instances=args.n_instances,
                                 eval_seed=SELECT_SEED if args.eval_seed is None else args.eval_seed,
                                 stages=args.stages, seed=args.seed, knobs=chosen_knobs(args.knobs, PPO_KNOBS))
        return objective, best_json, default_params(objective.knobs)
    from agents.tune import KNOBS, Objective, best_yaml

    objective = Objective(base_settings(args), out / "trials", n_instances=args.n_instances,
                          eval_seed=TUNE_SEED if args.eval_seed is None else args.eval_seed, stages=args.stages,
                          seed=args.seed, knobs=chosen_knobs(args.knobs, KNOBS))
    return objective, best_yaml, None


def _parsed_set(items: list[str]) -> dict[str, Any]:
    """``--set KEY=VALUE`` items; values are JSON, anything else a string."""
    import json

    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"--set expects KEY=VALUE, got {item!r}")
        try:
            out[key.strip()] = json.loads(raw)
        except json.JSONDecodeError:
            out[key.strip()] = raw
    return out


def _cli(args: argparse.Namespace) -> int:
    from tqdm.auto import tqdm

    from agents.common.extras import require

    require("swarm-hrl tune", "optuna", "yaml", extra="tune")
    from agents.tune import default_storage, run_worker

    for name in ("n_trials", "stages", "n_instances"):
        check_int(f"--{name.replace('_', '-')}", getattr(args, name),
                  maximum=MAX_INSTANCES if name == "n_instances" else None)
    if args.storage is not None and "://" not in args.storage:
        raise ValueError(f"--storage must be a database URL (sqlite:///FILE, postgresql://...), got {args.storage!r}")
    study_name = args.study_name or args.algo
    out = Path(args.out) / study_name
    objective, best_text, first = _objective(args, out)          # bad settings fail here, before any bar
    objective.progress = trial_bar = TrialBar(disable=args.no_progress,
                                              unit="stage" if args.algo == "e2e-ppo" else "episode")
    out.mkdir(parents=True, exist_ok=True)
    storage = args.storage or default_storage(Path(args.out), study_name)
    bar = tqdm(total=args.n_trials, desc=f"study {study_name}", unit="trial", disable=args.no_progress)

    def progress(done: int, total: int) -> None:
        bar.update(min(done, total) - bar.n)

    try:
        result = run_worker(objective, storage, study_name, args.n_trials, args.sampler, args.pruner,
                            args.sampler_seed, out / ("best.json" if args.algo == "e2e-ppo" else "best.yml"),
                            progress, best_text, first)
    finally:
        trial_bar.close()
        bar.close()
    print(f"this worker ran {result.ran} trial(s); the study holds {len(result.study.trials)}")
    if args.algo == "e2e-ppo":
        from agents.tune.ppo import summary_markdown
        from swarm_gym.io import atomic_write_text

        atomic_write_text(out / "summary.md", summary_markdown(result.study, objective.base))
        print(f"wrote {out / 'summary.md'} (the trials' table)")
    if result.best_file is not None:
        best = result.study.best_trial
        use = (f"python -m bench.e2e_ppo --params {result.best_file}" if args.algo == "e2e-ppo"
               else f"swarm-hrl train --config {result.best_file}")
        what = "value (win rate, ties broken by captures)" if args.algo == "e2e-ppo" else "win rate"
        print(f"best trial {best.number}: {what} {best.value:.3f}; wrote {result.best_file} ({use})")
    return 0


def add_cli(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("tune", help="Optuna study over UQ-HRL's knobs (omega_1..5, H, N, ensemble, rates, "
                              "cross-training reward), or --algo e2e-ppo over the end-to-end PPO baseline's; "
                              "objective: win rate on fixed instances")
    defer_arguments(p, _arguments)
    p.set_defaults(func=_cli)


def _arguments(p: argparse.ArgumentParser) -> None:
    from agents.itm.config import ABLATIONS, PRESETS

    p.add_argument("--algo", default="uq-hrl", choices=ALGOS,
                   help="the learner to tune: uq-hrl (default; the ITM's knobs) or e2e-ppo (the end-to-end PPO "
                   "baseline: PPO's settings, its reward weights and width; --set fixes wall_seconds, env_steps, "
                   "n_worlds, width, overrides.FIELD, reward.KEY, ppo.KEY)")
    p.add_argument("--study-name", default=None, help="study to create or resume (default: the --algo name)")
    p.add_argument("--storage", default=None, metavar="URL",
                   help="Optuna storage: sqlite:///FILE (default OUT/STUDY.db) or postgresql://... for many workers")
    p.add_argument("--n-trials", type=int, default=20,
                   help="trials of the study in total, all workers and earlier runs together (default 20)")
    p.add_argument("--config", default=None, metavar="FILE", help="fixed settings from a YAML config file")
    p.add_argument("--scenario", default=None, help="scenario (default V10)")
    p.add_argument("--preset", default=None, choices=sorted(PRESETS), help="budgets of each trial (default quick)")
    p.add_argument("--ablation", default=None, choices=sorted(ABLATIONS), help="ablation of every trial (default none)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="fix an ITMConfig field for every trial, e.g. --set e_c=12 (repeatable)")
    p.add_argument("--knobs", default=None, help="comma-separated subset of the knobs to tune (default all)")
    p.add_argument("--stages", type=int, default=3,
                   help="win-rate reports per trial, spread over cross-training (pruning points; default 3)")
    p.add_argument("--n-instances", type=int, default=20,
                   help=f"tuning instances (default 20, at most {MAX_INSTANCES})")
    p.add_argument("--eval-seed", type=int, default=None,
                   help=f"base seed of the tuning instances (default {TUNE_SEED} for uq-hrl, apart from eval's; "
                   f"{SELECT_SEED} for e2e-ppo, apart from the held-out claims' set)")
    p.add_argument("--seed", type=int, default=0, help="training seed of every trial")
    p.add_argument("--sampler", default="tpe", choices=["tpe", "random"],
                   help="Optuna sampler: tpe (default) or random")
    p.add_argument("--sampler-seed", type=int, default=None, help="seed of the sampler (default: unseeded)")
    p.add_argument("--pruner", default="median", choices=["median", "halving", "none"],
                   help="stop poor trials early: median (default), halving (successive halving) or none")
    p.add_argument("--out", default="runs/tune", help="folder of the trials' runs and best.yml (default runs/tune)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")

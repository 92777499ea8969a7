"""``swarm-hrl tune``: an Optuna study over UQ-HRL's own knobs (see :mod:`agents.tune`)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from agents.common.cli import defer_arguments
from swarm_gym.constants import MAX_INSTANCES, TUNE_SEED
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
    """``swarm-hrl tune``'s second bar: the trial under way over its cross-training episodes, with
    what it does (pre-training, cross-training) or its last win rate (``Objective.progress``)."""

    def __init__(self, disable: bool = False) -> None:
        from tqdm.auto import tqdm

        self.bar = tqdm(total=1, desc="trial", unit="episode", position=1, leave=False, disable=disable)
        self.number: int | None = None

    def __call__(self, number: int, episodes: int, total: int, rate: float | None) -> None:
        if number != self.number:
            self.number = number
            self.bar.reset(total=total)
            self.bar.set_description(f"trial {number}", refresh=False)
        what = ("pre-training" if episodes == 0 else "cross-training") if rate is None else f"W.R. {rate:.3f}"
        self.bar.set_postfix_str(what, refresh=False)
        self.bar.n = episodes
        self.bar.refresh()

    def close(self) -> None:
        self.bar.close()


def _cli(args: argparse.Namespace) -> int:
    from tqdm.auto import tqdm

    from agents.common.extras import require

    require("swarm-hrl tune", "optuna", "yaml", extra="tune")
    from agents.tune import KNOB_NAMES, KNOBS, Objective, default_storage, run_worker

    knobs = KNOBS
    if args.knobs:
        names = [n.strip() for n in args.knobs.split(",") if n.strip()]
        unknown = [n for n in names if n not in KNOB_NAMES]
        if unknown or not names:
            raise ValueError(f"--knobs {args.knobs!r}: choose from {', '.join(KNOB_NAMES)}")
        knobs = tuple(k for k in KNOBS if k.name in names)
    for name in ("n_trials", "stages", "n_instances"):
        check_int(f"--{name.replace('_', '-')}", getattr(args, name),
                  maximum=MAX_INSTANCES if name == "n_instances" else None)
    if args.storage is not None and "://" not in args.storage:
        raise ValueError(f"--storage must be a database URL (sqlite:///FILE, postgresql://...), got {args.storage!r}")
    base = base_settings(args)
    out = Path(args.out) / args.study_name
    out.mkdir(parents=True, exist_ok=True)
    storage = args.storage or default_storage(Path(args.out), args.study_name)
    trial_bar = TrialBar(disable=args.no_progress)
    objective = Objective(base, out / "trials", n_instances=args.n_instances,
                          eval_seed=args.eval_seed, stages=args.stages, seed=args.seed, knobs=knobs,
                          progress=trial_bar)
    bar = tqdm(total=args.n_trials, desc=f"study {args.study_name}", unit="trial", disable=args.no_progress)

    def progress(done: int, total: int) -> None:
        bar.update(min(done, total) - bar.n)

    try:
        result = run_worker(objective, storage, args.study_name, args.n_trials, args.sampler, args.pruner,
                            args.sampler_seed, out / "best.yml", progress)
    finally:
        trial_bar.close()
        bar.close()
    print(f"this worker ran {result.ran} trial(s); the study holds {len(result.study.trials)}")
    if result.best_file is not None:
        best = result.study.best_trial
        print(f"best trial {best.number}: win rate {best.value:.3f}; wrote {result.best_file} "
              f"(swarm-hrl train --config {result.best_file})")
    return 0


def add_cli(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("tune", help="Optuna study over UQ-HRL's knobs (omega_1..5, H, N, ensemble, rates, "
                              "cross-training reward); objective: win rate on fixed instances")
    defer_arguments(p, _arguments)
    p.set_defaults(func=_cli)


def _arguments(p: argparse.ArgumentParser) -> None:
    from agents.itm.config import ABLATIONS, PRESETS

    p.add_argument("--study-name", default="uq-hrl", help="study to create or resume (default uq-hrl)")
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
    p.add_argument("--eval-seed", type=int, default=TUNE_SEED,
                   help=f"base seed of the tuning instances (default {TUNE_SEED}, apart from eval's)")
    p.add_argument("--seed", type=int, default=0, help="training seed of every trial")
    p.add_argument("--sampler", default="tpe", choices=["tpe", "random"],
                   help="Optuna sampler: tpe (default) or random")
    p.add_argument("--sampler-seed", type=int, default=None, help="seed of the sampler (default: unseeded)")
    p.add_argument("--pruner", default="median", choices=["median", "halving", "none"],
                   help="stop poor trials early: median (default), halving (successive halving) or none")
    p.add_argument("--out", default="runs/tune", help="folder of the trials' runs and best.yml (default runs/tune)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")

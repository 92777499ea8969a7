"""``swarm-hrl tune``'s study: storage, sampler and pruner, the worker loop and the best trial's
config file.

Any number of workers share one study through its storage: an SQLite file (the default, under
``runs/tune/``; fine for one worker, tolerable for a few on one machine) or any RDB URL such as
``postgresql://user@host/db`` (many workers on many machines; Optuna advises against SQLite for
parallel workers). ``n_trials`` bounds the study's trials in total: each worker counts the trials
already in the storage, from every worker and every earlier run, and asks for a new one under a
lock that the other workers wait for (:func:`budget_lock`).
"""

from __future__ import annotations

import fcntl
import json
import os
import socket
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import optuna
from optuna.trial import TrialState

from agents.itm.config_file import config_yaml
from agents.tune.objective import Objective
from agents.tune.ppo import PPOObjective
from agents.tune.space import settings_from_params
from swarm_gym.io import atomic_write_text

PRUNERS = ("median", "halving", "none")
SAMPLERS = ("tpe", "random")
#: attempts to open a storage whose tables another worker is creating at the same moment
SCHEMA_RETRIES = 8


def default_storage(out: Path, study_name: str) -> str:
    """The SQLite file of a study under ``out``."""
    return f"sqlite:///{(out / f'{study_name}.db').resolve()}"


def driver_url(url: str) -> str:
    """``url`` with the PostgreSQL driver named: SQLAlchemy 2.1 takes ``postgresql://`` to mean
    psycopg 3; the tune extra installs psycopg2 (``psycopg2-binary``), so a bare
    ``postgresql://`` uses it unless psycopg 3 is there."""
    import importlib.util

    if url.startswith(("postgresql://", "postgres://")) and importlib.util.find_spec("psycopg") is None:
        return "postgresql+psycopg2://" + url.split("://", 1)[1]
    return url


#: what a worker sees when another one is creating Optuna's tables in the same database
SCHEMA_RACE = ("already exists", "duplicate key", "UNIQUE constraint failed")


def make_storage(url: str) -> optuna.storages.RDBStorage:
    """An RDB storage for ``url``; SQLite waits up to a minute for a lock another worker holds."""
    if "://" not in url:
        raise ValueError(f"--storage must be a database URL (sqlite:///FILE, postgresql://...), got {url!r}")
    url = driver_url(url)
    kwargs: dict[str, Any] = {"connect_args": {"timeout": 60}} if url.startswith("sqlite") else {}
    for attempt in range(SCHEMA_RETRIES + 1):
        try:
            if url.startswith("sqlite:///"):     # one machine: its workers create the tables in turn
                with open(url[len("sqlite:///"):] + ".lock", "a") as fh:
                    fcntl.flock(fh, fcntl.LOCK_EX)
                    try:
                        return optuna.storages.RDBStorage(url, engine_kwargs=kwargs)
                    finally:
                        fcntl.flock(fh, fcntl.LOCK_UN)
            return optuna.storages.RDBStorage(url, engine_kwargs=kwargs)
        except Exception as exc:           # a driver's own error class (psycopg2, sqlite3, SQLAlchemy)
            text = " ".join(str(exc).split())
            # workers starting together on a new database race to create Optuna's tables: the
            # loser sees them half made; they are there once the winner's transaction ends
            if attempt < SCHEMA_RETRIES and any(m in text for m in SCHEMA_RACE):
                time.sleep(0.5 * (attempt + 1))
                continue
            raise ValueError(f"--storage {redact(url)}: cannot open the study's database: {text[:300]}") from exc
    raise AssertionError("unreachable")


def redact(url: str) -> str:
    """``url`` without its password."""
    scheme, sep, rest = url.partition("://")
    cred, at, host = rest.rpartition("@")
    if not at or ":" not in cred:
        return url
    return f"{scheme}{sep}{cred.split(':', 1)[0]}:***@{host}"


def make_pruner(name: str, n_startup_trials: int = 2) -> optuna.pruners.BasePruner:
    """``median``: stop a trial whose report is below the median of earlier trials at the same
    step; ``halving``: successive halving (asynchronous); ``none``."""
    if name == "median":
        return optuna.pruners.MedianPruner(n_startup_trials=n_startup_trials, n_warmup_steps=0)
    if name == "halving":
        return optuna.pruners.SuccessiveHalvingPruner(min_resource=1, reduction_factor=2)
    if name == "none":
        return optuna.pruners.NopPruner()
    raise ValueError(f"--pruner must be one of {', '.join(PRUNERS)}, got {name!r}")


def make_sampler(name: str, seed: int | None = None, n_startup_trials: int = 5) -> optuna.samplers.BaseSampler:
    if name == "tpe":
        return optuna.samplers.TPESampler(seed=seed, n_startup_trials=n_startup_trials)
    if name == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    raise ValueError(f"--sampler must be one of {', '.join(SAMPLERS)}, got {name!r}")


@dataclass
class WorkerResult:
    study: optuna.Study
    ran: int
    best_file: Path | None


@contextmanager
def budget_lock(study: optuna.Study, url: str, storage: optuna.storages.RDBStorage) -> Iterator[None]:
    """Hold the study's budget lock: a file lock beside an SQLite file (its workers share one
    machine), a PostgreSQL advisory lock keyed by the study's id; other databases: none, so two
    workers that count at the same instant may both start the study's last trial."""
    if url.startswith("sqlite:///"):
        with open(url[len("sqlite:///"):] + ".lock", "a") as fh:
            fcntl.flock(fh, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(fh, fcntl.LOCK_UN)
        return
    if url.startswith(("postgresql", "postgres")):
        from sqlalchemy import text

        key = int(study._study_id) + (1 << 40)      # apart from the small keys an application may use
        with storage.engine.connect() as conn:
            conn.execute(text("SELECT pg_advisory_lock(:k)"), {"k": key})
            try:
                yield
            finally:
                conn.execute(text("SELECT pg_advisory_unlock(:k)"), {"k": key})
        return
    yield


def open_study(storage: str, study_name: str, base: dict[str, Any], sampler: optuna.samplers.BaseSampler,
               pruner: optuna.pruners.BasePruner, rdb: optuna.storages.RDBStorage | None = None) -> optuna.Study:
    """Create the study or join (resume) it; a study made with other fixed settings is refused.

    :param rdb: the opened storage of ``storage`` (default: open it)."""
    study = optuna.create_study(storage=rdb or make_storage(storage), study_name=study_name, direction="maximize",
                                sampler=sampler, pruner=pruner, load_if_exists=True)
    text = json.dumps(base, sort_keys=True)
    saved = study.user_attrs.get("base_settings")
    if saved is None:
        study.set_user_attr("base_settings", text)
    elif saved != text:
        raise ValueError(f"--study-name {study_name}: the study in {redact(storage)} was made with other fixed "
                         f"settings; use another study name or the same --preset/--config/--set")
    return study


def best_yaml(study: optuna.Study, base: dict[str, Any]) -> str | None:
    """The best completed trial as a ``swarm-hrl train --config`` file; None when none completed."""
    done = [t for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))]
    if not done:
        return None
    best = max(done, key=lambda t: (t.value, -t.number))
    header = (f"swarm-hrl tune: best trial {best.number} of study {study.study_name!r}, win rate {best.value:.3f}\n"
              f"on the tuning instance set; swarm-hrl train --config THIS_FILE")
    return config_yaml(settings_from_params(best.params, base), header)


def run_worker(objective: Objective | PPOObjective, storage: str, study_name: str, n_trials: int, sampler: str = "tpe",
               pruner: str = "median", sampler_seed: int | None = None, best_file: Path | None = None,
               progress: Callable[[int, int], None] | None = None,
               best_text: Callable[[optuna.Study, dict[str, Any]], str | None] = best_yaml,
               first_params: dict[str, Any] | None = None) -> WorkerResult:
    """Run trials of the study until it holds ``n_trials`` (all workers together); write the best
    trial's config to ``best_file``.

    :param objective: UQ-HRL's :class:`~agents.tune.objective.Objective` or the end-to-end PPO
        baseline's :class:`~agents.tune.ppo.PPOObjective`.
    :param progress: called as ``progress(trials_in_study, n_trials)`` after each trial.
    :param best_text: the best trial's file from the study and ``objective.base`` (default: an ITM config).
    :param first_params: the parameters of the study's first trial, when it has none yet (e.g. the
        learner's defaults, so that the study measures them).
    """
    if n_trials < 1:
        raise ValueError(f"--n-trials must be >= 1, got {n_trials}")
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    objective.worker = objective.worker or f"{socket.gethostname()}:{os.getpid()}"
    rdb = make_storage(storage)
    study = open_study(storage, study_name, objective.base, make_sampler(sampler, sampler_seed), make_pruner(pruner),
                       rdb)
    ran = 0
    while True:
        with budget_lock(study, driver_url(storage), rdb):           # count and ask as one step among the workers
            if len(study.get_trials(deepcopy=False)) >= n_trials:
                break
            if first_params is not None and not study.get_trials(deepcopy=False):
                study.enqueue_trial(first_params)
            trial = study.ask()
        try:
            value = objective(trial)
        except optuna.TrialPruned:
            study.tell(trial, state=TrialState.PRUNED)
        except BaseException:
            study.tell(trial, state=TrialState.FAIL)
            raise
        else:
            study.tell(trial, value)
        ran += 1
        if progress is not None:
            progress(len(study.get_trials(deepcopy=False)), n_trials)
    text = best_text(study, objective.base)
    if text is not None and best_file is not None:
        atomic_write_text(best_file, text)
    return WorkerResult(study, ran, best_file if text is not None else None)

"""Independent jobs of a reproduction: a local process pool by default, a Ray cluster on request,
and resumption (a finished job is skipped).

A job is a named call ``function(**kwargs)`` of a module-level function that returns a JSON dict.
Its folder is ``root/<key>/``; the function may write anything there (it gets ``job_dir``), and
the runner writes the returned dict to ``root/<key>/result.json`` atomically when the call
returns. The presence of ``result.json`` means done: a rerun skips the job and reads the file,
so an interrupted reproduction resumes where it stopped (a training job resumes its own
checkpoints, see :func:`agents.hrl.itm.train_itm`).
"""

from __future__ import annotations

import importlib
import json
import multiprocessing
import os
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from swarm_gym.io import atomic_write_text

RESULT = "result.json"


@dataclass(frozen=True)
class Job:
    """One independent unit of work.

    :param key: the job's folder name under the job root (unique; a path of ``/``-separated parts).
    :param function: ``"package.module:function"``, called as ``function(job_dir=..., **kwargs)``.
    :param kwargs: JSON-serializable keyword arguments.
    """

    key: str
    function: str
    kwargs: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.key or self.key.startswith("/") or ".." in self.key.split("/"):
            raise ValueError(f"Job.key must be a relative path without '..', got {self.key!r}")
        if ":" not in self.function:
            raise ValueError(f"Job.function must be 'module:function', got {self.function!r}")


def result_path(root: str | os.PathLike[str], key: str) -> Path:
    return Path(root) / key / RESULT


def load_result(root: str | os.PathLike[str], key: str) -> dict[str, Any] | None:
    """The result of a finished job, None if it has not finished."""
    path = result_path(root, key)
    return json.loads(path.read_text()) if path.exists() else None


def execute(job: Job, root: str) -> dict[str, Any]:
    """Run one job in this process and write its result atomically (the worker's entry point)."""
    import torch as th

    from agents.reproduce.report import git_commit

    th.set_num_threads(1)
    module, name = job.function.split(":")
    fn = getattr(importlib.import_module(module), name)
    job_dir = Path(root) / job.key
    job_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    result = dict(fn(job_dir=str(job_dir), **job.kwargs))
    result["job_wall_seconds"] = time.perf_counter() - t0
    result["job_commit"] = git_commit()                 # a reproduction may resume across commits
    atomic_write_text(result_path(root, job.key), json.dumps(result, indent=1))
    return result


def _ray_execute(job: Job, root: str) -> dict[str, Any]:
    return execute(job, root)


def run_jobs(jobs: Sequence[Job], root: str | os.PathLike[str], workers: int = 1,
             ray_address: str | None = None) -> dict[str, dict[str, Any]]:
    """Run the jobs not yet done, skip the rest; returns every job's result by key.

    :param workers: local processes (spawn context); 1 runs the jobs in this process.
    :param ray_address: run on the Ray cluster at this address (``ray.init(address=...)``; a Ray
        instance this process has initialised already is used as it is). Needs the ``ray`` extra
        on every node, and ``root`` on a file system every node mounts (the workers write there).
    """
    keys = [j.key for j in jobs]
    if len(set(keys)) != len(keys):
        raise ValueError("job keys must be unique")
    root = str(root)
    done = {j.key: r for j in jobs if (r := load_result(root, j.key)) is not None}
    todo = [j for j in jobs if j.key not in done]
    if not todo:
        return done
    if ray_address is not None:
        try:
            import ray
        except ImportError as err:
            raise ValueError("--ray needs Ray: pip install 'swarm-hrl[ray]'") from err
        if not ray.is_initialized():
            ray.init(address=ray_address)
        remote = ray.remote(num_cpus=1)(_ray_execute)
        results = ray.get([remote.remote(j, root) for j in todo])
    elif workers <= 1:
        results = [execute(j, root) for j in todo]
    else:
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=min(workers, len(todo)), mp_context=ctx) as pool:
            results = list(pool.map(execute, todo, [root] * len(todo)))
    done.update({j.key: r for j, r in zip(todo, results, strict=True)})
    return done

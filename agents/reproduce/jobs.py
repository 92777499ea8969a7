"""Independent jobs of a reproduction: a local process pool by default, a Ray cluster on request,
and resumption (a finished job whose inputs are unchanged is reused).

A job is a named call ``function(**kwargs)`` of a module-level function that returns a JSON dict.
Its folder is ``root/<key>/``; the function may write anything there (it gets ``job_dir``), and
the runner writes the returned dict to ``root/<key>/result.json`` atomically when the call
returns. When the job starts, the runner records its inputs (function, arguments, the input keys
of the jobs it waits for, a digest of the code) and their sha256, its *input key*, in
``root/<key>/job.json`` (:mod:`agents.reproduce.keys`). A job whose folder has a ``result.json``
and the input key its inputs give now is done: a rerun reuses it and reads the file, so an
interrupted reproduction resumes where it stopped (a training job resumes its own checkpoints,
see :func:`agents.itm.run.train_itm`). A job whose recorded key differs is stale: its folder is
set aside (``<key>.stale-KEY``) and the job runs again from nothing, and so, through their keys,
do the jobs that wait for it.

A running job holds ``root/<key>/lock`` (created with ``O_EXCL``; it names the host and pid), so
that two reproductions sharing a job root never run, or resume, the same job at once: the second
stops with a :class:`JobLockedError` naming the holder, before it starts anything when it can see
the lock then. A lock left by a process that died is taken over.
"""

from __future__ import annotations

import importlib
import json
import multiprocessing
import os
import socket
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agents.common.errors import CorruptModelError
from agents.common.json_files import read_json_object
from agents.reproduce import keys
from swarm_gym.io import atomic_write_text

RESULT = "result.json"
LOCK = "lock"


@dataclass(frozen=True)
class Job:
    """One independent unit of work.

    :param key: the job's folder name under the job root (unique; a path of ``/``-separated parts).
    :param function: ``"package.module:function"``, called as ``function(job_dir=..., **kwargs)``.
    :param kwargs: JSON-serializable keyword arguments.
    :param after: keys of jobs that must have finished first (earlier in the same run, or done).
    """

    key: str
    function: str
    kwargs: dict[str, Any] = field(default_factory=dict)
    after: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not self.key or self.key.startswith("/") or ".." in self.key.split("/"):
            raise ValueError(f"Job.key must be a relative path without '..', got {self.key!r}")
        if ":" not in self.function:
            raise ValueError(f"Job.function must be 'module:function', got {self.function!r}")


def result_path(root: str | os.PathLike[str], key: str) -> Path:
    return Path(root) / key / RESULT


def load_result(root: str | os.PathLike[str], key: str) -> dict[str, Any] | None:
    """The result of a finished job, None if it has not finished.

    :raises CorruptModelError: naming the file, when it is not a JSON object (damaged: remove it
        and the job runs again).
    """
    path = result_path(root, key)
    if not path.exists():
        return None
    try:
        return read_json_object(path, "job result")
    except CorruptModelError as exc:
        raise CorruptModelError(f"{exc}; remove it to run the job again") from None


def _identity(pid: int) -> str | None:
    """The boot and start time of process ``pid`` (Linux ``/proc``): a pid reused after the holder
    died, or after a reboot, has another; None where ``/proc`` cannot tell."""
    try:
        boot = Path("/proc/sys/kernel/random/boot_id").read_text().strip()
        stat = Path(f"/proc/{pid}/stat").read_text()
        return f"{boot}:{stat.rsplit(')', 1)[1].split()[19]}"      # field 22, starttime
    except (OSError, IndexError):
        return None


def _alive(pid: int, identity: str | None = None) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:                  # another user's process
        pass
    return identity is None or _identity(pid) in (identity, None)


class JobLockedError(BlockingIOError):
    """Another process runs the job (an OSError: the command line prints it as one line)."""


class JobChangedError(OSError):
    """Another process ran the job with other inputs between this run's look at its folder and its
    start (an OSError: the command line prints it as one line)."""


def lock_holder(job_dir: Path) -> dict[str, Any] | None:
    """Who holds ``job_dir/lock`` (host, pid, start), if a live process does: any process on another
    host counts as live (only its owner can tell); on this host, a pid that no longer runs, or now
    names another process (another start time or boot), does not."""
    try:
        holder = json.loads((job_dir / LOCK).read_text())
    except FileNotFoundError:
        return None
    except (OSError, ValueError):            # being written: its writer is alive
        return {"host": "?", "pid": "?", "started_utc": "?"}
    alive = holder.get("host") != socket.gethostname() or _alive(int(holder.get("pid", -1)), holder.get("process"))
    return holder if alive else None


def describe_holder(holder: dict[str, Any]) -> str:
    """``process PID on HOST since TIME``: a lock's holder (:func:`lock_holder`) in one phrase."""
    return f"process {holder.get('pid')} on {holder.get('host')} since {holder.get('started_utc')}"


def _locked(job_dir: Path, holder: dict[str, Any]) -> JobLockedError:
    return JobLockedError(f"job {job_dir} is running in {describe_holder(holder)}; "
                          f"if that process has ended, delete {job_dir / LOCK}")


@contextmanager
def job_lock(job_dir: Path) -> Iterator[None]:
    """Hold ``job_dir/lock`` while the body runs.

    :raises JobLockedError: a live process holds it (:func:`lock_holder`); a lock of a dead process
        on this host is taken over.
    """
    path = job_dir / LOCK
    for _ in range(20):
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            if (holder := lock_holder(job_dir)) is not None:
                if holder.get("pid") != "?":
                    raise _locked(job_dir, holder) from None
                time.sleep(0.05)             # its writer is about to finish the file
                continue
            path.unlink(missing_ok=True)     # its holder died: take it over
            continue
        with os.fdopen(fd, "w") as f:
            json.dump({"host": socket.gethostname(), "pid": os.getpid(), "process": _identity(os.getpid()),
                       "started_utc": _utc()}, f)
        break
    else:
        raise _locked(job_dir, lock_holder(job_dir) or {})
    try:
        yield
    finally:
        path.unlink(missing_ok=True)


def _utc() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


def execute(job: Job, root: str, inputs: dict[str, Any] | None = None) -> dict[str, Any]:
    """Run one job in this process and write its result atomically (the worker's entry point).

    :param inputs: the job's inputs (:func:`agents.reproduce.keys.plan_inputs`; None: worked out
        here, the keys of the jobs it waits for read from their folders). A job done with these
        inputs is not run again; a folder of other inputs is set aside first.
    """
    import torch as th

    from agents.reproduce.report import git_commit

    th.set_num_threads(1)
    module, name = job.function.split(":")
    fn = getattr(importlib.import_module(module), name)
    job_dir = Path(root) / job.key
    if inputs is None:                   # called alone: reuse what run_jobs would reuse
        inputs = keys.plan_inputs([job], root)[job.key]
        found = keys.verdicts(root, [job], {job.key: inputs}, {job.key: load_result(root, job.key)})[job.key]
        if found.done:
            if found.state == "adopt":
                keys.record(job_dir, inputs, adopted=True)
            return load_result(root, job.key)            # type: ignore[return-value]
    if keys.verdict(root, job.key, inputs, load_result(root, job.key)).state in ("stale", "adopt"):
        if (holder := lock_holder(job_dir)) is not None:      # to run: a folder of other inputs goes aside
            raise _locked(job_dir, holder)
        keys.set_aside(root, job.key)
    job_dir.mkdir(parents=True, exist_ok=True)
    with job_lock(job_dir):
        done = load_result(root, job.key)
        found = keys.verdict(root, job.key, inputs, done)
        if found.state == "current" and done is not None:     # finished by another run meanwhile
            return done
        if found.state in ("stale", "adopt"):
            raise JobChangedError(f"job {job_dir} was run with other inputs by another process meanwhile; "
                                  "run again to set it aside")
        keys.record(job_dir, inputs)
        started, t0 = _utc(), time.perf_counter()
        result = dict(fn(job_dir=str(job_dir), **job.kwargs))
        result["job_wall_seconds"] = time.perf_counter() - t0
        result["job_started_utc"] = started
        result["job_commit"] = git_commit()                 # a reproduction may resume across commits
        atomic_write_text(result_path(root, job.key), json.dumps(result, indent=1))
    return result


def _ray_execute(job: Job, root: str, inputs: dict[str, Any], *after: Any) -> dict[str, Any]:
    return execute(job, root, inputs)    # ``after``: the results of the jobs it waits for (Ray resolves them first)


def _check_order(jobs: Sequence[Job], root: str, done: dict[str, Any]) -> None:
    """Every job's ``after`` jobs come earlier in the list, or have finished (in the list or not)."""
    seen: set[str] = set()
    for j in jobs:
        for a in j.after:
            if a not in seen and a not in done and (r := load_result(root, a)) is not None:
                done[a] = r
        missing = [a for a in j.after if a not in seen and a not in done]
        if missing:
            raise ValueError(f"job {j.key!r} waits for {missing[0]!r}, which is neither done nor earlier in the list")
        seen.add(j.key)


class _Progress:
    """One line per job that starts and ends (``log``, e.g. ``print`` to stderr; None: silent)."""

    def __init__(self, total: int, log: Callable[[str], None] | None) -> None:
        self.total, self.n, self.log = total, 0, log

    def started(self, key: str) -> None:
        if self.log is not None:
            self.log(f"jobs: started {key}")

    def finished(self, key: str, result: dict[str, Any]) -> None:
        self.n += 1
        if self.log is not None:
            self.log(f"jobs: [{self.n}/{self.total}] {key} done in {result.get('job_wall_seconds', 0.0) / 60:.1f} min")


def _pool(todo: Sequence[Job], root: str, workers: int, done: dict[str, dict[str, Any]], progress: _Progress,
          inputs: dict[str, dict[str, Any]]) -> None:
    """Run ``todo`` on ``workers`` processes, at most ``workers`` at once: whenever one is free it
    takes the first job in list order whose ``after`` jobs are done (the list order is the priority).
    A failed job stops new starts; the running ones finish (or stop at Ctrl-C and resume later)."""
    ctx = multiprocessing.get_context("spawn")
    pending = list(todo)
    with ProcessPoolExecutor(max_workers=min(workers, len(todo)), mp_context=ctx) as pool:
        running: dict[Future[dict[str, Any]], Job] = {}
        while pending or running:
            for j in [j for j in pending if all(a in done for a in j.after)][:workers - len(running)]:
                running[pool.submit(execute, j, root, inputs[j.key])] = j
                pending.remove(j)
                progress.started(j.key)
            finished, _ = wait(running, return_when=FIRST_COMPLETED)
            for f in finished:
                job = running.pop(f)
                if f.exception() is not None and progress.log is not None:
                    progress.log(f"jobs: {job.key} failed ({type(f.exception()).__name__}); waiting for the "
                                 f"{len(running)} running job(s) to end, starting no more")
                done[job.key] = f.result()
                progress.finished(job.key, done[job.key])


def run_jobs(jobs: Sequence[Job], root: str | os.PathLike[str], workers: int = 1,
             ray_address: str | None = None, log: Callable[[str], None] | None = None,
             inputs: dict[str, dict[str, Any]] | None = None) -> dict[str, dict[str, Any]]:
    """Run the jobs not done with their inputs of now, reuse the rest; returns every job's result by
    key. A job starts once the jobs of its ``after`` are done. A job finished with other inputs
    (:mod:`agents.reproduce.keys`) has its folder set aside and runs again.

    :param workers: local processes (spawn context); 1 runs the jobs in this process, in list order.
    :param ray_address: run on the Ray cluster at this address (``ray.init(address=...)``; a Ray
        instance this process has initialised already is used as it is). Needs the ``ray`` extra
        on every node, and ``root`` on a file system every node mounts (the workers write there).
    :param log: takes one line per job started and finished, and a count first (None: silent).
    :param inputs: the jobs' inputs by key (:func:`agents.reproduce.keys.plan_inputs`, whose
        ``known`` keys an experiment carries from one stage to the next); None: planned here.
    """
    names = [j.key for j in jobs]
    if len(set(names)) != len(names):
        raise ValueError("job keys must be unique")
    root = str(root)
    inputs = inputs if inputs is not None else keys.plan_inputs(jobs, root)
    found = {j.key: load_result(root, j.key) for j in jobs}
    verdicts = keys.verdicts(root, jobs, inputs, found)
    for j in jobs:                       # finished before keys, with matching arguments: keep it, record its key
        if verdicts[j.key].state == "adopt":
            keys.record(Path(root) / j.key, inputs[j.key], adopted=True)
    done = {k: r for k, r in found.items() if r is not None and verdicts[k].done}
    _check_order(jobs, root, done)
    todo = [j for j in jobs if j.key not in done]
    if not todo:
        return done
    for j in todo:                       # another run holds one: stop before starting anything
        if (holder := lock_holder(Path(root) / j.key)) is not None:
            raise _locked(Path(root) / j.key, holder)
    progress = _Progress(len(todo), log)
    stale = sum(verdicts[j.key].state == "stale" for j in todo)
    if log is not None:
        log(f"jobs: {len(jobs)} in all, {len(jobs) - len(todo)} done, {len(todo)} to run"
            + (f" ({stale} of them ran with other inputs: set aside as NAME.stale-KEY)" if stale else ""))
    if ray_address is not None:
        from agents.common.extras import require

        require("--ray", "ray", extra="ray")
        import ray

        if not ray.is_initialized():
            ray.init(address=ray_address)
        remote = ray.remote(num_cpus=1)(_ray_execute)
        refs: dict[str, Any] = {}
        for j in todo:
            refs[j.key] = remote.remote(j, root, inputs[j.key], *[refs[a] for a in j.after if a in refs])
            progress.started(j.key)                 # submitted: Ray starts it when its inputs are ready
        key_of = {ref: key for key, ref in refs.items()}
        waiting = list(refs.values())
        while waiting:
            ready, waiting = ray.wait(waiting, num_returns=1)
            done[key_of[ready[0]]] = ray.get(ready[0])
            progress.finished(key_of[ready[0]], done[key_of[ready[0]]])
    elif workers <= 1:
        for j in todo:
            progress.started(j.key)
            done[j.key] = execute(j, root, inputs[j.key])
            progress.finished(j.key, done[j.key])
    else:
        _pool(todo, root, workers, done, progress, inputs)
    return done

"""``swarm-hrl reproduce EXPERIMENT --status``: where a reproduction stands, without running or
writing anything.

The experiment's function runs as it would, but on a context whose ``run`` only looks at the job
folders: a job is done (its ``result.json``, with the input key its inputs give now), stale (done
or started with other inputs, and what changed: a run sets it aside and runs it again;
:mod:`agents.reproduce.keys`), running (a live holder of its lock), partial (a folder with
checkpoints, and how far they got) or to run. Stages that need the results of an unfinished one
(an evaluation needs its trained model) are listed once that one is done.
"""

from __future__ import annotations

import json
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agents.itm.generations import latest_generation
from agents.reproduce.common import Context
from agents.reproduce.jobs import Job, describe_holder, load_result, lock_holder
from agents.reproduce.keys import Verdict, read_recorded, verdicts


class _Stop(Exception):
    """The status has reached a stage that is not done (or the end)."""


def job_progress(job_dir: Path) -> str:
    """How far a job's own checkpoints got: an ITM run's phase (and cross-training episodes), the
    end-to-end baseline's world steps, its warm start included; "" when it has none."""
    state, latest = job_dir / "run" / "state.json", latest_generation(job_dir / "checkpoint")
    try:
        if state.exists():
            s = json.loads(state.read_text())
            crossing = s.get("phase") in ("cross", "done")
            episodes = f", {s.get('cross_episodes', 0)} cross-training episodes" if crossing else ""
            return f"phase {s.get('phase')}{episodes}"
        if latest is not None:
            c = json.loads((latest / "checkpoint.json").read_text())
            meta = c.get("meta", {})
            steps = int(c["num_timesteps"]) + int(meta.get("warm_start_steps") or 0) * int(meta.get("n_envs") or 0)
            return f"checkpoint at {steps} of {meta.get('env_steps')} world steps"
    except (OSError, ValueError, KeyError):
        return "checkpoint unreadable"
    return ""


def job_state(root: Path, job: Job, v: Verdict, r: dict[str, Any] | None) -> tuple[str, str, dict[str, Any] | None]:
    """(state, detail, result) of one job of verdict ``v`` (:func:`agents.reproduce.keys.verdicts`)
    and result ``r``: ``done`` (with its result), ``stale``, ``running``, ``partial`` or ``to run``."""
    job_dir = root / job.key
    if v.done and r is not None:
        adopted = ", ran before input keys" if v.state == "adopt" or (read_recorded(root, job.key) or {}).get(
            "adopted") else ""
        return "done", f"{(r.get('job_wall_seconds') or 0.0) / 60:.1f} min, commit {str(r.get('job_commit'))[:7]}" \
            f"{adopted}", r
    if (holder := lock_holder(job_dir)) is not None:
        return "running", "; ".join(x for x in (describe_holder(holder), job_progress(job_dir)) if x), None
    if v.state == "stale":
        return "stale", f"{v.reason}: runs again", None
    if job_dir.exists():
        return "partial", job_progress(job_dir), None
    return "to run", f"after {', '.join(job.after)}" if job.after else "", None


@dataclass
class StatusContext(Context):
    """A :class:`Context` that records the state of each job instead of running it."""

    rows: list[tuple[str, str, str]] = field(default_factory=list)
    complete: bool = False

    def run(self, jobs: Sequence[Job]) -> dict[str, dict[str, Any]]:
        inputs = self.plan(jobs)
        found = {j.key: load_result(self.jobs_root, j.key) for j in jobs}
        judged = verdicts(self.jobs_root, jobs, inputs, found)
        states = [job_state(self.jobs_root, j, judged[j.key], found[j.key]) for j in jobs]
        self.rows += [(state, j.key, detail) for j, (state, detail, _) in zip(jobs, states, strict=True)]
        if any(result is None for _, _, result in states):
            raise _Stop
        res = {j.key: result for j, (_, _, result) in zip(jobs, states, strict=True) if result is not None}
        self.results.update(res)
        return res

    def finish(self, extra: dict[str, Any] | None = None) -> Path:
        self.complete = True
        raise _Stop


def status_lines(ctx: StatusContext, experiment_fn: Any) -> list[str]:
    """Run ``experiment_fn`` on ``ctx`` (its tables go to a temporary folder) and describe its jobs."""
    with tempfile.TemporaryDirectory() as tmp:
        ctx.out = Path(tmp)
        try:
            experiment_fn(ctx)
        except _Stop:
            pass
    counts = {s: sum(r[0] == s for r in ctx.rows) for s in ("done", "stale", "running", "partial", "to run")}
    head = f"{ctx.experiment}: " + ", ".join(f"{n} {s}" for s, n in counts.items() if n) + " (jobs listed so far)"
    tail = ("every job is done: a run writes the tables without training" if ctx.complete
            else "the stages after the last one listed need its results: they are listed once it is done")
    width = max((len(r[1]) for r in ctx.rows), default=0)
    return [head, *(f"  {state:8} {key:{width}}  {detail}".rstrip() for state, key, detail in ctx.rows), tail]

"""``swarm-hrl reproduce EXPERIMENT``: the paper's Tables II-III and Figs. 4-10, one command each.

Each experiment trains what it needs as independent jobs (:mod:`agents.reproduce.jobs`: a local
process pool, or Ray with ``ray_address``; a finished job is reused while its inputs, arguments
and code, are unchanged (:mod:`agents.reproduce.keys`), so an interrupted run resumes and a rerun
with nothing changed trains nothing), evaluates with :mod:`agents.evaluation`, and writes CSV,
Markdown, PNG and ``manifest.json`` (seeds, budgets, package versions, commit, wall time, input
keys) under ``out/EXPERIMENT/``.
The job folders live under ``jobs_root`` (default ``out/jobs``), shared by the experiments: table3
reuses table2's V20 runs, the figures reuse theirs.

- ``table2``, ``table3``: :mod:`agents.reproduce.tables`;
- ``fig4``, ``fig5``, ``fig7``, ``fig8``, ``fig9``: :mod:`agents.reproduce.curves`;
- ``fig6``, ``fig10``: :mod:`agents.reproduce.figures`.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path

from agents.reproduce import curves, figures, tables
from agents.reproduce.common import Context
from agents.reproduce.status import StatusContext, status_lines
from agents.reproduce.tasks import DEFAULT_PRESET, Budget
from swarm_gym.scenario import scenario_name

#: experiment name -> its function
EXPERIMENTS: dict[str, Callable[[Context], list[Path]]] = {
    "table2": tables.table2, "table3": tables.table3, "fig4": curves.fig4, "fig5": curves.fig5,
    "fig6": figures.fig6, "fig7": curves.fig7, "fig8": curves.fig8, "fig9": curves.fig9, "fig10": figures.fig10,
}


def reproduce(experiment: str, quick: bool = False, seeds: Sequence[int] = (0, 1, 2), workers: int = 1,
              ray_address: str | None = None, out: str | os.PathLike[str] = "results",
              jobs_root: str | os.PathLike[str] | None = None, preset: str = DEFAULT_PRESET,
              sizes: Sequence[str] | None = None) -> list[Path]:
    """Run one experiment; returns the files it wrote.

    :param experiment: one of :data:`EXPERIMENTS`.
    :param quick: tiny budgets (seconds per job; for tests and a first look), else the ITM preset's.
    :param seeds: training seeds (curves and tables show the mean and spread over them).
    :param workers: local worker processes for the jobs.
    :param ray_address: run the jobs on this Ray cluster instead.
    :param out: results folder; the experiment writes ``out/EXPERIMENT/``.
    :param jobs_root: job folders (default ``out/jobs``).
    :param preset: ITM budget preset of a full run (:data:`agents.itm.config.PRESETS`; default
        ``"method"``: the paper's E_pu and E_pl with E_c = 30, as the method's results were trained).
    :param sizes: only these of the experiment's sizes (its training sizes; table3's test sizes), e.g.
        to run a full table one size per sitting; None: all of them.
    """
    ctx = _context(Context, experiment, quick, seeds, workers, ray_address, out, jobs_root, preset, sizes)
    return EXPERIMENTS[experiment](ctx)


def status(experiment: str, quick: bool = False, seeds: Sequence[int] = (0, 1, 2),
           out: str | os.PathLike[str] = "results", jobs_root: str | os.PathLike[str] | None = None,
           preset: str = DEFAULT_PRESET, sizes: Sequence[str] | None = None) -> list[str]:
    """Where a reproduction with these arguments stands (:mod:`agents.reproduce.status`): one line
    per job, done, stale, running, partial or to run; nothing runs and nothing is written."""
    ctx = _context(StatusContext, experiment, quick, seeds, 1, None, out, jobs_root, preset, sizes, mkdir=False)
    return status_lines(ctx, EXPERIMENTS[experiment])


def _context(cls: type[Context], experiment: str, quick: bool, seeds: Sequence[int], workers: int,
             ray_address: str | None, out: str | os.PathLike[str], jobs_root: str | os.PathLike[str] | None,
             preset: str, sizes: Sequence[str] | None, mkdir: bool = True) -> Context:
    if experiment not in EXPERIMENTS:
        raise ValueError(f"unknown experiment {experiment!r}; choose from {', '.join(EXPERIMENTS)}")
    seeds = [int(s) for s in seeds]
    if not seeds or len(set(seeds)) != len(seeds) or min(seeds) < 0:
        raise ValueError(f"seeds must be distinct integers >= 0, got {seeds}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    target = Path(out) / experiment
    if mkdir:
        target.mkdir(parents=True, exist_ok=True)
    return cls(experiment, target, Path(jobs_root) if jobs_root is not None else Path(out) / "jobs",
               Budget.make(quick, preset), seeds, workers, ray_address,
               None if sizes is None else [scenario_name(str(s)) for s in sizes])


__all__ = ["EXPERIMENTS", "reproduce", "status"]

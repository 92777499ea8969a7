"""The reproduction's jobs that train the learned baselines (:data:`agents.reproduce.tasks.LEARNERS`),
apart from the ITM runs, on the ITM run's world-step budget.

A job's input key covers the modules this one imports (:mod:`agents.reproduce.keys`): an edit of
the method's training code leaves these jobs done.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from agents.baselines.e2e_drl import train_e2e
from agents.baselines.e2e_ppo import itm_wall_budget, train_e2e_ppo

#: checkpoints of the end-to-end baseline per run in a reproduction (it resumes from the last)
E2E_CHECKPOINTS = 5


def e2e_job(job_dir: str, scenario: str, env_steps: int, seed: int, overrides: dict[str, Any],
            warm_start: str | None = None, itm_run: str | None = None) -> dict[str, Any]:
    """Train (or resume) the end-to-end baseline for ``env_steps`` world steps into ``job_dir``,
    behaviour-cloning ``warm_start`` first (aimed at the nearest evader) when it is given."""
    train_e2e(scenario, env_steps, seed, out_dir=job_dir, checkpoint_every=max(1, env_steps // E2E_CHECKPOINTS),
              resume=True, warm_start=warm_start, **overrides)
    config = json.loads((Path(job_dir) / "config.json").read_text())
    return {"model": str(Path(job_dir) / "model.zip"), "env_steps": env_steps, "warm_start": warm_start,
            "trained_steps": config["trained_steps"], "wall_seconds": config["wall_seconds"]}


def e2e_ppo_job(job_dir: str, scenario: str, env_steps: int, seed: int, overrides: dict[str, Any],
                warm_start: str | None = None, itm_run: str | None = None) -> dict[str, Any]:
    """Train (or resume) the practitioner's end-to-end baseline (PPO with shared parameters,
    :func:`agents.baselines.e2e_ppo.train_e2e_ppo`) into ``job_dir`` for the wall-clock seconds
    that the full method's run ``itm_run`` took (:func:`~agents.baselines.e2e_ppo.itm_wall_budget`),
    from scratch (``env_steps`` and ``warm_start`` are the other learners' budget and teacher: unused)."""
    if itm_run is None:
        raise ValueError("e2e_ppo_job: itm_run (the full method's run folder, whose seconds are the budget) is needed")
    wall = itm_wall_budget(itm_run)
    result = train_e2e_ppo(scenario, seed, out_dir=job_dir, wall_seconds=wall, overrides=overrides, resume=True)
    return {**result, "model": str(Path(job_dir) / "model.zip"), "warm_start": None, "budget_seconds": wall,
            "itm_run": itm_run}

"""The reproduction's ITM training jobs (:mod:`agents.reproduce.jobs`): pre-train the full method
once per (scenario, seed), and train or cross-train each ITM row from it.

Every job function takes ``job_dir`` and JSON arguments and returns a JSON dict. A job's input key
covers the modules this one imports (:mod:`agents.reproduce.keys`): the method's training code, not
the baselines' or the evaluation's.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from agents.baselines.e2e_drl import itm_env_steps
from agents.itm.branch import cross_train_from, pretrain_only
from agents.itm.config import make_config
from agents.itm.run import train_itm


def pretrain_job(job_dir: str, scenario: str, preset_name: str, seed: int, fields: dict[str, Any]) -> dict[str, Any]:
    """Pre-train (or resume pre-training) both layers of the full method in ``job_dir/run``, for the
    runs that branch from it (:mod:`agents.itm.branch`)."""
    config = make_config(preset_name, "none", scenario=scenario, **fields)
    run = pretrain_only(config, Path(job_dir) / "run", seed)
    return {"run": str(run), "state": json.loads((run / "state.json").read_text())}


def itm_job(job_dir: str, scenario: str, preset_name: str, ablation: str, seed: int,
            fields: dict[str, Any], pretrained: str | None = None, keep: str = "both") -> dict[str, Any]:
    """Train (or resume) one ITM run in ``job_dir/run``; with ``pretrained`` (a :func:`pretrain_job`
    folder of the same seed) it starts from a copy of those pre-trained layers, ``keep``
    (:func:`agents.itm.branch.keeps`): ``"both"`` and only cross-trains, or the ``"lower"`` one and
    runs its own phase 1 first."""
    out = Path(job_dir) / "run"
    if pretrained is None:
        run = train_itm(scenario, preset_name, ablation, seed, out, resume=True, **fields)
    else:
        config = make_config(preset_name, ablation, scenario=scenario, **fields)
        run = cross_train_from(pretrained, out, config, seed, keep)
    if run.state.phase != "done":           # a job's result marks it finished: never for a run that is not
        raise RuntimeError(f"{out}: the ITM run stopped in phase {run.state.phase!r} at "
                           f"{run.state.cross_episodes} of {run.config.e_c} cross-training episodes")
    return {"run": str(out), "state": run.state.to_json(), "env_steps": itm_env_steps(run.config),
            "pretrained": pretrained}

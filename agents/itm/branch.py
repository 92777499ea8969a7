"""Sharing pre-trained layers between ITM runs that differ only in cross-training.

The ablations of the paper's Figs. 5, 7 and 9 (HRL/IMVE, fixed H, ITM/UL, ITM/LL) change
cross-training or skip a pre-training phase, never how a phase pre-trains. Phases 1 and 2 of
Algorithm 1 are deterministic for a seed, so such a run can start from a copy of the seed's
pre-trained folder (:func:`pretrain_only`) instead of pre-training again: the same layers at a
fraction of the cost (a pre-training is about 60 % of a paper-preset run's time on V10-V15).

A variant that changes only phase 1 (the paper's candidate rows under the same imitation, for
example) keeps the seed's lower pre-training alone (``keep="lower"``): phase 2, the longer one, is
not run again, and the branch runs phase 1 and cross-training.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import TYPE_CHECKING, Any

from agents.common.json_files import read_json_object
from agents.itm.config import ITMConfig
from agents.itm.run_state import STATE_FILE, RunState
from swarm_gym.io import atomic_write_text

if TYPE_CHECKING:
    from agents.itm.run import ITMRun

#: ITMConfig fields that shape phase 2, the lower pre-training
LOWER_PRETRAIN_FIELDS = ("scenario", "e_pl", "lower_envs", "lower_warm_start", "lower_warm_start_steps",
                         "lower_warm_start_updates", "overrides", "lower_action_head")
#: ITMConfig fields that shape phase 1, the upper pre-training
UPPER_PRETRAIN_FIELDS = ("scenario", "e_pu", "upper_random_start", "upper_select_every", "upper_select_instances",
                         "n_instances", "overrides", "features", "upper_pretrain", "imitation_iterations",
                         "imitation_games", "imitation_updates")
#: ITMConfig fields that shape phases 1 and 2; runs that agree on them (and on the scenario) have
#: the same pre-trained layers for a seed
PRETRAIN_FIELDS = tuple(dict.fromkeys(LOWER_PRETRAIN_FIELDS + UPPER_PRETRAIN_FIELDS))
#: what :func:`branch` can keep of a pre-trained folder
KEEP = ("both", "lower")
#: what a branch leaves behind of the pre-trained folder: cross-training's own files
_NOT_COPIED = ("cross", "tb", "wins_*", "upper.zip", "lower.zip", "cross_curve.*", "h_history.csv", "h_over_time.png",
               "cross_guard.json")


def pretraining(config: ITMConfig) -> dict[str, Any]:
    """The part of ``config`` that shapes the pre-trained layers (:data:`PRETRAIN_FIELDS`)."""
    data = config.to_json()
    return {k: data[k] for k in PRETRAIN_FIELDS}


def shares_pretraining(config: ITMConfig, reference: ITMConfig) -> bool:
    """Whether ``config`` can branch (:func:`branch`) from the pre-trained folder of ``reference``
    (a configuration that runs both phases): the same :data:`PRETRAIN_FIELDS`, and at least one phase to
    take from it."""
    return (reference.pretrain_upper and reference.pretrain_lower and (config.pretrain_upper or config.pretrain_lower)
            and pretraining(config) == pretraining(reference))


def pretrain_only(config: ITMConfig, out: str | Path, seed: int) -> Path:
    """Run (or resume) the pre-training phases of ``config`` (1 and 2, less a phase it skips) in
    ``out``; cross-training is left to branches."""
    from agents.itm.run import ITMRun

    ITMRun(config, out, seed=seed).run(resume=True, until_episodes=0)
    return Path(out)


def branch(pretrained: str | Path, out: str | Path, config: ITMConfig, keep: str = "both") -> Path:
    """A new ITM folder ``out`` for ``config`` holding the pre-trained layers of ``pretrained``
    (less a phase that ``config`` skips: ``pretrain_upper`` / ``pretrain_lower`` false), ready for
    ``ITMRun(config, out, seed).run(resume=True)`` to cross-train. An existing ``out`` is kept.

    :param keep: ``"both"`` layers, or the ``"lower"`` one alone: ``out`` then runs phase 1 of its
        own (``config`` may differ in :data:`UPPER_PRETRAIN_FIELDS`) before cross-training.
    :raises ValueError: ``pretrained`` has not finished pre-training, was pre-trained with other
        :data:`PRETRAIN_FIELDS` (with ``keep="lower"``: :data:`LOWER_PRETRAIN_FIELDS`) than
        ``config``'s, or skipped a phase that ``config`` takes from it.
    """
    if keep not in KEEP:
        raise ValueError(f"keep must be one of {', '.join(KEEP)}, got {keep!r}")
    if keep == "lower" and not (config.pretrain_upper and config.pretrain_lower):
        raise ValueError("keep='lower' runs phase 1 again on the kept lower layer: config must take both phases "
                         "(pretrain_upper and pretrain_lower true)")
    pretrained, out = Path(pretrained), Path(out)
    if out.exists():
        return out
    state_path = pretrained / STATE_FILE
    state = RunState.from_json(read_json_object(state_path, "run state")) if state_path.exists() else None
    if state is None or state.phase not in ("cross", "done"):
        raise ValueError(f"{pretrained} has not finished pre-training (state.json phase must be 'cross' or 'done')")
    theirs = read_json_object(pretrained / "config.json", "run config")
    ours = pretraining(config)
    # a folder written before a field existed has that field's default
    defaults = ITMConfig().to_json()
    fields = PRETRAIN_FIELDS if keep == "both" else LOWER_PRETRAIN_FIELDS
    taken = ("pretrain_upper", "pretrain_lower") if keep == "both" else ("pretrain_lower",)
    differ = sorted(k for k in fields if theirs.get(k, defaults[k]) != ours[k])
    differ += [k for k in taken if getattr(config, k) and not theirs.get(k, True)]
    if differ:
        raise ValueError(f"{pretrained} was pre-trained with other settings: {', '.join(differ)}")
    skip = list(_NOT_COPIED)
    skip += [] if config.pretrain_upper and keep == "both" else ["upper_pretrain"]
    skip += [] if config.pretrain_lower else ["lower_pretrain"]
    tmp = out.with_name(out.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    shutil.copytree(pretrained, tmp, ignore=shutil.ignore_patterns(*skip))
    kept_seconds = {k: v for k, v in state.wall_seconds.items() if k != "cross" and (keep == "both" or k == "lower")}
    # the pre-training's state, less everything cross-training recorded (checkpoint, guard)
    RunState(phase="cross" if keep == "both" else "upper", cross_episodes=0, wall_seconds=kept_seconds,
             seed=state.seed, extra=state.extra).write(tmp / STATE_FILE)
    atomic_write_text(tmp / "config.json", json.dumps(config.to_json(), indent=2))
    if keep == "lower":
        from agents.itm.pretraining import mark_lower_kept

        mark_lower_kept(tmp, float(kept_seconds.get("lower", 0.0)))
    tmp.rename(out)
    return out


def keeps(config: ITMConfig, reference: ITMConfig) -> str:
    """What a branch of ``config`` can keep of ``reference``'s pre-trained folder: ``"both"``
    layers (:func:`shares_pretraining`), or the ``"lower"`` one where only phase 1 differs.

    :raises ValueError: it can keep neither."""
    if shares_pretraining(config, reference):
        return "both"
    theirs, ours = pretraining(reference), pretraining(config)
    if (config.pretrain_upper and config.pretrain_lower and reference.pretrain_lower
            and all(theirs[k] == ours[k] for k in LOWER_PRETRAIN_FIELDS)):
        return "lower"
    raise ValueError("the configuration shares no pre-trained layer with the reference: "
                     + ", ".join(k for k in PRETRAIN_FIELDS if theirs[k] != ours[k]))


def cross_train_from(pretrained: str | Path, out: str | Path, config: ITMConfig, seed: int, keep: str = "both",
                     until_episodes: int | None = None) -> ITMRun:
    """:func:`branch` ``out`` from ``pretrained`` (kept if it exists) and run or resume what is
    left of it (with ``until_episodes = 0``: its own phase 1 at most); a finished run is returned
    as it is."""
    from agents.itm.run import ITMRun

    return ITMRun(config, branch(pretrained, out, config, keep), seed=seed).run(resume=True,
                                                                               until_episodes=until_episodes)


__all__ = ["LOWER_PRETRAIN_FIELDS", "PRETRAIN_FIELDS", "UPPER_PRETRAIN_FIELDS", "branch", "cross_train_from", "keeps",
           "pretrain_only", "pretraining", "shares_pretraining"]

"""Phases 1 and 2 of the integration training method (Algorithm 1, lines 1-11): the upper
pre-training, the lower pre-training, and both at once in two processes (:func:`pretrain`, which
:meth:`ITMRun.run <agents.itm.run.ITMRun.run>` calls with the run's setup and state).

``python -m agents.itm.pretraining --upper-phase OUT SEED VERBOSE TB`` is the second process of
:func:`pretrain_in_parallel`. It reports its episodes in ``upper_pretrain/progress.json``
(:class:`~agents.common.progress.ProgressFile`), which the parent prints a line of at each tenth
when the run shows progress. Its last act is ``upper_pretrain/done.json`` (its seconds and the
model's sha256): a resumed parallel pre-training whose upper phase had finished keeps that layer
and reruns only the lower phase (:func:`finished_upper_seconds`).
"""

from __future__ import annotations

import contextlib
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback

from agents.common.interrupt import (
    INTERRUPTED_EXIT,
    Interrupted,
    stop_child,
    stop_on_signal,
    stop_requested,
    stop_when_orphaned,
    wait_for_child,
)
from agents.common.progress import ProgressFile, ProgressLines
from agents.deploy.model_files import file_sha256
from agents.itm.config import ITMConfig
from agents.itm.run_state import STATE_FILE, RunSetup, RunState
from swarm_gym.io import atomic_write_text
from swarm_gym.scenario import resolve

#: written by the upper pre-training's process as it goes (its episodes, or its DAgger iterations)
UPPER_PROGRESS = "upper_pretrain/progress.json"


class ReportEpisodes(BaseCallback):
    """Report an SB3 run's finished episodes to a :class:`ProgressFile`."""

    def __init__(self, progress: ProgressFile) -> None:
        super().__init__()
        self.progress = progress
        self.episodes = 0

    def _on_step(self) -> bool:
        self.episodes += int(np.sum(self.locals["dones"]))
        self.progress.update(self.episodes)
        return True


def phase_upper(setup: RunSetup, progress: str | Path | None = None) -> None:
    """Phase 1: the upper layer on ``SwarmAlloc-v0`` for E_pu episodes (lines 1-5), with the
    held-out selection of ``upper_select_every`` when it is set; or, with ``upper_pretrain =
    "imitation"``, DAgger of the threshold rule (:func:`agents.itm.imitation.imitate_upper`).

    :param progress: the :class:`~agents.common.progress.ProgressFile` to report its episodes
        (DAgger: its iterations) in (None: none)."""
    from agents.itm.selection import WinRateSelection
    from agents.upper.pretrain import pretrain_upper

    cfg = setup.config
    if not cfg.pretrain_upper:
        return
    scenario = resolve(cfg.scenario, **cfg.overrides)
    if cfg.upper_pretrain == "imitation":
        from agents.itm.imitation import imitate_upper

        report = ProgressFile(progress, cfg.imitation_iterations + 1, "iterations") if progress else None
        imitate_upper(scenario, seed=setup.seed, iterations=cfg.imitation_iterations, games=cfg.imitation_games,
                      updates=cfg.imitation_updates, horizon=cfg.truncation_rule().h_min,
                      out_dir=setup.out / "upper_pretrain", verbose=setup.verbose,
                      hyperparams={"policy_kwargs": cfg.upper_kwargs.get("policy_kwargs", {})},
                      tensorboard_log=setup.tb / "upper_pretrain", progress=report.update if report else None,
                      features=cfg.features)
        return
    selection = (WinRateSelection(scenario, cfg.upper_select_every, cfg.upper_select_instances)
                 if cfg.upper_select_every else None)
    callbacks: list[BaseCallback] = [selection] if selection else []
    if progress:
        callbacks.append(ReportEpisodes(ProgressFile(progress, cfg.e_pu, "episodes")))
    pretrain_upper(scenario, episodes=cfg.e_pu, n_instances=cfg.n_instances,
                   seed=setup.seed, out_dir=setup.out / "upper_pretrain", verbose=setup.verbose,
                   hyperparams={"policy_kwargs": cfg.upper_kwargs.get("policy_kwargs", {})},
                   env_kwargs={"random_start": cfg.upper_random_start}, tensorboard_log=setup.tb / "upper_pretrain",
                   progress_bar=setup.progress_bar, callbacks=callbacks or None)
    if selection is not None:
        selection.write_csv(setup.out / "upper_pretrain" / "selection.csv")


def phase_lower(setup: RunSetup) -> None:
    """Phase 2: the lower layer on ``SwarmPath-v0`` for E_pl episodes (lines 6-11)."""
    from agents.lower.pretrain import pretrain_lower

    cfg = setup.config
    if not cfg.pretrain_lower:
        return
    # the intercept head is the interception teacher already: its warm start is that teacher's or none
    warm = cfg.lower_warm_start if cfg.lower_action_head != "intercept" or cfg.lower_warm_start is None else "intercept"
    pretrain_lower(cfg.scenario, episodes=cfg.e_pl, n_envs=cfg.lower_envs,
                   seed=setup.seed, out_dir=setup.out / "lower_pretrain", progress_bar=setup.progress_bar,
                   action_head=cfg.lower_action_head, warm_start=warm, verbose=setup.verbose,
                   warm_start_steps=cfg.lower_warm_start_steps, warm_start_updates=cfg.lower_warm_start_updates,
                   tensorboard_log=setup.tb / "lower_pretrain", **cfg.overrides)


#: written by the upper pre-training's process once its model is saved
UPPER_DONE = "upper_pretrain/done.json"
#: written by a branch that keeps a finished lower pre-training (:func:`agents.itm.branch.branch`, ``keep="lower"``)
LOWER_KEPT = "lower_pretrain/kept.json"


def _mark(out: Path, record: str, seconds: float) -> None:
    """Write the ``record`` of a pre-trained layer in ``out``: its seconds and the sha256 of the
    model beside it (``record``'s folder holds ``model.zip``)."""
    model = (out / record).parent / "model.zip"
    atomic_write_text(out / record, json.dumps({"seconds": seconds, "model_sha256": file_sha256(model)}, indent=2))


def _recorded_seconds(out: Path, record: str) -> float | None:
    """The seconds of ``record`` (:func:`_mark`) if it names the model that is there, else None."""
    path = out / record
    model = path.parent / "model.zip"
    if not (path.is_file() and model.is_file()):
        return None
    try:
        data = json.loads(path.read_text())
        seconds = float(data["seconds"])
    except (ValueError, KeyError, TypeError):
        return None
    return seconds if data.get("model_sha256") == file_sha256(model) else None


def mark_upper_done(out: Path, seconds: float) -> None:
    """Record a finished upper pre-training in ``out``: its seconds and its model's sha256."""
    _mark(out, UPPER_DONE, seconds)


def finished_upper_seconds(out: Path) -> float | None:
    """The seconds of the upper pre-training in ``out`` if it finished (``done.json`` names the
    model that is there), else None. Phase 1 is deterministic for a seed and independent of phase
    2, so a resumed run that keeps it has the layer a rerun would give."""
    return _recorded_seconds(out, UPPER_DONE)


def mark_lower_kept(out: Path, seconds: float) -> None:
    """Record in ``out`` that its lower pre-training was kept from another run: its seconds there
    and its model's sha256."""
    _mark(out, LOWER_KEPT, seconds)


def kept_lower(out: Path) -> bool:
    """Whether ``out`` holds a kept lower pre-training (:func:`mark_lower_kept`) whose model is the
    one recorded: its phase 1 then runs alone, and phase 2 not at all."""
    return _recorded_seconds(out, LOWER_KEPT) is not None


def pretrain(setup: RunSetup, state: RunState, resumed: bool) -> None:
    """Phases 1 and 2 (in turn, or at once with ``parallel_pretrain``) from the phase ``state`` is
    in, each phase's seconds counted and the state written after each; a phase that a resumed run
    finds unfinished starts again from scratch, without the files of its interrupted try (a
    finished upper phase of a parallel pre-training is kept: ``upper_pretrain/done.json``). A lower
    phase that a branch kept (``lower_pretrain/kept.json``) is not run again.

    :raises Interrupted: Ctrl-C in a pre-training (it wrote nothing; the state names its phase)."""
    cfg, path = setup.config, setup.out / STATE_FILE
    lower_kept = kept_lower(setup.out)                   # a branch that runs phase 1 alone
    both = cfg.pretrain_upper and cfg.pretrain_lower and not lower_kept
    if state.phase == "upper" and cfg.parallel_pretrain and both:
        kept = finished_upper_seconds(setup.out) if resumed else None
        clear_unfinished(setup, resumed, *(() if kept is not None else ("upper_pretrain",)), "lower_pretrain")
        with state.timed("pretrain"):
            pretrain_in_parallel(setup, state, kept)
        state.phase = "cross"
        state.write(path)
    if state.phase == "upper":
        clear_unfinished(setup, resumed, "upper_pretrain")
        with state.timed("upper"):
            phase_upper(setup)
        state.phase = "cross" if lower_kept else "lower"
        state.write(path)
    if state.phase == "lower" and not stop_requested():
        clear_unfinished(setup, resumed, "lower_pretrain")
        with state.timed("lower"):
            phase_lower(setup)
        state.phase = "cross"
        state.write(path)


def clear_unfinished(setup: RunSetup, resumed: bool, *phases: str) -> None:
    """Remove what an interrupted try of these pre-training phases left (model folder, and the
    TensorBoard folder when it lies in the run folder: another root may be shared), so that
    the rerun's files are those of an uninterrupted run."""
    if not resumed:
        return
    own_tb = setup.out.resolve() in setup.tb.resolve().parents
    for name in phases:
        for folder in (setup.out / name, *([setup.tb / name] if own_tb else [])):
            if folder.is_dir():
                shutil.rmtree(folder)


def pretrain_in_parallel(setup: RunSetup, state: RunState, upper_done: float | None = None) -> None:
    """Phases 1 and 2 at once: the upper pre-training in a second process, the lower here; with
    ``upper_done`` (the seconds of a kept, finished phase 1: :func:`finished_upper_seconds`) only
    the lower one. Each phase's seconds go to ``state``.

    Algorithm 1's two pre-trainings share nothing (lines 1-5 and 6-11), and each seeds its own
    model, so the layers are those of the sequential run (tests/test_itm_batched.py)."""
    if upper_done is not None:
        if setup.verbose:
            print(f"keeping the finished upper pre-training in {setup.out / 'upper_pretrain'}; rerunning the lower one")
        with state.timed("lower"):
            phase_lower(setup)
        state.add_seconds("upper", upper_done)
        return
    # a fresh interpreter (not multiprocessing's spawn, which re-runs the caller's __main__ module)
    cmd = [sys.executable, "-m", "agents.itm.pretraining", "--upper-phase", str(setup.out), str(setup.seed),
           str(setup.verbose), str(setup.tb)]
    with subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) as upper:
        try:
            with child_progress(setup):
                with state.timed("lower"):
                    phase_lower(setup)
                out, err = wait_for_child(upper)
        except BaseException:               # Ctrl-C (Interrupted) or a failure here: stop the child too
            stop_child(upper)
            raise
    if stop_requested() or upper.returncode == INTERRUPTED_EXIT:
        raise Interrupted("the upper layer's pre-training (in a second process) stopped on request")
    if upper.returncode != 0:
        raise RuntimeError(f"the upper pre-training (in a second process) failed: {err.strip().splitlines()[-1:]}")
    seconds = float(out.strip().splitlines()[-1])
    state.add_seconds("upper", seconds)


def child_progress(setup: RunSetup) -> contextlib.AbstractContextManager[object]:
    """While the upper pre-training runs in its second process: a line at each tenth of its
    episodes (with the run's ``progress_bar``), read from the file it writes."""
    if not setup.progress_bar:
        return contextlib.nullcontext()
    return ProgressLines(setup.out / UPPER_PROGRESS, "upper pre-training (second process)")


def upper_phase_job(out: str, seed: int, verbose: int, tensorboard_log: str | None = None) -> float:
    """The second process of :func:`pretrain_in_parallel`: phase 1 with the run's saved
    configuration and TensorBoard root; its seconds."""
    th.set_num_threads(1)
    config = ITMConfig(**json.loads((Path(out) / "config.json").read_text()))
    tb = Path(tensorboard_log) if tensorboard_log is not None else Path(out) / "tb"
    t0 = time.perf_counter()
    phase_upper(RunSetup(config, Path(out), seed=seed, tb=tb, verbose=verbose), progress=Path(out) / UPPER_PROGRESS)
    seconds = time.perf_counter() - t0
    mark_upper_done(Path(out), seconds)
    return seconds


if __name__ == "__main__":
    if len(sys.argv) != 6 or sys.argv[1] != "--upper-phase":
        sys.exit("usage: python -m agents.itm.pretraining --upper-phase OUT SEED VERBOSE TB "
                 "(agents.itm.pretraining.pretrain_in_parallel runs it)")
    with stop_on_signal():                      # SIGINT (from the parent or the terminal): stop, write nothing
        stop_when_orphaned()                    # ... and so if the parent is killed outright
        try:
            seconds = upper_phase_job(sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), sys.argv[5])
        except Interrupted:
            sys.exit(INTERRUPTED_EXIT)
    print(seconds)

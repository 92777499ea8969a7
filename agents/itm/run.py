"""The integration training method (ITM) of UQ-HRL: Algorithm 1 of the paper (Sec. IV-D).

Three phases, each checkpointed so that an interrupted run resumes where it stopped:

Phases 1 and 2 are in :mod:`agents.itm.pretraining`, cross-training's parts in
:mod:`agents.itm.cross`; the run's setup and its ``state.json`` are typed in :mod:`agents.itm.run_state`:

1. pre-train the upper layer (:class:`~agents.upper.IMVEDQN`) on ``SwarmAlloc-v0`` for E_pu
   episodes (lines 1-5, :func:`agents.upper.pretrain.pretrain_upper`);
2. pre-train the lower layer (:class:`~agents.lower.MADDPG`) on ``SwarmPath-v0`` for E_pl
   episodes (lines 6-11, :func:`agents.lower.pretrain.pretrain_lower`);
3. cross-train both on ``SwarmHRL-v0`` for E_c episodes (lines 12-26): the upper model learns the
   options wrapper's decisions with the eq. 22 reward; the embedded lower model acts with a little
   exploration noise, every lower step is stored in its replay buffer and it trains on its own
   schedule (:class:`LowerCrossTrainer`); :class:`~agents.upper.callbacks.EnsembleCallback` trains the
   ensemble M_phi and rewrites H (eq. 21) before every option.

Ablations (paper Sec. V-D/V-E): ``ITM/UL`` skips the upper pre-training, ``ITM/LL`` the lower,
``ITM/UL&LL`` both; ``H13``/``H16``/``H19`` fix H; ``noIMVE`` keeps the ensemble for H but drops
the IMVE loss (the paper's HRL/IMVE).

Artefacts under ``out``: ``state.json`` (phase, counters), ``upper_pretrain/``, ``lower_pretrain/``,
``cross/`` (models, replay buffers, callback state; after an early stop ``resume.npz`` and
``resume.json``, the rest of what an exact resume needs, :mod:`agents.itm.resume`), ``upper.zip``
and ``lower.zip`` (final models),
``h_history.csv`` + ``h_over_time.png`` (the paper's Fig. 8), ``cross_curve.csv/png`` (Fig. 5-style
learning curve), ``tb/`` (TensorBoard: ``upper_pretrain/``, ``lower_pretrain/``, ``cross/``,
``lower_cross/``; another root with ``tensorboard_log``), ``config.json``.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.callbacks import CallbackList
from stable_baselines3.common.logger import configure
from stable_baselines3.common.utils import ConstantSchedule
from stable_baselines3.common.vec_env import VecEnv, VecMonitor

import swarm_gym  # noqa: F401  (registers the envs)
from agents.common import plots
from agents.common.buffer_files import save_buffer
from agents.common.extras import require_tensorboard
from agents.common.interrupt import Interrupted, stop_requested
from agents.common.json_files import read_json_object
from agents.deploy.model_files import file_sha256, load_layer, load_run_buffer
from agents.itm import generations, pretraining
from agents.itm import resume as resume_state
from agents.itm.config import ABLATIONS, PRESETS, ITMConfig, make_config, parse_overrides
from agents.itm.cross import (
    CrossTrainingCallback,
    LowerCrossTrainer,
    ScaledReward,
    cross_buffer_sizes,
    decisions_per_episode,
)
from agents.itm.run_state import PHASES, STATE_FILE, RunSetup, RunState, check_state
from agents.lower import MADDPG
from agents.upper import IMVEDQN
from agents.upper.callbacks import EnsembleCallback
from swarm_gym.constants import H_FIXED
from swarm_gym.envs.hrl_vec import SwarmHRLVecEnv
from swarm_gym.io import atomic_write, atomic_write_text
from swarm_gym.scenario import resolve

__all__ = ["ABLATIONS", "PHASES", "PRESETS", "ITMConfig", "ITMRun", "make_config", "parse_overrides",
           "train_itm"]


class ITMRun:
    """One ITM run in a folder: phases, checkpoints, resume and artefacts."""

    def __init__(self, config: ITMConfig, out: str | Path, seed: int = 0, progress_bar: bool = False,
                 verbose: int = 0, tensorboard_log: str | Path | None = None) -> None:
        self.config = config
        self.out = Path(out)
        self.tb = Path(tensorboard_log) if tensorboard_log is not None else self.out / "tb"
        self.seed = int(seed)
        self.progress_bar = progress_bar
        self.verbose = verbose
        self.state = RunState(seed=self.seed)
        self.curve: list[tuple[Any, ...]] = []
        self.upper: IMVEDQN | None = None
        self.lower: MADDPG | None = None
        self.lower_trainer: LowerCrossTrainer | None = None
        self.ens_cb: EnsembleCallback | None = None
        self.env: VecEnv | None = None
        self.cross_cb: CrossTrainingCallback | None = None
        self.until: int | None = None
        self._last_pass_steps: int | None = None      # upper steps when the last cross-training pass ended
        #: called with the cross-training episodes in all after each one (a caller's progress display)
        self.on_episode: Callable[[int], None] | None = None

    # ---- setup and state -------------------------------------------------------------------
    @property
    def setup(self) -> RunSetup:
        """What the phases read of the run (:mod:`agents.itm.pretraining`)."""
        return RunSetup(self.config, self.out, self.seed, self.tb, self.verbose, self.progress_bar)

    @property
    def state_path(self) -> Path:
        return self.out / STATE_FILE

    def save_state(self) -> None:
        self.state.write(self.state_path)

    def load_state(self) -> bool:
        if not self.state_path.exists():
            return False
        state = read_json_object(self.state_path, "run state")
        saved = read_json_object(self.out / "config.json", "run config")
        if saved != self.config.to_json():
            raise ValueError(f"--resume: the configuration differs from the one in {self.out / 'config.json'}")
        self.state = RunState.from_json(check_state(state, self.state_path, self.config.e_c))
        return True

    # ---- phases ----------------------------------------------------------------------------
    def run(self, resume: bool = False, until_episodes: int | None = None) -> ITMRun:
        """Run the phases not yet done; with ``until_episodes`` stop cross-training after that many
        episodes in all (a budgeted run), leaving a checkpoint that ``resume=True`` continues
        exactly (:mod:`agents.itm.resume`); with ``until_episodes = 0`` cross-training does not
        start, so a resumed run is the run that was never stopped."""
        require_tensorboard()                   # before the folder: a missing writer leaves nothing behind
        self.until = until_episodes
        self.out.mkdir(parents=True, exist_ok=True)
        if resume and self.load_state():
            if self.verbose:
                print(f"resuming {self.out} at phase {self.state.phase}")
        else:
            if self.state_path.exists():
                raise ValueError(f"{self.out} holds a run already; pass resume=True (--resume) or another folder")
            atomic_write_text(self.out / "config.json", json.dumps(self.config.to_json(), indent=2))
            self.save_state()
        th.set_num_threads(1)
        try:
            pretraining.pretrain(self.setup, self.state, resumed=resume)
        except Interrupted:                     # Ctrl-C in a pre-training: it wrote nothing, --resume reruns it
            self.save_state()
            return self
        if self.state.phase == "cross" and not stop_requested() and self.cross_target > 0:
            with self.state.timed("cross"):
                self.phase_cross()
            while self._bound_ran_out():
                self._close_env()
                with self.state.timed("cross"):
                    self.phase_cross()
            if self.state.cross_episodes >= self.config.e_c:
                self.state.phase = "done"
            self.save_state()
        return self

    @property
    def cross_target(self) -> int:
        """The cross-training episodes this call of :meth:`run` goes to: E_c, or ``until_episodes``."""
        return self.config.e_c if self.until is None else min(self.config.e_c, self.until)

    def _bound_ran_out(self) -> bool:
        """Whether cross-training ended short of its target for want of budget (not on a stop
        request), with an exact checkpoint to go on from; an error if the last pass took no step."""
        target = self.cross_target
        done, steps = self.state.cross_episodes, self.state.upper_timesteps
        if done >= target or stop_requested() or not self.state.resume_sha256:
            return False
        if steps == self._last_pass_steps:
            raise RuntimeError(f"{self.out}: cross-training stopped at {done} of {target} episodes and a further "
                               "pass took no step")
        self._last_pass_steps = steps
        if self.verbose:
            print(f"cross-training: the bound on upper decisions ran out at {done} of {target} episodes; going on")
        return True

    def _close_env(self) -> None:
        if self.env is not None:
            self.env.close()
            self.env = None

    # ---- cross-training --------------------------------------------------------------------
    def _make_env(self) -> VecEnv:
        """The options wrapper of ``n_worlds`` worlds on the run's pool of training instances; with
        one world it plays as ``SwarmHRL-v0`` in an ``InstancePool`` (tests/test_itm_batched.py)."""
        cfg = self.config
        pool = np.random.default_rng(self.seed).integers(0, 2**31 - 1, cfg.n_instances)
        env: VecEnv = VecMonitor(SwarmHRLVecEnv(            # episode returns unscaled
            cfg.n_worlds, cfg.scenario, lower_policy=self.lower_trainer, lower_step_callback=self.lower_trainer,
            path_weight=cfg.round_path_weight, outcome_reward=cfg.outcome_reward, allo_weight=cfg.round_allo_weight,
            arrival_penalty=cfg.arrival_penalty, end_on_loss=cfg.end_on_loss, features=cfg.features,
            seed=self.seed + 2, instance_seeds=pool, **cfg.overrides))
        if cfg.upper_reward_scale != 1.0:
            env = ScaledReward(env, cfg.upper_reward_scale)
        return env

    def _buffer_sizes(self) -> tuple[int, int]:
        """(lower, upper) replay capacities of cross-training, the upper one at most ``buffer_size``."""
        cfg = self.config
        sc = resolve(cfg.scenario, **cfg.overrides)
        return cross_buffer_sizes(cfg.e_c, cfg.n_worlds, sc.max_steps, sc.n_pursuers, cfg.truncation_rule().h_min,
                                  upper_cap=cfg.upper_hyperparameters().buffer_size)

    def _build_lower(self, cross: Path, resume: bool) -> None:
        cfg = self.config
        path = cross / "lower.zip"
        if not (resume and path.exists()):
            path = self.out / "lower_pretrain" / "model.zip"
        if path.exists():
            self.lower = load_layer(path, "lower")
        else:                                         # ITM/LL: a fresh lower model
            from swarm_gym.envs.path import SwarmPathVecEnv

            self.lower = MADDPG("MlpPolicy", SwarmPathVecEnv(1, cfg.scenario, seed=self.seed, **cfg.overrides),
                                seed=self.seed,
                                policy_kwargs=dict(share_actor="level"))
        if cfg.lower_batch_size is not None:
            self.lower.batch_size = cfg.lower_batch_size
        if not cfg.lower_cross_actor:                 # critics only: the actors never take a step
            self.lower.actor_warmup_updates = 2**62
        if cfg.lower_learning_rate is not None:
            self.lower.learning_rate, self.lower.lr_schedule = cfg.lower_learning_rate, ConstantSchedule(
                cfg.lower_learning_rate)
        self.lower_trainer = LowerCrossTrainer(self.lower, cfg.lower_train_freq, cfg.lower_gradient_steps,
                                               cfg.lower_noise, buffer_size=self._buffer_sizes()[0],
                                               seed=self.seed + 3)
        if resume:
            load_run_buffer(self.lower, cross / "lower_buffer.npz", self.out,
                            (self.state.buffer_sha256 or {}).get("lower_buffer.npz"))
            self.lower_trainer.steps = int(self.state.lower_steps or 0)
            self.lower_trainer.updates = int(self.state.lower_updates or 0)
        self.lower.set_logger(configure(str(self.tb / "lower_cross"), ["tensorboard"]))

    def _build_upper(self, cross: Path, resume: bool) -> None:
        cfg = self.config
        use_ensemble = cfg.use_imve or cfg.fixed_h is None
        hp = cfg.upper_hyperparameters()             # upper_kwargs over IMVEDQN's defaults
        kwargs = dict(cfg.upper_kwargs)
        kwargs["buffer_size"] = self._buffer_sizes()[1]
        if not cfg.use_imve:
            kwargs["imve_coef"] = 0.0
        if not cfg.cross_train_upper:                 # acts (nearly) greedily, collects data, no Q updates
            eps = float(hp.exploration_final_eps)
            kwargs.update(gradient_steps=0, exploration_initial_eps=eps, exploration_final_eps=eps)
        if cfg.option_discount == "option":
            from agents.upper.buffers import OptionDictReplayBuffer

            kwargs["replay_buffer_class"] = OptionDictReplayBuffer
            kwargs["replay_buffer_kwargs"] = dict(gamma=float(hp.gamma), h_ref=float(cfg.truncation_rule().h_base))
        if resume and (cross / "upper.zip").exists():
            self.upper = load_layer(cross / "upper.zip", "upper", env=self.env,
                                    **{k: kwargs[k] for k in ("train_freq",) if k in kwargs})
            load_run_buffer(self.upper, cross / "upper_buffer.npz", self.out,
                            (self.state.buffer_sha256 or {}).get("upper_buffer.npz"))
        else:
            self.upper = IMVEDQN("SwarmQPolicy", self.env, use_ensemble=use_ensemble, seed=self.seed,
                                 truncation_kwargs=cfg.truncation, ensemble_kwargs=cfg.ensemble,
                                 verbose=self.verbose, **kwargs)
            pre = self.out / "upper_pretrain" / "model.zip"
            if pre.exists():
                self.upper.policy.load_state_dict(load_layer(pre, "upper").policy.state_dict())
        pre = self.out / "upper_pretrain" / "model.zip"
        if self.upper.anchor_coef > 0 and pre.exists():    # the anchor: the pre-trained allocation
            self.upper.set_anchor(load_layer(pre, "upper").q_net)
        self.upper.set_logger(configure(str(self.tb / "cross"), ["tensorboard", "csv"]))

    def phase_cross(self) -> None:
        cfg = self.config
        found = generations.current_generation(self.out, self.state)
        resume = found is not None
        cross = found if found is not None else self.out / "cross"
        self._build_lower(cross, resume)
        self.env = self._make_env()
        self._build_upper(cross, resume)
        self.ens_cb = EnsembleCallback(fixed_h=cfg.fixed_h, min_transitions=cfg.upper_hyperparameters().learning_starts)
        if resume:
            self._load_callback_state(cross)
            if cfg.fixed_h is None:
                for world, h in self.ens_cb.last_h.items():
                    if world < cfg.n_worlds:
                        self.env.env_method("set_interaction_step", h, indices=[world])
        target = self.cross_target
        self.cross_cb = cross_cb = CrossTrainingCallback(self, target)
        sc = resolve(cfg.scenario, **cfg.overrides)
        per_episode = decisions_per_episode(sc.max_steps, sc.n_pursuers, cfg.truncation_rule().h_min)
        saved = self.state.resume_sha256 if resume else None
        if saved:                             # an early stop's checkpoint: continue exactly (agents/itm/resume.py)
            arrays, rest = resume_state.read(cross, saved)
            resume_state.restore(self, cross_cb, arrays, rest)
            cross_cb.count_pending()
            resume_state.restore_logs(self, rest)
            budget = int(rest["total_timesteps"]) - self.upper.num_timesteps
        # an upper bound on upper steps (decisions, over all worlds) up to E_c episodes (also for a
        # budgeted run, whose exploration schedule is then the full run's); the callback stops
        # the run: a world ends an episode within about `per_episode` decisions, so ceil(left / B)
        # episodes of every world suffice. Re-allocations on a lost target (end_on_loss) add rounds
        # beyond it; a run whose bound ran out first goes on from its exact checkpoint with a fresh
        # bound for the episodes left (ITMRun.run; docs/differences.md)
        left = cfg.e_c - self.state.cross_episodes
        if not saved or budget <= 0:
            budget = per_episode * cfg.n_worlds * -(-left // cfg.n_worlds)
        if target - self.state.cross_episodes > 0:
            if cross_cb.step_unfinished:      # never: its pending episodes reach E_c, and count_pending stops there
                raise RuntimeError(f"{cross}: the checkpoint's step was not finished; it cannot go on training")
            self.upper.learn(budget, callback=CallbackList([self.ens_cb, cross_cb]), reset_num_timesteps=not resume)
        cross_cb.bar.close()                  # the episodes' bar (SB3's would count decisions against the bound)
        # stopped early (Ctrl-C, until_episodes) at the end of a step: a checkpoint to resume exactly from
        self.checkpoint(exact=self.state.cross_episodes < cfg.e_c and self.upper._last_obs is not None)
        self.write_artifacts()
        if self.state.cross_episodes >= cfg.e_c:
            atomic_write(self.out / "upper.zip", lambda tmp: self.upper.save(tmp))
            atomic_write(self.out / "lower.zip", lambda tmp: self.lower.save(tmp))
            if cfg.cross_guard_instances and (self.out / "upper_pretrain" / "model.zip").exists():
                from agents.itm.selection import guard_final_upper

                self.state.cross_guard = guard_final_upper(self.out, cfg.cross_guard_instances)
                if self.state.cross_guard["kept"] == "pre":
                    self.upper.policy.load_state_dict(load_layer(self.out / "upper.zip", "upper").policy.state_dict())

    # ---- checkpoints and artefacts ---------------------------------------------------------
    def checkpoint(self, exact: bool = False) -> None:
        """Models, replay buffers, callback state and counters; with ``exact`` (between two steps,
        after an early stop) also what an exact resume needs (:mod:`agents.itm.resume`)."""
        assert self.upper is not None and self.lower is not None and self.ens_cb is not None
        cb, cross_cb = self.ens_cb, self.cross_cb
        written: dict[str, Any] = {}

        def write(folder: Path) -> None:
            self.upper.save(folder / "upper.zip")
            save_buffer(self.upper.replay_buffer, folder / "upper_buffer.npz")
            self.lower.save(folder / "lower.zip")
            save_buffer(self.lower.replay_buffer, folder / "lower_buffer.npz")
            # plain writes: the folder is flushed and renamed whole (generations.write_generation)
            (folder / "callback.json").write_text(json.dumps({**cb.counters(), "curve": self.curve}), encoding="utf-8")
            written["buffers"] = {n: file_sha256(folder / n) for n in ("upper_buffer.npz", "lower_buffer.npz")}
            written["resume"] = (resume_state.write(folder, *resume_state.capture(self, cross_cb))
                                 if exact and cross_cb is not None else None)

        n = (self.state.cross_generation or 0) + 1
        folder = generations.write_generation(self.out / "cross", n, write)
        state = self.state
        state.cross_generation, state.buffer_sha256, state.resume_sha256 = n, written["buffers"], written["resume"]
        state.lower_steps = self.lower_trainer.steps if self.lower_trainer else 0
        state.lower_updates = self.lower_trainer.updates if self.lower_trainer else 0
        state.upper_timesteps = int(self.upper.num_timesteps)
        self.save_state()                     # the switch: state.json now names the new folder
        generations.prune(self.out / "cross", folder.name)
        if self.verbose:
            print(f"checkpoint: {self.state.cross_episodes} cross-training episodes")

    def _load_callback_state(self, cross: Path) -> None:
        data = json.loads((cross / "callback.json").read_text())
        self.ens_cb.load_counters(data)
        self.curve = [tuple(x) for x in data["curve"]]

    def write_artifacts(self) -> None:
        """h_history.csv + h_over_time.png (Fig. 8), cross_curve.csv/png."""
        cb = self.ens_cb
        assert cb is not None
        plots.write_csv(self.out / "h_history.csv", ["upper_timestep", "H", "V_hat"], cb.h_history)
        plots.write_csv(self.out / "cross_curve.csv", ["episode", "upper_timestep", "return", "win", "captures",
                                                       "arrivals"], self.curve)
        plots.save_h_over_time(self.out / "h_over_time.png", cb.h_history, self.config.fixed_h or H_FIXED,
                               self.config.scenario)
        plots.save_cross_curve(self.out / "cross_curve.png", self.curve, self.config.scenario)


def train_itm(scenario: str = "V10", preset: str = "quick", ablation: str = "none", seed: int = 0,
              out: str | Path = "runs/itm", resume: bool = False, progress_bar: bool = False, verbose: int = 0,
              until_episodes: int | None = None, tensorboard_log: str | Path | None = None,
              **overrides: Any) -> ITMRun:
    """Run (or resume) the integration training method; returns the run (see :meth:`ITMRun.run`).

    ``overrides`` are ITMConfig fields (e.g. ``e_c=10``); ``tensorboard_log`` is the TensorBoard
    root (default ``out/tb``)."""
    config = make_config(preset, ablation, scenario=scenario, **overrides)
    run = ITMRun(config, out, seed=seed, progress_bar=progress_bar, verbose=verbose, tensorboard_log=tensorboard_log)
    return run.run(resume=resume, until_episodes=until_episodes)

"""End-to-end DRL baseline (paper Sec. V-B 4): one multi-agent policy with no allocation layer,
trained with MADDPG on an observation of all evaders, after Qu et al.'s DRL pursuit-evasion
strategy [qu2023pursuit].

The pursuers' actors map their own observation straight to eq. 8's actions: SwarmPursuit
(:class:`~swarm_gym.envs.pursuit.SwarmPursuitVecEnv`) shows each pursuer every evader, nearest
first, beside eq. 7's own, neighbour and obstacle terms, and pays eq. 13 with r_int measured to
the nearest evader. MADDPG is the lower layer's algorithm (:class:`~agents.lower.MADDPG`, eqs.
14-15: decentralised actors, centralised critics), trained on the same environment-step budget
as an ITM run (:func:`itm_env_steps`).

What is simplified: Qu et al. train on a USV pursuit-evasion task with their own reward terms
(distance, capture, collision); here the reward is eq. 13 with the nearest evader as r_int's
target (no layer allocates one), so the comparison with UQ-HRL is on the same reward. Actors are
shared per ability level (``share_actor="level"``), so the model plays larger swarms; there it
sees the ``n_slots`` nearest evaders (n_slots = the training swarm's J). No warm start, anchor or
residual head (the paper's plain tanh actor); the critic targets are scaled by 0.05 as in the
lower pre-training (rewards of about -5 per pursuer-step). Results: docs/reproduction.md
and docs/results.md (a docstring carries no numbers).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.vec_env import VecMonitor

from agents.common.buffer_files import save_buffer
from agents.common.json_files import read_json_object
from agents.deploy.model_files import file_sha256, load_layer, load_run_buffer
from agents.inference import lean_lower
from agents.itm import generations
from agents.itm.config import ITMConfig
from agents.lower import MADDPG
from agents.lower.pretrain import (
    WARM_START_BUDGET,
    EpisodeCurveCallback,
    behaviour_clone,
    save_learning_curve,
    teacher_policy,
)
from swarm_gym.engine import SwarmEngine
from swarm_gym.envs.pursuit import SwarmPursuitVecEnv
from swarm_gym.io import atomic_write, atomic_write_text
from swarm_gym.observe import EVADER_SLOT_DIM, OWN_COLUMNS, all_evaders_observation
from swarm_gym.policies import GreedyPursuit, clipped_action_velocity
from swarm_gym.scenario import resolve
from swarm_gym.validation import check_int

#: MADDPG arguments of :func:`train_e2e` unless ``model_kwargs`` sets them: Table I's learning
#: rate, batch and buffer (MADDPG's defaults), the paper's exploration schedule 0.3 -> 0.05, and
#: the lower pre-training's critic target scale
E2E_MODEL_DEFAULTS: dict[str, Any] = dict(reward_scale=0.05, noise_std=0.3, noise_std_final=0.05)
#: world steps per MADDPG update of the end-to-end baseline: the reference implementation's (Lowe et
#: al.'s MADDPG updates every 100 environment steps); ``train_freq`` is this over the worlds of a
#: vector step (12 with 8 worlds). One update per vector step cost 12 times as much and won no more
#: (docs/notebook/2026-12-22-reproduction-cost.md)
E2E_UPDATE_EVERY = 100


def itm_env_steps(config: ITMConfig) -> dict[str, int]:
    """The environment-step budget of an ITM run, per phase and in all: world steps (one engine
    step of one world, every agent moving once), at most.

    - ``upper``: phase 1 by imitation (``upper_pretrain="imitation"``, the default) plays the rule's
      games and then ``imitation_iterations`` rounds of DAgger games, ``imitation_games`` games of
      up to T_l steps each: ``(imitation_iterations + 1) * imitation_games * T_l``; by eq. 4
      (``"eq4"``), the allocation rounds simulate no steps of their own, but SwarmAlloc-v0 advances
      each round's world by up to ``upper_random_start`` steps of greedy pursuit:
      ``e_pu * upper_random_start``;
    - ``lower``: E_pl episodes of T_l steps in each of ``lower_envs`` worlds, plus the warm start's
      teacher roll-outs (the teacher's vector steps in :data:`~agents.lower.pretrain.WARM_START_BUDGET`);
    - ``cross``: E_c episodes of at most T_l steps, plus the episodes the other ``n_worlds - 1``
      worlds of batched cross-training have under way when the E_c-th ends.

    Phases an ablation skips count 0. T_l is the scenario's ``max_steps`` after ``overrides``. The
    cross-training's guard (its selection games, :mod:`agents.itm.selection`) is not counted: it
    chooses between two trained models and trains neither.
    """
    if not isinstance(config, ITMConfig):
        raise ValueError(f"config must be an ITMConfig, got {type(config).__name__}")
    horizon = resolve(config.scenario, **config.overrides).max_steps
    if not config.pretrain_upper:
        upper = 0
    elif config.upper_pretrain == "imitation":
        upper = (config.imitation_iterations + 1) * config.imitation_games * horizon
    else:
        upper = config.e_pu * config.upper_random_start
    lower = 0
    if config.pretrain_lower:
        warm = 0
        if config.lower_warm_start:
            warm = config.lower_warm_start_steps or WARM_START_BUDGET[config.lower_warm_start][0]
        lower = config.lower_envs * (config.e_pl * horizon + warm)
    cross = (config.e_c + config.n_worlds - 1) * horizon
    return {"upper": upper, "lower": lower, "cross": cross, "total": upper + lower + cross}


def nearest_as_target(obs: np.ndarray) -> np.ndarray:
    """Eq. 7's observation (..., 16) from the end-to-end one (..., 12 + 4 n_slots): the nearest
    evader (the first slot) in the allocated target's columns, so that a lower-layer teacher can
    act on it."""
    obs = np.asarray(obs)
    if obs.shape[-1] < OWN_COLUMNS.size + EVADER_SLOT_DIM:
        raise ValueError(f"end-to-end observation needs >= {OWN_COLUMNS.size + EVADER_SLOT_DIM} columns, "
                         f"got shape {obs.shape}")
    out = np.zeros((*obs.shape[:-1], 16), dtype=obs.dtype)
    k = OWN_COLUMNS.size
    out[..., OWN_COLUMNS] = obs[..., :k]
    out[..., 2:4] = obs[..., k:k + 2]                    # relative position / POS_SCALE
    out[..., 10:12] = obs[..., k + 2:k + 4]              # velocity
    return out


class NearestTargetTeacher:
    """A lower-layer teacher (:mod:`agents.lower.teachers`) that pursues each pursuer's nearest
    evader: the end-to-end baseline's warm start, the same teacher as UQ-HRL's lower layer with
    the nearest evader for the allocated one."""

    def __init__(self, teacher: Any) -> None:
        self.teacher = teacher

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return self.teacher(nearest_as_target(obs))


#: the folder of :func:`train_e2e`'s checkpoint inside ``out_dir``
CHECKPOINT = "checkpoint"
BUFFER_FILE = "buffer.npz"


class _Checkpoints(BaseCallback):
    """Every ``every`` world steps, :func:`save_checkpoint`; stops the training at ``until``."""

    def __init__(self, out: Path, every: int | None, curve: EpisodeCurveCallback, meta: dict[str, Any],
                 until: int | None, seconds: Any) -> None:
        super().__init__()
        self.out, self.every, self.curve, self.meta, self.until = out, every, curve, meta, until
        self.seconds = seconds                   # () -> the training's seconds so far, earlier sittings included
        self.next: int | None = None

    def _on_step(self) -> bool:
        if self.every is None:
            return True
        if self.next is None:
            self.next = (self.num_timesteps // self.every + 1) * self.every
        if self.num_timesteps >= self.next or (self.until is not None and self.num_timesteps >= self.until):
            save_checkpoint(self.model, self.out, self.curve.rows, self.meta, self.seconds())
            self.next = (self.num_timesteps // self.every + 1) * self.every
        return self.until is None or self.num_timesteps < self.until


def save_checkpoint(model: MADDPG, out_dir: Path, rows: list[Any], meta: dict[str, Any], seconds: float) -> Path:
    """``out_dir/checkpoint/gen-N/``: the model, its replay buffer and ``checkpoint.json`` (the world
    steps so far, the learning curve, the settings, the buffer's sha256), written whole into a new
    folder that one rename makes current (:func:`~agents.itm.generations.write_generation`), so a
    kill between two files leaves the previous checkpoint. A crash checkpoint: it lies inside a
    step, before SB3 stores that step's transition."""
    ck = out_dir / CHECKPOINT

    def write(folder: Path) -> None:
        model.save(folder / "model.zip")
        save_buffer(model.replay_buffer, folder / BUFFER_FILE)
        data = dict(num_timesteps=int(model.num_timesteps), rows=[list(r) for r in rows], meta=meta, seconds=seconds,
                    buffer_sha256=file_sha256(folder / BUFFER_FILE))
        (folder / "checkpoint.json").write_text(json.dumps(data), encoding="utf-8")

    folder = generations.write_generation(ck, generations.generation_number(generations.latest_generation(ck)) + 1,
                                          write)
    generations.prune(ck, folder.name)
    return folder / "checkpoint.json"


def train_e2e(scenario: str = "V10", env_steps: int = 100_000, seed: int = 0, out_dir: str | Path | None = None,
              n_envs: int = 8, n_slots: int | None = None, net_arch: list[int] | None = None,
              model_kwargs: dict[str, Any] | None = None, verbose: int = 0, checkpoint_every: int | None = None,
              resume: bool = False, until_steps: int | None = None, warm_start: str | None = None,
              warm_start_steps: int | None = None, warm_start_updates: int | None = None, **overrides: Any) -> MADDPG:
    """Train the end-to-end baseline with MADDPG on SwarmPursuit for ``env_steps`` world steps.

    :param scenario: preset name.
    :param env_steps: the budget in world steps (:func:`itm_env_steps` of the ITM run it is
        compared with); rounded up to a whole vector step of ``n_envs`` worlds.
    :param seed: seed of the model and of the training worlds.
    :param out_dir: where ``model.zip``, ``learning_curve.csv/png`` and ``config.json`` go (None:
        write nothing).
    :param n_envs: worlds stepped together.
    :param n_slots: evader slots per observation row (default: the scenario's J).
    :param net_arch: hidden sizes of actors and critics (default MADDPG's [64, 64]).
    :param model_kwargs: MADDPG arguments over :data:`E2E_MODEL_DEFAULTS` and a ``train_freq`` of
        :data:`E2E_UPDATE_EVERY` world steps.
    :param warm_start: a lower-layer teacher (:data:`~agents.lower.pretrain.TEACHERS`, e.g.
        ``"intercept"``, UQ-HRL's) to behaviour-clone first, aimed at the nearest evader
        (:class:`NearestTargetTeacher`), with the lower pre-training's budget
        (:data:`~agents.lower.pretrain.WARM_START_BUDGET`); its roll-outs count in ``env_steps``.
        None (default): from scratch, as the paper describes the baseline.
    :param warm_start_steps, warm_start_updates: the warm start's vector steps and least-squares
        updates instead of its budget's.
    :param checkpoint_every: world steps between checkpoints in ``out_dir/checkpoint/``
        (:func:`save_checkpoint`; None: none).
    :param resume: continue from that checkpoint when there is one: the model, its replay buffer
        (read only when it is the file the checkpoint recorded), the learning curve, and the
        exploration schedule at its step; the worlds start new episodes. Settings other than the
        checkpoint's are refused.
    :param until_steps: stop after this many world steps, leaving a checkpoint (a budgeted run;
        ``resume=True`` continues it). The model is then not written as finished.
    :param overrides: ScenarioConfig overrides, e.g. ``max_steps=100``.
    """
    check_int("env_steps", env_steps)
    if checkpoint_every is not None:
        check_int("checkpoint_every", checkpoint_every)
    if (checkpoint_every is not None or resume or until_steps is not None) and out_dir is None:
        raise ValueError("train_e2e: checkpoint_every, resume and until_steps need out_dir")
    t0 = time.perf_counter()
    env = VecMonitor(SwarmPursuitVecEnv(check_int("n_envs", n_envs), scenario, n_slots=n_slots, seed=seed,
                                        **overrides))
    kwargs: dict[str, Any] = {**E2E_MODEL_DEFAULTS, "train_freq": max(1, round(E2E_UPDATE_EVERY / n_envs)),
                              **(model_kwargs or {})}
    policy_kwargs = dict(kwargs.pop("policy_kwargs", {}))
    policy_kwargs.setdefault("share_actor", "level")
    policy_kwargs.setdefault("action_head", "tanh")
    if net_arch is not None:
        policy_kwargs["net_arch"] = net_arch
    kwargs.setdefault("learning_starts", min(1256, max(n_envs, env_steps // 4)))
    kwargs.setdefault("batch_size", min(1256, max(32, env_steps // 4)))
    total = -(-env_steps // n_envs) * n_envs
    warm_steps = 0
    if warm_start is not None:
        warm_steps = check_int("warm_start_steps", warm_start_steps or WARM_START_BUDGET[warm_start][0])
        warm_updates = check_int("warm_start_updates", warm_start_updates or WARM_START_BUDGET[warm_start][1])
    if warm_steps * n_envs >= total:
        raise ValueError(f"env_steps {env_steps} leave nothing after the {warm_start!r} warm start's "
                         f"{warm_steps * n_envs} world steps")
    # the run stores at most ``total`` transitions: a buffer of that size samples as MADDPG's 10^6 does,
    # and a checkpoint writes no unused rows
    kwargs.setdefault("buffer_size", total + n_envs)
    meta = json.loads(json.dumps(dict(scenario=scenario, env_steps=env_steps, seed=seed, n_envs=n_envs, n_slots=n_slots,
                                      net_arch=net_arch, model_kwargs=kwargs, policy_kwargs=policy_kwargs,
                                      overrides=overrides, warm_start=warm_start, warm_start_steps=warm_steps),
                                 default=str))
    curve = EpisodeCurveCallback()
    before = 0.0                                 # seconds of earlier sittings
    latest = generations.latest_generation(Path(out_dir) / CHECKPOINT) if out_dir is not None else None
    if resume and latest is not None:
        ck = latest
        data = read_json_object(ck / "checkpoint.json", "end-to-end checkpoint")
        differ = sorted(k for k in meta if data["meta"].get(k) != meta[k])
        if differ:
            raise ValueError(f"train_e2e resume: {ck} was trained with other settings: {', '.join(differ)}")
        model = load_layer(ck / "model.zip", "lower", env=env)
        load_run_buffer(model, ck / BUFFER_FILE, out_dir, data.get("buffer_sha256"))
        model.num_timesteps = int(data["num_timesteps"])
        curve.rows = [tuple(r) for r in data["rows"]]
        before = float(data.get("seconds", 0.0))
        generations.prune(ck.parent, ck.name)     # what a checkpoint killed before its rename left
    else:
        model = MADDPG("MlpPolicy", env, policy_kwargs=policy_kwargs, seed=seed, verbose=verbose, **kwargs)
        if warm_start is not None:
            teacher = NearestTargetTeacher(teacher_policy(warm_start, resolve(scenario, **overrides)))
            behaviour_clone(model, teacher, env, steps=warm_steps, fit_updates=warm_updates, seed=seed)
    total -= warm_steps * n_envs              # the warm start's roll-outs are part of the budget
    done = int(model.num_timesteps)
    if done < total:      # the same learn() call as an uninterrupted run, its schedule over ``total`` steps
        saver = (_Checkpoints(Path(out_dir), checkpoint_every, curve, meta, until_steps,
                              lambda: before + time.perf_counter() - t0) if out_dir is not None else None)
        model.learn(total - done, callback=CallbackList([curve, *([saver] if saver else [])]),
                    reset_num_timesteps=done == 0 and warm_start is None)
    if out_dir is not None and model.num_timesteps >= total:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        atomic_write(out / "model.zip", lambda tmp: model.save(tmp))
        save_learning_curve(curve.rows, out)
        config = dict(scenario=scenario, env_steps=env_steps, warm_start=warm_start, seed=seed,
                      trained_steps=int(model.num_timesteps) + warm_steps * n_envs,
                      n_envs=n_envs, n_slots=env.venv.n_slots, overrides=overrides,  # type: ignore[attr-defined]
                      model_kwargs={k: v for k, v in kwargs.items() if isinstance(v, int | float | str | bool)},
                      wall_seconds=before + time.perf_counter() - t0)
        atomic_write_text(out / "config.json", json.dumps(config, indent=2))
    return model


class EndToEndPolicy:
    """The trained end-to-end baseline as a :class:`~agents.hrl.episode.SwarmPolicy`.

    Every step: build :func:`~swarm_gym.observe.all_evaders_observation` for all worlds and run the
    actors once (the lean forward of :mod:`agents.inference`, as UQ-HRL's lower layer): both
    timed as decisions (Ti.). The policy allocates nothing, so Re.'s r_int is measured against the
    greedy allocation of eq. 43 refreshed every H steps, as for the other policies without an
    allocation (:mod:`agents.evaluation.evaluate`); that reference is not timed.

    :param model: a :class:`MADDPG` trained by :func:`train_e2e` (or its policy).
    :param interaction_step: H of the reference allocation (default: the scenario's).
    """

    def __init__(self, model: Any, interaction_step: int | None = None) -> None:
        policy = getattr(model, "policy", model)
        obs_dim = int(policy.observation_space.shape[-1])
        if (obs_dim - OWN_COLUMNS.size) % EVADER_SLOT_DIM or obs_dim <= OWN_COLUMNS.size:
            raise ValueError(f"model observations must have 12 + 4 n_slots columns, got {obs_dim}")
        fwd = lean_lower(model)
        self._setup(fwd if fwd is not None else (lambda obs: policy.predict(obs, deterministic=True)[0]),
                    (obs_dim - OWN_COLUMNS.size) // EVADER_SLOT_DIM, interaction_step)

    def _setup(self, act: Any, n_slots: int, interaction_step: int | None) -> None:
        """The actors ``act(obs) -> actions`` on ``n_slots`` evader slots, and the reference allocation."""
        self._act, self.n_slots = act, n_slots
        self.decision_seconds = 0.0
        self._ref = GreedyPursuit(horizon=interaction_step, refresh_on_loss=False)

    @classmethod
    def load(cls, path: str | Path, interaction_step: int | None = None) -> EndToEndPolicy:
        """From a ``model.zip`` of :func:`train_e2e`, through the safe loader
        (:func:`~agents.deploy.model_files.load_layer`: nothing in the file runs).

        :raises ModelFileError: a missing, damaged or unsafe file (one line).
        """
        return cls(load_layer(path, "lower"), interaction_step)

    def reset(self, engine: SwarmEngine) -> None:
        self._ref.reset()

    def step(self, engine: SwarmEngine) -> tuple[np.ndarray, np.ndarray]:
        t0 = time.perf_counter()
        obs = all_evaders_observation(engine, self.n_slots)
        action = np.clip(np.asarray(self._act(obs), dtype=np.float64), -1.0, 1.0)
        vel = clipped_action_velocity(action, engine.p_vmax) * engine.p_active[..., None]
        self.decision_seconds += time.perf_counter() - t0
        return vel, self._ref.allocate(engine)


class NearestTeacherPolicy(EndToEndPolicy):
    """The end-to-end warm start's teacher itself as a policy: ``teacher``
    (:data:`~agents.lower.pretrain.TEACHERS`) aimed at each pursuer's nearest evader
    (:class:`NearestTargetTeacher`), on the observation the end-to-end actors see. What a clone of
    it can reach (``bench.e2e_warm_start``); Re. and Ti. as :class:`EndToEndPolicy`'s.
    """

    def __init__(self, teacher: str, scenario: Any, interaction_step: int | None = None) -> None:
        config = resolve(scenario) if isinstance(scenario, str) else scenario
        self._setup(NearestTargetTeacher(teacher_policy(teacher, config)), 1,   # it reads the nearest slot only
                    interaction_step)

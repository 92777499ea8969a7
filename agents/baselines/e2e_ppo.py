"""End-to-end DRL baseline as a practitioner would build it: SB3's PPO with one policy shared by
every pursuer, on the end-to-end observation, with a reward that pays captures and the outcome.

Why beside :mod:`agents.baselines.e2e_drl` (the paper's recipe, MADDPG on eq. 13 with r_int to the
nearest evader): that learner is paid for closing distance and avoiding contact, never for a
capture or a win, and it does not learn to capture. This one is the usual recipe for a
cooperative swarm with identical agents (MAPPO-style parameter sharing, Yu et al., 2022):

- every pursuer of every batched world is one env of a VecEnv
  (:class:`~swarm_gym.envs.pursuers.PursuerVecEnv`), so one PPO learns from all of them;
- its reward (:class:`~swarm_gym.rewards.PursuitRewards`) is the team's captures, arrivals and
  outcome, with a per-pursuer progress term toward its nearest evader;
- its features (:class:`~agents.baselines.ppo_policies.EvaderSetExtractor`) read the evader slots
  as a set, so the model trained on one swarm size plays every other one;
- its budget is UQ-HRL's wall-clock time (:func:`itm_wall_budget`), with as many world steps as
  that time buys, or a world-step budget.

:class:`EndToEndPPOPolicy` plays a trained model in :func:`agents.evaluation.evaluate` as every
other policy is played. Results: docs/results.md (a docstring carries no numbers).
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import VecMonitor
from torch import nn

from agents.baselines.e2e_drl import EndToEndPolicy
from agents.baselines.ppo_policies import EvaderSetExtractor
from agents.common import plots
from agents.common.errors import CorruptModelError
from agents.common.interrupt import Interrupted, stop_requested
from agents.common.json_files import read_json_object
from agents.common.threads import torch_threads
from agents.deploy.model_files import file_sha256, load_sb3_zip
from agents.itm import generations
from swarm_gym.engine import SwarmEngine
from swarm_gym.envs.pursuers import PursuerVecEnv
from swarm_gym.io import atomic_write, atomic_write_text
from swarm_gym.observe import EVADER_SLOT_DIM, OWN_COLUMNS
from swarm_gym.rewards import PursuitRewards
from swarm_gym.validation import check_int, check_number

#: PPO's settings unless ``ppo_kwargs`` sets them: SB3's defaults but for a rollout of 128 steps of
#: every pursuer (1,024 world steps with 8 V10 worlds), minibatches of 1,024 and 5 epochs (MAPPO's
#: large batches, few epochs), and a small entropy bonus (without one the Gaussian's mean left the
#: action bounds, where every sample clips alike and no gradient brings it back); the study's table
#: is in results/tune/
PPO_DEFAULTS: dict[str, Any] = dict(learning_rate=3e-4, n_steps=128, batch_size=1024, n_epochs=5, gamma=0.99,
                                    gae_lambda=0.95, ent_coef=1e-3, clip_range=0.2)
#: the PPO arguments a run may set: numbers only (a schedule is not a JSON value, and the safe
#: loader rebuilds constants only)
PPO_KEYS = ("learning_rate", "n_steps", "batch_size", "n_epochs", "gamma", "gae_lambda", "ent_coef", "clip_range",
            "vf_coef", "max_grad_norm", "target_kl")
#: the reward's weights unless ``reward`` sets them: PursuitRewards' defaults
REWARD_DEFAULTS: dict[str, float] = {f.name: f.default for f in dataclasses.fields(PursuitRewards)}
WIDTH = 64
N_WORLDS = 8
#: world steps between two checkpoints
CHECKPOINT_EVERY = 200_000
CHECKPOINT = "checkpoint"
TB_NAME = "E2E_PPO"
CURVE_HEADER = ["world_steps", "agent_steps", "wall_seconds", "episodes", "win_rate", "episode_return", "captures"]
#: the ITM phases whose seconds make UQ-HRL's training time
ITM_PHASES = ("lower", "upper", "cross")


def itm_wall_budget(run_dir: str | Path) -> float:
    """UQ-HRL's training seconds from an ITM run folder's ``state.json``: the sum of its ``lower``,
    ``upper`` and ``cross`` wall seconds.

    The two pre-trainings run at once, in two processes, so this sum counts their core-seconds,
    not the wall time that passed (the ``pretrain`` entry); PPO runs in one process on one
    thread, so this budget gives it one core for as long as UQ-HRL kept its cores busy.

    :raises ValueError: the file is missing or damaged, the run is not done, or a phase has no seconds.
    """
    path = Path(run_dir) / "state.json"
    state = read_json_object(path, "ITM run state")
    if state.get("phase") != "done":
        raise ValueError(f"{path}: phase must be 'done' for a training budget, got {state.get('phase')!r}")
    walls = state.get("wall_seconds")
    if not isinstance(walls, dict):
        raise CorruptModelError(f"{path}: wall_seconds must be an object of seconds by phase")
    return sum(check_number(f"{path}: wall_seconds.{k}", walls.get(k), minimum=0) for k in ITM_PHASES)


def resume_seed(seed: int, sitting: int) -> int:
    """The seed of a resumed sitting (its worlds, torch, the action space): a 31-bit draw from
    ``(seed, sitting)``, so that a resumed run does not replay the first sitting's instances (and
    almost surely none of the evaluation's or selection's small fixed seed ranges)."""
    return int(np.random.SeedSequence([seed, sitting]).generate_state(1)[0] >> 1)


def ppo_settings(ppo_kwargs: dict[str, Any]) -> dict[str, Any]:
    """:data:`PPO_DEFAULTS` with ``ppo_kwargs`` over them, every value checked to be a number."""
    unknown = sorted(set(ppo_kwargs) - set(PPO_KEYS))
    if unknown:
        raise ValueError(f"ppo_kwargs: {', '.join(unknown)} not allowed; choose from {', '.join(PPO_KEYS)}")
    out = {**PPO_DEFAULTS, **ppo_kwargs}
    for key, value in out.items():
        if key in ("n_steps", "batch_size", "n_epochs"):
            out[key] = check_int(key, value, minimum=2 if key == "batch_size" else 1)
        elif not (key == "target_kl" and value is None):
            out[key] = check_number(key, value, minimum=0)
    return out


def make_model(env: Any, seed: int, width: int, ppo: dict[str, Any], verbose: int = 0) -> PPO:
    """PPO with the set features (shared by actor and critic) and two hidden layers of ``width``."""
    policy_kwargs = dict(features_extractor_class=EvaderSetExtractor, features_extractor_kwargs=dict(width=width),
                         net_arch=dict(pi=[width, width], vf=[width, width]), activation_fn=nn.Tanh)
    return PPO("MlpPolicy", env, policy_kwargs=policy_kwargs, seed=seed, verbose=verbose, device="cpu", **ppo)


def reward_weights(reward: dict[str, float] | None) -> dict[str, float]:
    """:data:`REWARD_DEFAULTS` with ``reward`` over them (ValueError naming an unknown weight)."""
    unknown = sorted(set(reward or {}) - set(REWARD_DEFAULTS))
    if unknown:
        raise ValueError(f"reward: {', '.join(unknown)} not a weight; choose from {', '.join(REWARD_DEFAULTS)}")
    return {**REWARD_DEFAULTS, **(reward or {})}


def load_e2e_ppo(path: str | Path, env: Any = None) -> PPO:
    """A PPO model of :func:`train_e2e_ppo` from its zip, through the safe loader
    (:func:`~agents.deploy.model_files.load_sb3_zip`: nothing in the file runs; the one features
    extractor it may name is :class:`EvaderSetExtractor`).

    :raises ModelFileError: a missing, damaged or unsafe file (one line).
    """
    return load_sb3_zip(path, PPO, env=env, extractors=(EvaderSetExtractor,))


class RolloutCurve(BaseCallback):
    """One row of :data:`CURVE_HEADER` per rollout, from the worlds' ``world_episode`` infos, also
    logged to TensorBoard (``rollout/win_rate``, ``rollout/world_return``, ``time/world_steps``...).

    :param n_pursuers: envs per world (world steps = agent steps / I).
    :param seconds: ``() ->`` the run's training seconds so far, earlier sittings included.
    """

    def __init__(self, n_pursuers: int, seconds: Any, rows: list[list[float]] | None = None) -> None:
        super().__init__()
        self.n_pursuers, self.seconds = n_pursuers, seconds
        self.rows: list[list[float]] = rows or []
        self._episodes: list[dict[str, Any]] = []

    def _on_rollout_start(self) -> None:
        self._episodes = []

    def _on_step(self) -> bool:
        self._episodes.extend(i["world_episode"] for i in self.locals["infos"] if "world_episode" in i)
        return True

    def _on_rollout_end(self) -> None:
        eps = self._episodes
        win, ret, capt = (float(np.mean(v)) if eps else float("nan") for v in
                          ([e["outcome"] == 1 for e in eps], [e["return"] for e in eps], [e["captures"] for e in eps]))
        steps = int(self.num_timesteps)
        row = [steps // self.n_pursuers, steps, round(float(self.seconds()), 3), len(eps), win, ret, capt]
        self.rows.append(row)
        for key, value in zip(("time/world_steps", "time/wall_seconds", "rollout/win_rate", "rollout/world_return",
                               "rollout/captures"), (row[0], row[2], win, ret, capt), strict=True):
            if np.isfinite(value):
                self.logger.record(key, value)


def save_curve(rows: list[list[float]], out_dir: Path, scenario: str) -> None:
    """``training_curve.csv`` (:data:`CURVE_HEADER`) and ``training_curve.png``."""
    plots.write_csv(out_dir / "training_curve.csv", CURVE_HEADER, rows)
    cols = np.asarray(rows, dtype=np.float64).reshape(-1, len(CURVE_HEADER)).T
    plots.save_win_return_curve(out_dir / "training_curve.png", cols[0], cols[2], cols[4], cols[5],
                                f"End-to-end PPO on {scenario} (one point per rollout)")


def save_checkpoint(model: PPO, out_dir: Path, rows: list[list[float]], meta: dict[str, Any], seconds: float) -> Path:
    """``out_dir/checkpoint/gen-N/``: ``model.zip`` and ``checkpoint.json`` (agent steps, seconds, the
    curve, the settings, the model's sha256), written whole into a new folder that one rename makes
    current (:func:`~agents.itm.generations.write_generation`): a kill leaves the previous one.
    Written between two rollouts (PPO keeps no replay buffer), so nothing trained is lost."""
    ck = out_dir / CHECKPOINT

    def write(folder: Path) -> None:
        model.save(folder / "model.zip")
        data = dict(agent_steps=int(model.num_timesteps), seconds=seconds, rows=rows, meta=meta,
                    model_sha256=file_sha256(folder / "model.zip"))
        (folder / "checkpoint.json").write_text(json.dumps(data), encoding="utf-8")

    folder = generations.write_generation(ck, generations.generation_number(generations.latest_generation(ck)) + 1,
                                          write)
    generations.prune(ck, folder.name)
    return folder


def read_checkpoint(folder: Path, meta: dict[str, Any]) -> dict[str, Any]:
    """A checkpoint's ``checkpoint.json``, if it was written by a run of the same settings and its
    model is the file it recorded (ValueError naming the settings that differ)."""
    data = read_json_object(folder / "checkpoint.json", "end-to-end PPO checkpoint")
    differ = sorted(k for k in set(meta) | set(data.get("meta", {})) if data.get("meta", {}).get(k) != meta.get(k))
    if differ:
        raise ValueError(f"train_e2e_ppo resume: {folder} was trained with other settings: {', '.join(differ)}")
    if file_sha256(folder / "model.zip") != data.get("model_sha256"):
        raise CorruptModelError(f"{folder / 'model.zip'} is not the model its checkpoint recorded; start a new run")
    return data


def train_e2e_ppo(scenario: str = "V10", seed: int = 0, out_dir: str | Path = "runs/e2e_ppo",
                  wall_seconds: float | None = None, env_steps: int | None = None, n_worlds: int = N_WORLDS,
                  checkpoint_every: int = CHECKPOINT_EVERY, resume: bool = True, reward: dict[str, float] | None = None,
                  width: int = WIDTH, overrides: dict[str, Any] | None = None, verbose: int = 0,
                  **ppo_kwargs: Any) -> dict[str, Any]:
    """Train the end-to-end PPO baseline (module docstring) into ``out_dir`` until a budget is spent.

    Every argument is a JSON value, and so is the result (a reproduction job's).

    :param scenario: preset name.
    :param seed: seed of the model and of the training worlds (world b: ``seed + b``).
    :param out_dir: ``model.zip``, ``config.json``, ``training_curve.csv/png``, ``tb/`` (TensorBoard)
        and ``checkpoint/``.
    :param wall_seconds: stop once the training has run this long, earlier sittings included
        (e.g. :func:`itm_wall_budget`); checked between rollouts, so a run may pass it by one.
    :param env_steps: stop after this many world steps (an engine step of one world), rounded up
        to whole rollouts. At least one budget must be given; the first one spent stops the run.
    :param n_worlds: worlds stepped together; the VecEnv has ``n_worlds * I`` envs.
    :param checkpoint_every: world steps between checkpoints (one is always written at the end).
    :param resume: continue from the last checkpoint of ``out_dir`` (its model, step count,
        seconds and curve; the worlds start new games from a new seed, :func:`resume_seed`). A
        budget larger than the finished run's continues it. False with a checkpoint there: error.
    :param reward: :class:`~swarm_gym.rewards.PursuitRewards` weights over :data:`REWARD_DEFAULTS`.
    :param width: width of the set features and of the actor's and critic's two hidden layers.
    :param overrides: ScenarioConfig fields, e.g. ``{"max_steps": 40}``.
    :param ppo_kwargs: PPO arguments over :data:`PPO_DEFAULTS` (numbers only, :data:`PPO_KEYS`).
    :return: ``model`` (path), ``trained_steps`` (world steps), ``agent_steps``, ``wall_seconds``,
        the budgets, ``episodes`` and ``finished`` (a stop on a signal raises
        :class:`~agents.common.interrupt.Interrupted` after its checkpoint instead).
    """
    t0 = time.perf_counter()
    if wall_seconds is None and env_steps is None:
        raise ValueError("train_e2e_ppo: give wall_seconds or env_steps (the training budget)")
    if wall_seconds is not None:
        check_number("wall_seconds", wall_seconds, minimum=0)
    if env_steps is not None:
        check_int("env_steps", env_steps)
    check_int("checkpoint_every", checkpoint_every)
    ppo = ppo_settings(ppo_kwargs)
    weights = reward_weights(reward)
    rewards = PursuitRewards(**weights)
    overrides = dict(overrides or {})
    out = Path(out_dir)
    env = VecMonitor(PursuerVecEnv(check_int("n_worlds", n_worlds), scenario, rewards=rewards, seed=seed, **overrides))
    n_pursuers = env.venv.n_pursuers  # type: ignore[attr-defined]
    meta = json.loads(json.dumps(dict(scenario=scenario, seed=seed, n_worlds=n_worlds, width=width, reward=weights,
                                      overrides=overrides, ppo=ppo)))
    latest = generations.latest_generation(out / CHECKPOINT)
    if latest is not None and not resume:
        raise ValueError(f"train_e2e_ppo: {out} holds a checkpoint; resume=True continues it, or use another out_dir")
    before, rows = 0.0, []
    with torch_threads(1):
        if latest is not None:
            data = read_checkpoint(latest, meta)
            model = load_e2e_ppo(latest / "model.zip", env=env)
            model.num_timesteps = int(data["agent_steps"])
            model.set_random_seed(resume_seed(seed, generations.generation_number(latest)))
            before, rows = float(data["seconds"]), [list(r) for r in data["rows"]]
        else:
            model = make_model(env, seed, check_int("width", width), ppo, verbose)
        model.set_logger(configure(str(out / "tb" / f"{TB_NAME}_1"), ["tensorboard"] + (["stdout"] if verbose else [])))

        def seconds() -> float:
            return before + time.perf_counter() - t0

        def spent() -> bool:
            steps = model.num_timesteps // n_pursuers
            return ((wall_seconds is not None and seconds() >= wall_seconds)
                    or (env_steps is not None and steps >= env_steps))

        curve = RolloutCurve(n_pursuers, seconds, rows)
        rollout = model.n_steps * env.num_envs
        saved = start = model.num_timesteps // n_pursuers
        while not spent():
            if stop_requested():
                save_checkpoint(model, out, curve.rows, meta, seconds())
                raise Interrupted("end-to-end PPO stopped on request; its checkpoint is written, resume continues it")
            model.learn(rollout, callback=curve, reset_num_timesteps=False, tb_log_name=TB_NAME)
            if model.num_timesteps // n_pursuers - saved >= checkpoint_every:
                save_checkpoint(model, out, curve.rows, meta, seconds())
                saved = model.num_timesteps // n_pursuers
        model.logger.close()
        trained = model.num_timesteps // n_pursuers > start
        total = seconds() if trained or latest is None else before      # a sitting that trained nothing costs nothing
        if trained or latest is None:
            save_checkpoint(model, out, curve.rows, meta, total)
        atomic_write(out / "model.zip", lambda tmp: model.save(tmp))
    save_curve(curve.rows, out, scenario)
    result = dict(model=str(out / "model.zip"), scenario=scenario, seed=seed, wall_budget=wall_seconds,
                  env_steps=env_steps, trained_steps=int(model.num_timesteps // n_pursuers),
                  agent_steps=int(model.num_timesteps), wall_seconds=total,
                  episodes=int(sum(r[3] for r in curve.rows)), finished=True)
    atomic_write_text(out / "config.json", json.dumps({**result, **meta, "n_pursuers": n_pursuers}, indent=2))
    return result


class EndToEndPPOPolicy(EndToEndPolicy):
    """A model of :func:`train_e2e_ppo` as a :class:`~agents.hrl.episode.SwarmPolicy`, with
    :class:`~agents.baselines.e2e_drl.EndToEndPolicy`'s protocol: every step, build
    :func:`~swarm_gym.observe.all_evaders_observation` with one slot per evader of the scenario
    (J, whatever the training swarm's was: the features are size-free) and take the policy's
    deterministic action (its Gaussian's mean, clipped to [-1, 1]) for every pursuer of every
    world in one forward pass; both are timed as decisions (Ti.). Re.'s reference allocation is
    :class:`EndToEndPolicy`'s (greedy on eq. 43, not timed).

    :param model: a :class:`PPO` (or its policy) with :class:`EvaderSetExtractor` features.
    :param interaction_step: H of the reference allocation (default: the scenario's).
    """

    def __init__(self, model: Any, interaction_step: int | None = None) -> None:
        policy = getattr(model, "policy", model)
        if not isinstance(getattr(policy, "features_extractor", None), EvaderSetExtractor):
            raise ValueError("model must be a PPO policy with EvaderSetExtractor features (train_e2e_ppo's)")
        policy.set_training_mode(False)
        self.policy = policy
        slots = (int(policy.observation_space.shape[-1]) - OWN_COLUMNS.size) // EVADER_SLOT_DIM
        self._setup(self._forward, slots, interaction_step)        # n_slots: the training swarm's until reset()

    def _forward(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic actions (..., 2) of observation rows (..., 12 + 4 n_slots)."""
        with th.no_grad():
            rows = th.as_tensor(np.ascontiguousarray(obs, dtype=np.float32).reshape(-1, obs.shape[-1]))
            action = self.policy.get_distribution(rows).get_actions(deterministic=True)
        return action.numpy().reshape(*obs.shape[:-1], -1)

    @classmethod
    def load(cls, path: str | Path, interaction_step: int | None = None) -> EndToEndPPOPolicy:
        """From a ``model.zip`` of :func:`train_e2e_ppo`, through :func:`load_e2e_ppo` (nothing in
        the file runs).

        :raises ModelFileError: a missing, damaged or unsafe file (one line).
        """
        return cls(load_e2e_ppo(path), interaction_step)

    def reset(self, engine: SwarmEngine) -> None:
        self.n_slots = engine.n_evaders
        super().reset(engine)

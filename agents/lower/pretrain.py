"""Lower-layer pre-training (Algorithm 1, lines 6-11) on SwarmPath-v0.

``pretrain_lower`` trains MADDPG for E_pl episodes of T_l = 300 steps on a scenario with the
greedy allocator (eq. 43) and writes the model (``.zip``), the learning curve (the paper's
Fig. 4b, PNG and CSV) and TensorBoard logs. :func:`agents.evaluation.lower.evaluate_lower` runs
any lower policy on fixed instances; ``swarm-hrl pretrain-lower`` (:mod:`agents.cli.pretrain_lower`)
is the CLI entry.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback
from stable_baselines3.common.vec_env import VecMonitor
from torch.nn import functional as F

from agents.common import plots
from agents.common.interrupt import StopOnRequest, check_stop
from agents.lower.heads import polar_features
from agents.lower.maddpg import MADDPG
from agents.lower.teachers import InterceptPursuit
from swarm_gym.io import atomic_write, atomic_write_text
from swarm_gym.policies import LeadPursuit, StraightLinePursuit
from swarm_gym.scenario import resolve
from swarm_gym.validation import check_int

LowerPolicy = Callable[[np.ndarray], np.ndarray]

#: MADDPG arguments :func:`pretrain_lower` uses unless ``model_kwargs`` sets them (ours), with its
#: default warm start and anchor, ``"lead"``: the residual head (headings turned by at most pi/4,
#: RESIDUAL_SCALE) is first fitted to :class:`~swarm_gym.policies.LeadPursuit` (aim at the
#: evader's position in min(0.8 d / |v|, 3) s) on its rollouts, then MADDPG trains it with the
#: actor loss anchored to that teacher (TD3+BC style, alpha 20), 8-step returns at
#: gamma 0.9, critic targets scaled by 0.05 (eq. 13 rewards of about -5 per pursuer-step give Q
#: of about -500 otherwise) and exploration std 0.15 decaying to 0.05.
#: Measured against pursuit and the teacher, with the other settings tried:
#: docs/notebook/2026-12-13-lower-pretraining.md, docs/notebook/2026-12-13-defaults-measured.md.
#: The paper's setting is ``action_head="tanh", warm_start=None, anchor=None,
#: model_kwargs=PAPER_MODEL_KWARGS``.
LOWER_MODEL_DEFAULTS: dict[str, Any] = dict(reward_scale=0.05, noise_std=0.15, noise_std_final=0.05,
                                            correction_penalty=0.0, n_steps=8, gamma=0.9, anchor_weight=20.0)
#: The defaults with ``warm_start="intercept"``: those of ``"lead"`` with anchor alpha 5. Under eq. 13
#: MADDPG pulls the interception clone back towards chasing (r_int pays for nearness to the evader,
#: not for stepping onto its route): at alpha 20 the V10 win rate above the pre-trained allocation
#: fell from the clone's 58.0% to 45.5%, at alpha 5 it kept 57.0% with fewer collisions (7.9
#: against 10.2; docs/notebook/2026-12-20-alpha5-lower-nstep.md). The ``"intercept"`` head takes
#: them too: it is that teacher plus a correction, and the same anchor pulls the correction back towards zero.
INTERCEPT_MODEL_DEFAULTS: dict[str, Any] = {**LOWER_MODEL_DEFAULTS, "anchor_weight": 5.0}
#: The defaults with ``warm_start="pursuit"`` (or None): the residual head starts as pursuit and a
#: penalty of 0.3 keeps its correction small (measured: docs/notebook/2026-12-13-defaults-measured.md).
PURSUIT_MODEL_DEFAULTS: dict[str, Any] = dict(reward_scale=0.05, noise_std=0.15, noise_std_final=0.05,
                                              correction_penalty=0.3)
RESIDUAL_SCALE = (1.0, 0.25)
#: the residual head's bounds under the ``"intercept"`` teacher: heading turns up to pi, since a
#: pursuer that steps onto its evader's route may head at right angles to the evader
INTERCEPT_RESIDUAL_SCALE = (1.0, 1.0)
#: the bounds of the ``"intercept"`` head's correction (:func:`~agents.lower.heads.intercept_action`):
#: speed down to half, headings turned by at most pi/4 around the interception teacher's
INTERCEPT_HEAD_SCALE = RESIDUAL_SCALE
#: the warm starts and anchors :func:`pretrain_lower` knows
TEACHERS = ("pursuit", "lead", "intercept")
#: teacher rollouts (vector steps) and least-squares updates of the warm start, per teacher: the
#: interception teacher switches between two motion rules and repels from neighbours, and 600
#: rollouts with 1500 updates left the clone 17 W.R. points below it
#: (docs/notebook/2026-12-20-interception-teacher.md)
WARM_START_BUDGET = {"pursuit": (600, 1500), "lead": (600, 1500), "intercept": (3000, 6000)}
PAPER_MODEL_KWARGS: dict[str, Any] = dict(reward_scale=1.0, noise_std=0.3, noise_std_final=0.05,
                                          correction_penalty=0.0, n_steps=1, gamma=0.99)


def make_vec_env(scenario: str, n_envs: int, seed: int | None, ability_obs: bool, **overrides: Any):
    """A SwarmPathVecEnv of ``n_envs`` batched worlds (training and evaluation build theirs alike)."""
    from swarm_gym.envs.path import SwarmPathVecEnv

    return SwarmPathVecEnv(n_envs, scenario=scenario, ability_obs=ability_obs, seed=seed, **overrides)


def as_policy(policy: Any) -> LowerPolicy:
    """A callable ``obs (B, I, D) -> action (B, I, 2)`` from a callable or an object with ``predict``."""
    if hasattr(policy, "predict"):
        return lambda obs: policy.predict(obs, deterministic=True)[0]
    if callable(policy):
        return policy
    raise ValueError(f"policy must be callable or have predict(), got {type(policy).__name__}")


class EpisodeCurveCallback(BaseCallback):
    """Records (timesteps, episode return, collisions, captures) of every finished episode."""

    def __init__(self) -> None:
        super().__init__()
        self.rows: list[tuple[int, float, float, float]] = []

    def _on_step(self) -> bool:
        for info, done in zip(self.locals["infos"], self.locals["dones"], strict=True):
            if done and "episode" in info:
                self.rows.append((self.num_timesteps, float(info["episode"]["r"]),
                                  float(info.get("collisions", np.nan)), float(info.get("captures", np.nan))))
        return True


def save_learning_curve(rows: list[tuple[int, float, float, float]], out_dir: Path, window: int = 8) -> Path:
    """Write ``learning_curve.csv`` and ``learning_curve.png`` (the paper's Fig. 4b)."""
    header = ["episode", "timesteps", "episode_return", "collisions", "captures"]
    plots.write_csv(out_dir / "learning_curve.csv", header, [[k + 1, *row] for k, row in enumerate(rows)])
    return plots.save_learning_curve(out_dir / "learning_curve.png", [r[1] for r in rows], window,
                                     "path reward (eq. 13, sum)", "Lower-layer pre-training (Fig. 4b)")


def behaviour_clone(model: MADDPG, teacher: Any, env: Any, steps: int = 600, fit_updates: int = 1500,
                    noise_std: float = 0.1, batch_size: int = 512, seed: int = 0) -> float:
    """Warm start (ours, not in the paper): roll ``teacher`` (e.g. straight-line pursuit) with
    Gaussian action noise for ``steps`` vector steps, store the transitions in the model's replay
    buffer (so the critics first learn the teacher's values), and fit the actors to the teacher's
    actions by least squares on the rows of active pursuers. Returns the final fit loss. A
    ``"residual"`` actor is pursuit already when the teacher is straight-line pursuit: only the
    rollouts are stored (loss 0), and so is an ``"intercept"`` actor under the interception
    teacher it is built around.
    """
    rng = np.random.default_rng(seed)
    act_fn = as_policy(teacher)
    obs = env.reset()
    model.replay_buffer.reset_active()
    xs, ys = [], []
    for _ in range(steps):
        check_stop("the lower layer's warm start")        # Ctrl-C in a training run (agents.common.interrupt)
        target = np.asarray(act_fn(obs), dtype=np.float32)
        noisy = np.clip(target + noise_std * rng.standard_normal(target.shape), -1, 1).astype(np.float32)
        new_obs, rewards, dones, infos = env.step(noisy)
        active = np.any(obs != 0.0, axis=-1)
        xs.append(obs[active])
        ys.append(target[active])
        nxt = new_obs.copy()
        for b in np.nonzero(dones)[0]:  # loop over finished worlds
            nxt[b] = infos[b]["terminal_observation"]
        model.replay_buffer.add(obs, nxt, noisy, rewards, dones, infos)
        obs = new_obs
    model._last_obs = obs  # the run goes on from here (learn(reset_num_timesteps=False))
    model._last_original_obs = obs
    if already_the_teacher(model.actor, teacher):
        # the actor starts as the teacher: only the critics' data is needed
        model.actor_target.load_state_dict(model.actor.state_dict())
        return 0.0
    x = th.as_tensor(np.concatenate(xs), dtype=th.float32, device=model.device)
    y = th.as_tensor(np.concatenate(ys), dtype=th.float32, device=model.device)
    actor = model.actor
    n_groups = actor.n_groups
    opt = th.optim.Adam(actor.parameters(), lr=1e-3)
    gen = th.Generator().manual_seed(seed)
    loss = th.zeros(())
    for _ in range(fit_updates):
        check_stop("the lower layer's warm start")
        idx = th.randint(0, x.shape[0], (batch_size,), generator=gen)
        # every group of actors learns the same teacher: feed the rows through every group at once
        pred = actor(x[idx].unsqueeze(1).expand(-1, n_groups, -1), th.arange(n_groups, device=model.device))
        # least squares on (a0, cos psi, sin psi): psi = -pi and +pi are the same heading
        loss = F.mse_loss(polar_features(pred), polar_features(y[idx]).unsqueeze(1).expand(-1, n_groups, -1))
        opt.zero_grad()
        loss.backward()
        opt.step()
    model.actor_target.load_state_dict(actor.state_dict())
    return float(loss.item())


def already_the_teacher(actor: Any, teacher: Any) -> bool:
    """Whether a fresh actor acts as ``teacher`` already: a ``"residual"`` head under straight-line
    pursuit, an ``"intercept"`` head under the interception teacher of its own parameters."""
    if actor.action_head == "residual":
        return type(teacher) is StraightLinePursuit
    return (actor.action_head == "intercept" and isinstance(teacher, InterceptPursuit)
            and teacher.params() == actor.teacher)


def teacher_policy(name: str, config: Any) -> StraightLinePursuit:
    """The scripted teacher ``name`` of :data:`TEACHERS` for a scenario: straight-line pursuit,
    lead pursuit, or route interception (:class:`~agents.lower.teachers.InterceptPursuit`)."""
    if name == "pursuit":
        return StraightLinePursuit()
    if name == "lead":
        return LeadPursuit()
    if name == "intercept":
        return InterceptPursuit.for_scenario(config)
    raise ValueError(f"unknown teacher {name!r}; teachers are {', '.join(TEACHERS)}")


class AtomicCheckpointCallback(CheckpointCallback):
    """SB3's CheckpointCallback (models only), each ``model_<steps>_steps.zip`` written atomically."""

    def _on_step(self) -> bool:
        if self.n_calls % self.save_freq == 0:
            atomic_write(self._checkpoint_path(extension="zip"), lambda tmp: self.model.save(tmp))
        return True


def pretrain_lower(
    scenario: str = "V10",
    episodes: int = 20,
    n_envs: int = 8,
    seed: int = 0,
    out_dir: str | os.PathLike = "runs/pretrain_lower",
    share_actor: str = "level",
    ability_obs: bool = False,
    net_arch: list[int] | None = None,
    action_head: str = "residual",
    model_kwargs: dict[str, Any] | None = None,
    progress_bar: bool = False,
    verbose: int = 0,
    checkpoint_freq: int = 0,
    warm_start: str | None = "auto",
    warm_start_steps: int | None = None,
    warm_start_updates: int | None = None,
    anchor: str | None = "auto",
    tensorboard_log: str | os.PathLike | None = None,
    **overrides: Any,
) -> MADDPG:
    """Algorithm 1, lines 6-11: pre-train the lower layer with MADDPG on SwarmPath-v0.

    One "episode" is one episode of every one of the ``n_envs`` batched worlds, so the budget is
    ``episodes * n_envs * T_l`` transitions (the paper: E_pl = 20 episodes of T_l = 300 steps).

    :param scenario: preset name, e.g. ``"V10"``.
    :param episodes: E_pl.
    :param n_envs: worlds stepped together (SwarmPathVecEnv).
    :param seed: seed of the model and of the training worlds.
    :param out_dir: folder of ``model.zip``, ``learning_curve.{png,csv}``, ``tb/`` and ``config.json``.
    :param share_actor: actor sharing mode (see :class:`~agents.lower.policies.MADDPGPolicy`).
    :param ability_obs: (I, 18) observations with rho_c and v_max.
    :param net_arch: hidden sizes of actors and critics (default [64, 64]).
    :param action_head: ``"residual"`` (default, ours: straight-line pursuit plus a learned bounded
        correction, see :func:`~agents.lower.heads.residual_action`), ``"intercept"`` (ours: the
        interception teacher of the scenario, :meth:`InterceptPursuit.for_scenario`, plus a learned
        correction bounded by :data:`INTERCEPT_HEAD_SCALE` that starts at zero, see
        :func:`~agents.lower.heads.intercept_action`), ``"tanh"`` (the paper's plain actor) or
        ``"polar"`` (see :class:`~agents.lower.policies.MADDPGPolicy`).
    :param model_kwargs: extra :class:`MADDPG` arguments, plus ``n_steps`` (n-step returns of the
        replay buffer); unset keys take the values of :data:`LOWER_MODEL_DEFAULTS` (lead warm
        start) or :data:`PURSUIT_MODEL_DEFAULTS` (otherwise); pass :data:`PAPER_MODEL_KWARGS` for
        the paper's.
    :param progress_bar: show SB3's progress bar.
    :param verbose: SB3 verbosity.
    :param checkpoint_freq: save a checkpoint every this many env steps (0: none).
    :param warm_start: ``"lead"``: roll :class:`~swarm_gym.policies.LeadPursuit` with
        noise into the replay buffer and behaviour-clone it (:func:`behaviour_clone`, ours);
        ``"pursuit"``: the same with straight-line pursuit (the residual head is pursuit already,
        so only the rollouts are kept); ``"intercept"``: the same with the interception teacher
        (an ``"intercept"`` head is that teacher already: rollouts only); None: the paper's start
        from random actions; ``"auto"`` (default): ``"intercept"`` for the intercept head,
        ``"lead"`` otherwise. The intercept head takes only ``"intercept"`` or None: a clone of
        another teacher would spend its bounded correction on imitation.
    :param warm_start_steps: vector steps of teacher rollouts for the warm start (None: the
        teacher's entry of :data:`WARM_START_BUDGET`).
    :param warm_start_updates: least-squares updates of the behaviour cloning (None: likewise).
    :param anchor: ``"pursuit"``, ``"lead"`` or ``"intercept"``: regularise the actors towards that
        scripted policy (``MADDPG(anchor_policy=...)``, ours); ``"auto"`` (default): the lead or
        interception teacher after its warm start, and the interception teacher always for the
        intercept head (the anchor's deviation is then the size of the correction in the critics'
        action features); None: eq. 15 alone.
    :param tensorboard_log: TensorBoard folder (default ``out_dir/tb``).
    :param overrides: ScenarioConfig overrides, e.g. ``max_steps=100``.
    :return: the trained model.
    """
    check_int("episodes", episodes)
    th.set_num_threads(1)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    env = VecMonitor(make_vec_env(scenario, n_envs, seed, ability_obs, **overrides))
    horizon = env.venv.config.max_steps  # type: ignore[attr-defined]
    total = episodes * n_envs * horizon
    for name, value in (("warm_start", warm_start), ("anchor", anchor)):
        if value is not None and value not in TEACHERS and value != "auto":
            raise ValueError(f"{name} must be None or one of {', '.join(map(repr, TEACHERS))}, got {value!r}")
    policy_kwargs = dict((model_kwargs or {}).get("policy_kwargs", {}))
    head = policy_kwargs.setdefault("action_head", action_head)
    if warm_start == "auto":
        warm_start = "intercept" if head == "intercept" else "lead"
    if head == "intercept" and warm_start not in (None, "intercept"):
        raise ValueError(f"warm_start must be None or 'intercept' with action_head='intercept' (it is the "
                         f"interception teacher already), got {warm_start!r}")
    config = resolve(scenario, **overrides)
    defaults = {"lead": LOWER_MODEL_DEFAULTS, "intercept": INTERCEPT_MODEL_DEFAULTS}.get(
        "intercept" if head == "intercept" else warm_start or "", PURSUIT_MODEL_DEFAULTS)
    kwargs: dict[str, Any] = {**defaults, **(model_kwargs or {})}
    n_steps = kwargs.pop("n_steps", 1)
    if n_steps != 1:  # n-step returns of the replay buffer, discounted with the model's gamma
        rb_kwargs = dict(kwargs.pop("replay_buffer_kwargs", None) or {})
        rb_kwargs.setdefault("n_steps", n_steps)
        rb_kwargs.setdefault("gamma", kwargs.get("gamma", 0.99))
        kwargs["replay_buffer_kwargs"] = rb_kwargs
    kwargs.pop("policy_kwargs", None)
    policy_kwargs.setdefault("share_actor", share_actor)
    if head == "residual":
        policy_kwargs.setdefault("residual_scale", INTERCEPT_RESIDUAL_SCALE if warm_start == "intercept"
                                 else RESIDUAL_SCALE)
    if head == "intercept":
        policy_kwargs.setdefault("residual_scale", INTERCEPT_HEAD_SCALE)
        policy_kwargs.setdefault("teacher", InterceptPursuit.for_scenario(config).params())
    if net_arch is not None:
        policy_kwargs["net_arch"] = net_arch
    if anchor == "auto":
        anchor = "intercept" if head == "intercept" else warm_start if warm_start in ("lead", "intercept") else None
    if anchor is not None:
        kwargs["anchor_policy"] = teacher_policy(anchor, config)
    model = MADDPG("MlpPolicy", env, policy_kwargs=policy_kwargs, tensorboard_log=str(tensorboard_log or out / "tb"),
                   seed=seed, verbose=verbose, **kwargs)
    reset = True
    if warm_start is not None:
        teacher = teacher_policy(warm_start, config)
        steps, updates = WARM_START_BUDGET[warm_start]
        bc_loss = behaviour_clone(model, teacher, env, steps=steps if warm_start_steps is None else warm_start_steps,
                                  fit_updates=updates if warm_start_updates is None else warm_start_updates, seed=seed)
        if verbose:
            print(f"behaviour cloning of {type(teacher).__name__}: fit loss {bc_loss:.4f}")
        model.learning_starts = 0
        reset = False
    curve = EpisodeCurveCallback()
    callbacks: list[BaseCallback] = [curve, StopOnRequest("the lower layer's pre-training")]
    if checkpoint_freq > 0:
        callbacks.append(AtomicCheckpointCallback(max(1, checkpoint_freq // n_envs), str(out / "checkpoints"),
                                                  name_prefix="maddpg"))
    # one TensorBoard point per batched episode (the n_envs worlds end together)
    model.learn(total, callback=CallbackList(callbacks), progress_bar=progress_bar, tb_log_name="MADDPG",
                reset_num_timesteps=reset, log_interval=n_envs)
    atomic_write(out / "model.zip", lambda tmp: model.save(tmp))
    save_learning_curve(curve.rows, out)
    meta = dict(scenario=scenario, episodes=episodes, n_envs=n_envs, seed=seed, share_actor=share_actor,
                ability_obs=ability_obs, net_arch=net_arch, total_timesteps=total, overrides=overrides,
                action_head=head, warm_start=warm_start, anchor=anchor,
                model_kwargs={k: v for k, v in kwargs.items() if isinstance(v, int | float | str | bool)})
    atomic_write_text(out / "config.json", json.dumps(meta, indent=2))
    return model

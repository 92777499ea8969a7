"""Lower-layer pre-training (Algorithm 1, lines 6-11) and evaluation on SwarmPath-v0.

``pretrain_lower`` trains MADDPG for E_pl episodes of T_l = 300 steps on a scenario with the
greedy allocator (eq. 43) and writes the model (``.zip``), the learning curve (the paper's
Fig. 4b, PNG and CSV) and TensorBoard logs. ``evaluate_lower`` runs any lower policy on a fixed
set of instances and reports the mean path reward (eq. 13) and collisions per episode;
``swarm-hrl pretrain-lower`` is the CLI entry.
"""

from __future__ import annotations

import argparse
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
from agents.common.cli import subcommand_main
from agents.lower.heads import polar_features
from agents.lower.maddpg import MADDPG
from swarm_gym.constants import EVAL_SEED
from swarm_gym.io import atomic_write, atomic_write_text
from swarm_gym.policies import LeadPursuit, StraightLinePursuit
from swarm_gym.validation import check_int

LowerPolicy = Callable[[np.ndarray], np.ndarray]

#: MADDPG arguments :func:`pretrain_lower` uses unless ``model_kwargs`` sets them (ours), with its
#: default warm start and anchor, ``"lead"``: the residual head (headings turned by at most pi/4,
#: RESIDUAL_SCALE) is first fitted to :class:`~swarm_gym.policies.LeadPursuit` (aim at the
#: evader's position in min(0.8 d / |v|, 3) s) on its rollouts, then MADDPG trains it with the
#: actor loss anchored to that teacher (TD3+BC style, alpha 20), 8-step returns at
#: gamma 0.9, critic targets scaled by 0.05 (eq. 13 rewards of about -5 per pursuer-step give Q
#: of about -500 otherwise) and exploration std 0.15 decaying to 0.05.
#: Measured against pursuit and the teacher, with the other settings tried: docs/experiments.md.
#: The paper's setting is ``action_head="tanh", warm_start=None, anchor=None,
#: model_kwargs=PAPER_MODEL_KWARGS``.
LOWER_MODEL_DEFAULTS: dict[str, Any] = dict(reward_scale=0.05, noise_std=0.15, noise_std_final=0.05,
                                            correction_penalty=0.0, n_steps=8, gamma=0.9, anchor_weight=20.0)
#: The defaults with ``warm_start="pursuit"`` (or None): the residual head starts as pursuit and a
#: penalty of 0.3 keeps its correction small (measured: docs/experiments.md).
PURSUIT_MODEL_DEFAULTS: dict[str, Any] = dict(reward_scale=0.05, noise_std=0.15, noise_std_final=0.05,
                                              correction_penalty=0.3)
RESIDUAL_SCALE = (1.0, 0.25)
PAPER_MODEL_KWARGS: dict[str, Any] = dict(reward_scale=1.0, noise_std=0.3, noise_std_final=0.05,
                                          correction_penalty=0.0, n_steps=1, gamma=0.99)


def _make_vec_env(scenario: str, n_envs: int, seed: int | None, ability_obs: bool, **overrides: Any):
    from swarm_gym.envs.path import SwarmPathVecEnv

    return SwarmPathVecEnv(n_envs, scenario=scenario, ability_obs=ability_obs, seed=seed, **overrides)


def as_policy(policy: Any) -> LowerPolicy:
    """A callable ``obs (B, I, D) -> action (B, I, 2)`` from a callable or an object with ``predict``."""
    if hasattr(policy, "predict"):
        return lambda obs: policy.predict(obs, deterministic=True)[0]
    if callable(policy):
        return policy
    raise ValueError(f"policy must be callable or have predict(), got {type(policy).__name__}")


def evaluate_lower(policy: Any, scenario: str = "V10", n_instances: int = 100, seed: int = EVAL_SEED,
                   ability_obs: bool = False, per_instance: bool = False, **overrides: Any) -> dict[str, Any]:
    """Run ``policy`` on ``n_instances`` fixed instances (instance b seeded ``seed + b``), one
    episode each, all worlds batched in one engine.

    :return: ``path_reward`` (mean over episodes of the episode's summed eq. 13 over pursuers and
        steps), ``path_reward_step`` (mean eq. 13 per active pursuer-step), ``collisions``,
        ``captures``, ``arrivals`` (per episode), ``win_rate`` and ``steps`` (mean length); with
        ``per_instance`` also ``instance_path_reward`` and ``instance_collisions`` arrays (n,) for
        paired comparisons on the same instances.
    """
    check_int("n_instances", n_instances)
    act = as_policy(policy)
    env = _make_vec_env(scenario, n_instances, seed, ability_obs, **overrides)
    obs = env.reset()
    n = n_instances
    running = np.ones(n, dtype=bool)
    ret = np.zeros(n)
    agent_steps = np.zeros(n)
    length = np.zeros(n)
    final: dict[str, np.ndarray] = {k: np.zeros(n) for k in ("collisions", "captures", "arrivals", "win")}
    while running.any():
        active = np.any(obs != 0.0, axis=-1)  # frozen pursuers' rows are zeros
        action = np.asarray(act(obs), dtype=np.float32).reshape(env.num_envs, *env.action_space.shape)
        obs, rewards, dones, infos = env.step(action)
        ret += rewards * running
        agent_steps += active.sum(axis=1) * running
        length += running
        for b in np.nonzero(dones & running)[0]:  # loop over finished worlds, not agents
            info = infos[b]
            final["collisions"][b] = info["collisions"]
            final["captures"][b] = info["captures"]
            final["arrivals"][b] = info["arrivals"]
            final["win"][b] = float(info.get("is_success", False))
        running &= ~dones
    env.close()
    if not np.all(np.isfinite(ret)):
        raise ValueError("evaluation returned a non-finite path reward")
    out: dict[str, Any] = {
        "path_reward": float(ret.mean()),
        "path_reward_std": float(ret.std()),
        "path_reward_step": float(ret.sum() / max(agent_steps.sum(), 1.0)),
        "collisions": float(final["collisions"].mean()),
        "captures": float(final["captures"].mean()),
        "arrivals": float(final["arrivals"].mean()),
        "win_rate": float(final["win"].mean()),
        "steps": float(length.mean()),
    }
    if per_instance:
        out["instance_path_reward"] = ret.copy()
        out["instance_collisions"] = final["collisions"].copy()
    return out


def comparison_table(results: dict[str, dict[str, float]], n_instances: int, scenario: str) -> str:
    """A Markdown table of :func:`evaluate_lower` results, one row per policy."""
    lines = [f"Lower policies on {n_instances} fixed {scenario} instances (greedy allocator), per episode:", "",
             "| policy | path reward (eq. 13, sum) | path reward / pursuer-step | collisions | captures | "
             "arrivals | win rate |",
             "|---|---|---|---|---|---|---|"]
    for name, r in results.items():
        lines.append(f"| {name} | {r['path_reward']:.1f} +- {r['path_reward_std']:.1f} | {r['path_reward_step']:.3f} "
                     f"| {r['collisions']:.2f} | {r['captures']:.2f} | {r['arrivals']:.2f} | {r['win_rate']:.2f} |")
    return "\n".join(lines)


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
    rollouts are stored (loss 0).
    """
    rng = np.random.default_rng(seed)
    act_fn = as_policy(teacher)
    obs = env.reset()
    model.replay_buffer.reset_active()
    xs, ys = [], []
    for _ in range(steps):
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
    if model.actor.action_head == "residual" and type(teacher) is StraightLinePursuit:
        # the residual actor starts as straight-line pursuit: only the critics' data is needed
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
    warm_start: str | None = "lead",
    warm_start_steps: int = 600,
    anchor: str | None = "auto",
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
        correction, see :func:`~agents.lower.heads.residual_action`), ``"tanh"`` (the paper's
        plain actor) or ``"polar"`` (see :class:`~agents.lower.policies.MADDPGPolicy`).
    :param model_kwargs: extra :class:`MADDPG` arguments, plus ``n_steps`` (n-step returns of the
        replay buffer); unset keys take the values of :data:`LOWER_MODEL_DEFAULTS` (lead warm
        start) or :data:`PURSUIT_MODEL_DEFAULTS` (otherwise); pass :data:`PAPER_MODEL_KWARGS` for
        the paper's.
    :param progress_bar: show SB3's progress bar.
    :param verbose: SB3 verbosity.
    :param checkpoint_freq: save a checkpoint every this many env steps (0: none).
    :param warm_start: ``"lead"`` (default): roll :class:`~swarm_gym.policies.LeadPursuit` with
        noise into the replay buffer and behaviour-clone it (:func:`behaviour_clone`, ours);
        ``"pursuit"``: the same with straight-line pursuit (the residual head is pursuit already,
        so only the rollouts are kept); None: the paper's start from random actions.
    :param warm_start_steps: vector steps of teacher rollouts for the warm start.
    :param anchor: ``"pursuit"`` or ``"lead"``: regularise the actors towards that scripted policy
        (``MADDPG(anchor_policy=...)``, ours); ``"auto"`` (default): ``"lead"`` after the lead
        warm start, None otherwise; None: eq. 15 alone.
    :param overrides: ScenarioConfig overrides, e.g. ``max_steps=100``.
    :return: the trained model.
    """
    check_int("episodes", episodes)
    th.set_num_threads(1)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    env = VecMonitor(_make_vec_env(scenario, n_envs, seed, ability_obs, **overrides))
    horizon = env.venv.config.max_steps  # type: ignore[attr-defined]
    total = episodes * n_envs * horizon
    defaults = LOWER_MODEL_DEFAULTS if warm_start == "lead" else PURSUIT_MODEL_DEFAULTS
    kwargs: dict[str, Any] = {**defaults, **(model_kwargs or {})}
    n_steps = kwargs.pop("n_steps", 1)
    if n_steps != 1:  # n-step returns of the replay buffer, discounted with the model's gamma
        rb_kwargs = dict(kwargs.pop("replay_buffer_kwargs", None) or {})
        rb_kwargs.setdefault("n_steps", n_steps)
        rb_kwargs.setdefault("gamma", kwargs.get("gamma", 0.99))
        kwargs["replay_buffer_kwargs"] = rb_kwargs
    policy_kwargs = dict(kwargs.pop("policy_kwargs", {}))
    policy_kwargs.setdefault("share_actor", share_actor)
    policy_kwargs.setdefault("action_head", action_head)
    if policy_kwargs["action_head"] == "residual":
        policy_kwargs.setdefault("residual_scale", RESIDUAL_SCALE)
    if net_arch is not None:
        policy_kwargs["net_arch"] = net_arch
    if anchor == "auto":
        anchor = "lead" if warm_start == "lead" else None
    if anchor is not None:
        if anchor not in ("pursuit", "lead"):
            raise ValueError(f"anchor must be None, 'pursuit' or 'lead', got {anchor!r}")
        kwargs["anchor_policy"] = StraightLinePursuit() if anchor == "pursuit" else LeadPursuit()
    model = MADDPG("MlpPolicy", env, policy_kwargs=policy_kwargs, tensorboard_log=str(out / "tb"), seed=seed,
                   verbose=verbose, **kwargs)
    reset = True
    if warm_start is not None:
        if warm_start not in ("pursuit", "lead"):
            raise ValueError(f"warm_start must be None, 'pursuit' or 'lead', got {warm_start!r}")
        teacher = StraightLinePursuit() if warm_start == "pursuit" else LeadPursuit()
        bc_loss = behaviour_clone(model, teacher, env, steps=warm_start_steps, seed=seed)
        if verbose:
            print(f"behaviour cloning of {type(teacher).__name__}: fit loss {bc_loss:.4f}")
        model.learning_starts = 0
        reset = False
    curve = EpisodeCurveCallback()
    callbacks: list[BaseCallback] = [curve]
    if checkpoint_freq > 0:
        callbacks.append(CheckpointCallback(max(1, checkpoint_freq // n_envs), str(out / "checkpoints"),
                                            name_prefix="maddpg"))
    model.learn(total, callback=CallbackList(callbacks), progress_bar=progress_bar, tb_log_name="MADDPG",
                reset_num_timesteps=reset)
    atomic_write(out / "model.zip", lambda tmp: model.save(tmp))
    save_learning_curve(curve.rows, out)
    meta = dict(scenario=scenario, episodes=episodes, n_envs=n_envs, seed=seed, share_actor=share_actor,
                ability_obs=ability_obs, net_arch=net_arch, total_timesteps=total, overrides=overrides,
                model_kwargs={k: v for k, v in kwargs.items() if isinstance(v, int | float | str | bool)})
    atomic_write_text(out / "config.json", json.dumps(meta, indent=2))
    return model


def paired_difference(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Mean and standard error of ``a - b`` over paired instances (both (n,), n >= 2)."""
    d = np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)
    if d.ndim != 1 or d.size < 2:
        raise ValueError(f"paired arrays must have shape (n,) with n >= 2, got {d.shape}")
    return float(d.mean()), float(d.std(ddof=1) / np.sqrt(d.size))


def compare_with_pursuit(model: Any, scenario: str = "V10", n_instances: int = 100, seed: int = EVAL_SEED,
                         ability_obs: bool = False, return_results: bool = False,
                         **overrides: Any) -> str | tuple[str, dict[str, Any]]:
    """The table of docs/experiments.md: the learned lower policy against straight-line pursuit (and the lead-pursuit
    teacher of the default warm start) on fixed instances, followed by the paired differences
    (learned minus pursuit, and learned minus the teacher, same instances) of the path reward
    (eq. 13, sum per episode; higher is better) and of the collisions per episode (lower is better),
    each as mean +- standard error with its z = mean / se.

    :param return_results: also return the :func:`evaluate_lower` results and the differences
        against pursuit (``"differences"``) and against the teacher (``"differences_teacher"``).
    """
    results = {
        "straight-line pursuit": evaluate_lower(StraightLinePursuit(), scenario, n_instances, seed, ability_obs,
                                                per_instance=True, **overrides),
        "lead pursuit (scripted teacher)": evaluate_lower(LeadPursuit(), scenario, n_instances, seed, ability_obs,
                                                          per_instance=True, **overrides),
        "MADDPG (pre-trained)": evaluate_lower(model, scenario, n_instances, seed, ability_obs, per_instance=True,
                                               **overrides),
    }
    learned = results["MADDPG (pre-trained)"]
    out: dict[str, Any] = {"results": results}
    lines = [comparison_table(results, n_instances, scenario)]
    for key, ref, name in (("differences", "straight-line pursuit", "pursuit"),
                           ("differences_teacher", "lead pursuit (scripted teacher)", "the lead-pursuit teacher")):
        diffs = {k: paired_difference(learned[f"instance_{k}"], results[ref][f"instance_{k}"])
                 for k in ("path_reward", "collisions")}
        out[key] = diffs
        lines += ["", f"Paired difference, MADDPG minus {name} on the same {n_instances} instances (mean +- s.e.):", ""]
        for k, label in (("path_reward", "path reward (sum, higher is better)"),
                         ("collisions", "collisions per episode (lower is better)")):
            m, se = diffs[k]
            lines.append(f"- {label}: {m:+.1f} +- {se:.1f} (z = {m / max(se, 1e-12):+.1f})")
    text = "\n".join(lines)
    if return_results:
        return text, out
    return text


def _cli_model_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    kw: dict[str, Any] = dict(PAPER_MODEL_KWARGS) if args.paper else {}
    kw.update(batch_size=args.batch_size, learning_rate=args.learning_rate,
              actor_warmup_updates=args.actor_warmup_updates)
    for name in ("reward_scale", "noise_std", "noise_std_final", "correction_penalty", "anchor_weight", "gamma",
                 "n_steps"):
        value = getattr(args, name)
        if value is not None:
            kw[name] = value
    return kw


def _cmd_pretrain_lower(args: argparse.Namespace) -> int:
    if args.paper:
        args.action_head = "tanh"
        args.warm_start = "none"
        args.anchor = "none"
    model = pretrain_lower(scenario=args.scenario, episodes=args.episodes, n_envs=args.n_envs, seed=args.seed,
                           out_dir=args.out, share_actor=args.share_actor, ability_obs=args.ability_obs,
                           net_arch=args.net_arch, action_head=args.action_head, progress_bar=args.progress_bar,
                           verbose=args.verbose,
                           checkpoint_freq=args.checkpoint_freq,
                           warm_start=None if args.warm_start == "none" else args.warm_start,
                           anchor=None if args.anchor == "none" else args.anchor,
                           model_kwargs=_cli_model_kwargs(args))
    print(f"model written to {Path(args.out) / 'model.zip'}")
    if args.eval_instances > 0:
        print(compare_with_pursuit(model, args.scenario, args.eval_instances, ability_obs=args.ability_obs))
    return 0


def add_cli(subparsers: argparse._SubParsersAction) -> None:
    """Add ``pretrain-lower`` to the ``swarm-hrl`` command line."""
    p = subparsers.add_parser("pretrain-lower", help="pre-train the lower layer (MADDPG) on SwarmPath-v0",
                              description=pretrain_lower.__doc__.splitlines()[0] if pretrain_lower.__doc__ else None)
    p.add_argument("--scenario", default="V10", help="scenario preset (default V10)")
    p.add_argument("--episodes", type=int, default=20, help="E_pl: episodes of every batched world (default 20)")
    p.add_argument("--n-envs", type=int, default=8, help="batched worlds (default 8)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="runs/pretrain_lower", help="output folder")
    p.add_argument("--share-actor", default="level", choices=["per_agent", "level", "all"])
    p.add_argument("--ability-obs", action="store_true", help="(I, 18) observations with rho_c and v_max")
    p.add_argument("--net-arch", type=int, nargs="+", default=None, help="hidden sizes (default 64 64)")
    p.add_argument("--action-head", default="residual", choices=["residual", "tanh", "polar"],
                   help="actor output: residual (pursuit + learned bounded correction, default), tanh on "
                        "(a0, a1) (the paper), or polar (speed, direction vector)")
    p.add_argument("--paper", action="store_true",
                   help="the paper's lower layer: tanh head, no warm start or anchor, unscaled 1-step rewards at "
                        "gamma 0.99, std 0.3 noise")
    p.add_argument("--batch-size", type=int, default=1256)
    p.add_argument("--learning-rate", type=float, default=1e-3)
    p.add_argument("--warm-start", default="lead", choices=["lead", "pursuit", "none"],
                   help="fill the buffer with (and behaviour-clone) lead pursuit (ours, default) or straight-line "
                        "pursuit first; none: the paper's random start")
    p.add_argument("--anchor", default="auto", choices=["auto", "lead", "pursuit", "none"],
                   help="regularise the actors towards a scripted policy (ours, TD3+BC style); auto (default): "
                        "lead after the lead warm start, none otherwise")
    p.add_argument("--anchor-weight", type=float, default=None, help="alpha of the anchored actor loss (default 20)")
    p.add_argument("--gamma", type=float, default=None, help="discount (default 0.9 with the lead warm start)")
    p.add_argument("--n-steps", type=int, default=None, help="n-step returns (default 8 with the lead warm start)")
    p.add_argument("--noise-std", type=float, default=None, help="initial exploration std (default 0.15)")
    p.add_argument("--noise-std-final", type=float, default=None, help="final exploration std (default 0.05)")
    p.add_argument("--reward-scale", type=float, default=None, help="factor on rewards in the critic targets "
                   "(default 0.05)")
    p.add_argument("--correction-penalty", type=float, default=None,
                   help="weight of the residual head's correction penalty (default 0, 0.3 with the pursuit warm "
                        "start)")
    p.add_argument("--actor-warmup-updates", type=int, default=0, help="critic updates before actor updates")
    p.add_argument("--checkpoint-freq", type=int, default=0, help="env steps between checkpoints (0: none)")
    p.add_argument("--eval-instances", type=int, default=100,
                   help="compare with straight-line pursuit on this many fixed instances (0: skip)")
    p.add_argument("--progress-bar", action="store_true")
    p.add_argument("--verbose", type=int, default=1)
    p.set_defaults(func=_cmd_pretrain_lower)


def main(argv: list[str] | None = None) -> int:
    """``python -m agents.lower.pretrain ARGS`` = ``swarm-hrl pretrain-lower ARGS``."""
    return subcommand_main(add_cli, "pretrain-lower", argv)


if __name__ == "__main__":
    raise SystemExit(main())

"""``swarm-hrl pretrain-lower``: pre-train the lower layer (MADDPG), then compare it with pursuit."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from agents.common.cli import defer_arguments, signature_defaults
from agents.common.sharing import ACTION_HEADS, SHARE_MODES
from swarm_gym.constants import MAX_INSTANCES
from swarm_gym.scenario import scenario_argument
from swarm_gym.validation import check_int

#: the widest hidden layer ``--net-arch`` takes (a typo's extra digits would allocate gigabytes)
MAX_WIDTH = 4096

#: MADDPG arguments the subcommand exposes: (name, type, help with its default from LOWER_MODEL_DEFAULTS)
MODEL_OPTIONS: tuple[tuple[str, type, str], ...] = (
    ("anchor_weight", float, "alpha of the anchored actor loss (default {:g})"),
    ("gamma", float, "discount (default {:g} with the lead warm start)"),
    ("n_steps", int, "n-step returns (default {} with the lead warm start)"),
    ("noise_std", float, "initial exploration std (default {:g})"),
    ("noise_std_final", float, "final exploration std (default {:g})"),
    ("reward_scale", float, "factor on rewards in the critic targets (default {:g})"),
    ("correction_penalty", float, "weight of the residual head's correction penalty (default {:g}, {pursuit:g} with "
                                  "the pursuit warm start)"),
)


def _cli_model_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    from agents.lower.pretrain import PAPER_MODEL_KWARGS

    kw: dict[str, Any] = dict(PAPER_MODEL_KWARGS) if args.paper else {}
    kw.update(batch_size=args.batch_size, learning_rate=args.learning_rate,
              actor_warmup_updates=args.actor_warmup_updates)
    for name, _, _ in MODEL_OPTIONS:
        value = getattr(args, name)
        if value is not None:
            kw[name] = value
    return kw


def check_args(args: argparse.Namespace) -> None:
    """The options that the model would take silently (a zero batch trains on nothing) or fail on
    with a traceback deep in torch (a zero or negative layer width), before anything is written."""
    if args.net_arch is not None and not all(1 <= n <= MAX_WIDTH for n in args.net_arch):
        raise ValueError(f"--net-arch takes hidden-layer sizes from 1 to {MAX_WIDTH}, got "
                         f"{' '.join(map(str, args.net_arch))}")
    check_int("--batch-size", args.batch_size)
    check_int("--eval-instances", args.eval_instances, minimum=0, maximum=MAX_INSTANCES)


def _cmd_pretrain_lower(args: argparse.Namespace) -> int:
    from agents.evaluation.lower import compare_with_pursuit
    from agents.lower.pretrain import pretrain_lower

    check_args(args)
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
                           model_kwargs=_cli_model_kwargs(args), tensorboard_log=args.tensorboard_log)
    print(f"model written to {Path(args.out) / 'model.zip'}")
    if args.eval_instances > 0:
        print(compare_with_pursuit(model, args.scenario, args.eval_instances, ability_obs=args.ability_obs))
    return 0


def add_cli(subparsers: argparse._SubParsersAction) -> None:
    """Add ``pretrain-lower`` to the ``swarm-hrl`` command line."""
    p = subparsers.add_parser("pretrain-lower", help="pre-train the lower layer (MADDPG) on SwarmPath-v0",
                              description="Algorithm 1, lines 6-11: pre-train the lower layer (MADDPG) on "
                              "SwarmPath-v0 for E_pl episodes, then compare it with straight-line pursuit on fixed "
                              "instances.")
    defer_arguments(p, _arguments)
    p.set_defaults(func=_cmd_pretrain_lower)


def _arguments(p: argparse.ArgumentParser) -> None:
    from agents.lower.pretrain import LOWER_MODEL_DEFAULTS, PURSUIT_MODEL_DEFAULTS, pretrain_lower

    d, m = signature_defaults(pretrain_lower), LOWER_MODEL_DEFAULTS
    p.add_argument("--scenario", default=d["scenario"], type=scenario_argument,
                   help=f"scenario preset (default {d['scenario']})")
    p.add_argument("--episodes", type=int, default=d["episodes"],
                   help=f"E_pl: episodes of every batched world (default {d['episodes']})")
    p.add_argument("--n-envs", type=int, default=d["n_envs"], help=f"batched worlds (default {d['n_envs']})")
    p.add_argument("--seed", type=int, default=d["seed"],
                   help=f"seed of the model and its worlds (default {d['seed']})")
    p.add_argument("--out", default=d["out_dir"], help=f"output folder (default {d['out_dir']})")
    p.add_argument("--share-actor", default=d["share_actor"], choices=list(SHARE_MODES),
                   help=f"actor weights: one set per pursuer, per ability level or for all (default "
                        f"{d['share_actor']})")
    p.add_argument("--ability-obs", action="store_true", help="(I, 18) observations with rho_c and v_max")
    p.add_argument("--net-arch", type=int, nargs="+", default=None,
                   help=f"hidden sizes, each 1 to {MAX_WIDTH} (default 64 64)")
    p.add_argument("--action-head", default=d["action_head"], choices=list(ACTION_HEADS),
                   help="actor output: residual (pursuit + learned bounded correction, default), intercept "
                        "(the route-interception teacher + learned bounded correction, starting at the teacher), "
                        "tanh on (a0, a1) (the paper), or polar (speed, direction vector)")
    p.add_argument("--paper", action="store_true",
                   help="the paper's lower layer: tanh head, no warm start or anchor, unscaled 1-step rewards at "
                        "gamma 0.99, std 0.3 noise")
    p.add_argument("--batch-size", type=int, default=1256, help="minibatch of each gradient step (default 1256)")
    p.add_argument("--learning-rate", type=float, default=1e-3, help="learning rate of the MADDPG model (default 1e-3)")
    p.add_argument("--warm-start", default=d["warm_start"], choices=["auto", "lead", "pursuit", "intercept", "none"],
                   help="fill the buffer with (and behaviour-clone) lead pursuit (ours), straight-line pursuit or "
                        "route interception first; none: the paper's random start; auto (default): interception "
                        "rollouts without cloning for the intercept head (it is the teacher already), lead otherwise")
    p.add_argument("--anchor", default=d["anchor"], choices=["auto", "lead", "pursuit", "intercept", "none"],
                   help="regularise the actors towards a scripted policy (ours, TD3+BC style); auto (default): "
                        "the lead or interception teacher after its warm start, the interception teacher for the "
                        "intercept head, none otherwise")
    for name, kind, text in MODEL_OPTIONS:                  # default None: the model's default, quoted
        p.add_argument("--" + name.replace("_", "-"), type=kind, default=None,
                       help=text.format(m[name], pursuit=PURSUIT_MODEL_DEFAULTS.get(name)))
    p.add_argument("--actor-warmup-updates", type=int, default=0, help="critic updates before actor updates")
    p.add_argument("--checkpoint-freq", type=int, default=0, help="env steps between checkpoints (0: none)")
    p.add_argument("--eval-instances", type=int, default=100,
                   help=f"compare with straight-line pursuit on this many fixed instances (default 100, at most "
                        f"{MAX_INSTANCES}; 0: skip)")
    p.add_argument("--tensorboard-log", default=None, metavar="DIR", help="TensorBoard folder (default OUT/tb)")
    p.add_argument("--progress-bar", action="store_true", help="show a progress bar")
    p.add_argument("--verbose", type=int, default=1, help="SB3 verbosity (default 1)")

"""``swarm-hrl pretrain-upper``: pre-train the upper layer, then score its allocation."""

from __future__ import annotations

import argparse
from typing import Any

from agents.common.cli import defer_arguments, signature_defaults
from swarm_gym.constants import MAX_INSTANCES
from swarm_gym.scenario import scenario_argument
from swarm_gym.validation import check_int

#: ``--help``'s description: plain text (the module docstring of agents.upper.pretrain is reST)
DESCRIPTION = (
    "Algorithm 1, lines 1-5: pre-train the upper layer (IMVEDQN) on SwarmAlloc-v0 for E_pu episodes, each "
    "one allocation round of I steps, drawn from a pool of random training instances (the paper: E_pu = 300 "
    "episodes over 100 instances), with the static reward of eq. 4 and the loss of eq. 5. Writes OUT/model.zip, "
    "the learning curve of Fig. 4(a) (OUT/learning_curve.png and .csv) and TensorBoard logs (OUT/tb), then "
    "scores the learned allocation against the exact optimum of eq. 43 on fixed instances.")


def _cli(args: argparse.Namespace) -> None:
    from agents.evaluation.upper import allocation_table, evaluate_allocation
    from agents.upper.pretrain import pretrain_upper

    check_int("--instances", args.instances, minimum=0, maximum=MAX_INSTANCES)
    check_int("--eval-instances", args.eval_instances, minimum=0, maximum=MAX_INSTANCES)
    hp: dict[str, Any] = {}
    if args.gradient_steps is not None:
        hp["gradient_steps"] = args.gradient_steps
    model = pretrain_upper(args.scenario, episodes=args.episodes, n_instances=args.instances, seed=args.seed,
                           out_dir=args.out, use_ensemble=args.ensemble, hyperparams=hp, verbose=args.verbose,
                           tensorboard_log=args.tensorboard_log, progress_bar=not args.no_progress)
    if args.eval_instances > 0:
        res = evaluate_allocation(model, args.scenario, n_instances=args.eval_instances)
        print(allocation_table(res, f"{args.scenario}: {args.eval_instances} fixed instances, "
                                    f"after E_pu = {args.episodes} episodes (seed {args.seed})"))


def add_cli(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``pretrain-upper`` subcommand."""
    p = subparsers.add_parser("pretrain-upper", help="pre-train the upper layer on SwarmAlloc-v0 (Algorithm 1, 1-5)",
                              description=DESCRIPTION)
    defer_arguments(p, _arguments)
    p.set_defaults(func=_cli)


def _arguments(p: argparse.ArgumentParser) -> None:
    from agents.upper.pretrain import pretrain_upper

    d = signature_defaults(pretrain_upper)
    p.add_argument("--scenario", default=d["scenario"], type=scenario_argument,
                   help=f"scenario preset (default {d['scenario']})")
    p.add_argument("--episodes", type=int, default=d["episodes"],
                   help=f"E_pu, allocation rounds (default {d['episodes']})")
    p.add_argument("--instances", type=int, default=d["n_instances"],
                   help=f"size of the pool of random training instances (default {d['n_instances']}, at most "
                        f"{MAX_INSTANCES}; 0: no pool, a fresh random instance every episode)")
    p.add_argument("--seed", type=int, default=d["seed"],
                   help=f"seed of the model, the instance pool and its draw (default {d['seed']})")
    p.add_argument("--out", default=d["out_dir"], help=f"output directory (default {d['out_dir']})")
    p.add_argument("--tensorboard-log", default=None, metavar="DIR", help="TensorBoard folder (default OUT/tb)")
    p.add_argument("--ensemble", action="store_true", help="also train the ensemble and use IMVE")
    p.add_argument("--gradient-steps", type=int, default=None, help="gradient steps per env step")
    p.add_argument("--eval-instances", type=int, default=100,
                   help=f"fixed instances of the allocation-quality table (default 100, at most {MAX_INSTANCES}; "
                        "0: skip)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--verbose", type=int, default=0, help="SB3 verbosity (default 0)")

"""``swarm-hrl eval``: trained and scripted policies on a fixed instance set (Re., Ti., W.R.)."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING, Any

from agents.common.cli import defer_arguments
from swarm_gym.constants import EVAL_SEED, H_FIXED, MAX_INSTANCES
from swarm_gym.scenario import scenario_argument
from swarm_gym.validation import check_int

if TYPE_CHECKING:
    from agents.evaluation.evaluate import ComparisonTable


def split_names(text: str) -> list[str]:
    names = [s.strip() for s in text.split(",") if s.strip()]
    if not names:
        raise ValueError("--policies names no policy")
    return names


def add_cli(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``eval`` subcommand to an ``argparse`` subparsers object (``swarm-hrl eval ...``)."""
    p = subparsers.add_parser("eval", help="evaluate policies on a fixed instance set (Re., Ti., W.R.)")
    defer_arguments(p, _arguments)
    p.set_defaults(func=run_cli)
    return p


def _arguments(p: argparse.ArgumentParser) -> None:
    from agents.evaluation.scripted import DEFAULT_SCRIPTED, SCRIPTED

    p.add_argument("--scenario", default="V10", type=scenario_argument,
                   help="preset name in any case, e.g. V10, v20-o8 (default V10)")
    p.add_argument("--n-instances", type=int, default=100, help=f"instances (default 100, at most {MAX_INSTANCES})")
    p.add_argument("--seed", type=int, default=EVAL_SEED, help="base seed: instance k is seed + k")
    p.add_argument("--policies", default=",".join(DEFAULT_SCRIPTED),
                   help=f"comma-separated: {', '.join(SCRIPTED)}, uq_hrl")
    p.add_argument("--upper", default=None,
                   help="upper-layer model: an SB3 .zip (a run's upper.zip plays as its run's config.json says) "
                        "or a bundle folder (swarm-hrl export)")
    p.add_argument("--lower", default=None, help="lower-layer model: an SB3 .zip or a bundle folder")
    p.add_argument("--interaction-step", type=int, default=None,
                   help="fixed H for uq_hrl (default: as the run played it: its fixed H, else H from the upper "
                        f"model's ensemble by eq. 21, else {H_FIXED})")
    p.add_argument("--refresh-on-loss", action=argparse.BooleanOptionalAction, default=None,
                   help="uq_hrl re-allocates when an allocated evader leaves play (default: as the run was "
                        "cross-trained, its end_on_loss; off for a model without a run)")
    p.add_argument("--per-episode", action="store_true", help="B = 1 per instance (the paper's Ti.)")
    p.add_argument("--out", default=None, help="write <out>.md and <out>.csv")


def run_cli(args: argparse.Namespace) -> ComparisonTable:
    import torch as th

    from agents.evaluation.evaluate import compare
    from agents.evaluation.trained import build_policies, describe_play
    from agents.hrl.policy import HierarchicalPolicy

    th.set_num_threads(1)
    check_int("n_instances", args.n_instances, maximum=MAX_INSTANCES)      # before any model loads
    policies = build_policies(split_names(args.policies), args.upper, args.lower, args.interaction_step,
                              args.refresh_on_loss)
    table = compare(policies, args.scenario, args.n_instances, args.seed, batched=not args.per_episode,
                    out=args.out)
    print(f"torch threads: {th.get_num_threads()}")
    for name, policy in policies.items():
        if isinstance(policy, HierarchicalPolicy):
            print(f"{name}: {describe_play(policy)}")
    print(table.markdown())
    return table

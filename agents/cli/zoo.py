"""``swarm-hrl zoo train|enjoy|optimize ARGS``: rl-zoo3's own scripts with IMVEDQN and MADDPG
registered (the same as ``python -m agents.zoo ARGS``; see :mod:`agents.zoo`)."""

from __future__ import annotations

import argparse


def _cli(args: argparse.Namespace) -> int:
    from agents.common.extras import require

    require("swarm-hrl zoo", "rl_zoo3", "yaml", extra="zoo")
    from agents.zoo import run

    return run([args.script, *args.zoo_args])


def add_cli(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("zoo", help="rl-baselines3-zoo's train / enjoy / optimize with IMVEDQN and MADDPG",
                              description="Runs rl-zoo3's own script with --algo imvedqn and --algo maddpg "
                              "registered; everything after SCRIPT is rl-zoo3's arguments, e.g. swarm-hrl zoo train "
                              "--algo imvedqn --env SwarmAlloc-v0 --gym-packages swarm_gym --conf-file "
                              "zoo_configs/imvedqn.yml. 'optimize' is 'train -optimize'. Nothing in a run folder, "
                              "a conf file or an argument runs as code (agents/zoo/safety.py): run files are plain "
                              "YAML, strings are literals, conf files are .yml, models load through the safe loader.")
    p.add_argument("script", choices=["train", "enjoy", "optimize"],
                   help="rl-zoo3's script: train, enjoy (play a trained agent) or optimize (its Optuna search)")
    p.add_argument("zoo_args", nargs=argparse.REMAINDER, metavar="ARGS", help="rl-zoo3's arguments")
    p.set_defaults(func=_cli)

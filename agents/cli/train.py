"""``swarm-hrl train``: the integration training method (Algorithm 1), budgeted and resumable."""

from __future__ import annotations

import argparse
import json
import sys

from agents.common.cli import signature_defaults
from agents.hrl.config import ABLATIONS, PRESETS, parse_overrides
from agents.hrl.interrupt import INTERRUPTED_EXIT, stop_on_signal, stop_requested
from agents.hrl.itm import train_itm


def _cli(args: argparse.Namespace) -> int:
    preset, ablation, fields = args.preset, args.ablation, {}
    if args.config:                                  # the file's fields, then --set on top
        from agents.hrl.config_file import read_config_file

        preset, ablation, fields = read_config_file(args.config)
    fields = {**fields, **parse_overrides(args.set)}
    scenario = fields.pop("scenario", args.scenario)
    with stop_on_signal():                           # Ctrl-C: finish the episode, checkpoint, exit 130
        run = train_itm(scenario, preset, ablation, args.seed, args.out, resume=args.resume,
                        progress_bar=not args.no_progress, verbose=args.verbose, until_episodes=args.until_episodes,
                        **fields)
        interrupted = stop_requested()
    print(json.dumps(run.state, indent=2))
    if interrupted:
        print(f"interrupted: checkpoint in {args.out} at {run.state['cross_episodes']} cross-training episodes; "
              "continue with --resume", file=sys.stderr)
        return INTERRUPTED_EXIT
    return 0


def add_cli(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("train", help="integration training method (Algorithm 1): pre-train, then cross-train",
                              epilog=f"Ctrl-C (SIGINT) or SIGTERM: the run finishes its current episode (or "
                              f"pre-training phase), writes its checkpoint and exits with status {INTERRUPTED_EXIT}; "
                              "--resume continues it.")
    d = signature_defaults(train_itm)
    p.add_argument("--scenario", default=d["scenario"], help=f"scenario preset (default {d['scenario']})")
    p.add_argument("--preset", default=d["preset"], choices=sorted(PRESETS))
    p.add_argument("--ablation", default=d["ablation"], choices=sorted(ABLATIONS))
    p.add_argument("--seed", type=int, default=d["seed"])
    p.add_argument("--out", default=d["out"], help=f"output folder (default {d['out']})")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    p.add_argument("--until-episodes", type=int, default=None,
                   help="stop cross-training after this many episodes in all (resume later with --resume)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override an ITMConfig field of the preset, e.g. --set outcome_reward=20 (repeatable)")
    p.add_argument("--config", default=None, metavar="FILE",
                   help="YAML of ITMConfig fields (and preset, ablation), read with yaml.safe_load; replaces "
                        "--preset/--ablation, --set applies on top")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--verbose", type=int, default=0)
    p.set_defaults(func=_cli)

"""``swarm-hrl train``: the integration training method (Algorithm 1), budgeted and resumable; it
ends with a summary (:mod:`agents.cli.run_summary`)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from agents.cli.run_summary import SUMMARY_INSTANCES, summary
from agents.common.cli import EXIT_INTERRUPTED, defer_arguments, signature_defaults
from swarm_gym.constants import MAX_INSTANCES
from swarm_gym.validation import check_int


def run_settings(args: argparse.Namespace) -> dict[str, object]:
    """Scenario, preset, ablation and ITMConfig fields of a ``train`` command: the signature's
    defaults, then the ``--config`` file, then the explicit options and ``--set``."""
    from agents.itm.config import parse_overrides
    from agents.itm.config_file import checked_config, read_config_file
    from agents.itm.run import train_itm

    d = signature_defaults(train_itm)
    settings: dict[str, object] = {"scenario": d["scenario"], "preset": d["preset"], "ablation": d["ablation"]}
    if args.config:
        settings.update(read_config_file(args.config))
    settings.update({k: getattr(args, k) for k in ("scenario", "preset", "ablation") if getattr(args, k) is not None})
    settings.update(parse_overrides(args.set))
    checked_config(settings, "--set" if args.set else "train")     # one validation path for every source
    return settings


def check_args(args: argparse.Namespace) -> None:
    """``--until-episodes`` is a count (0: pre-train only); ``--resume`` needs a run to resume,
    where the library's ``resume=True`` would start one."""
    if args.until_episodes is not None:
        check_int("--until-episodes", args.until_episodes, minimum=0)
    check_int("--eval-instances", args.eval_instances, minimum=0, maximum=MAX_INSTANCES)
    if args.resume and not (Path(args.out) / "state.json").is_file():
        where = "does not exist" if not Path(args.out).exists() else "holds no state.json"
        raise ValueError(f"--resume: there is no run to resume in {args.out} (the folder {where}); "
                         "leave out --resume to start one there")


def _cli(args: argparse.Namespace) -> int:
    from agents.common.interrupt import stop_on_signal, stop_requested
    from agents.itm.pretraining import finished_upper_seconds
    from agents.itm.run import train_itm

    check_args(args)
    settings = run_settings(args)
    with stop_on_signal():                           # Ctrl-C: finish the episode, checkpoint, exit 130
        run = train_itm(seed=args.seed, out=args.out, resume=args.resume, progress_bar=not args.no_progress,
                        verbose=args.verbose, until_episodes=args.until_episodes,
                        tensorboard_log=args.tensorboard_log, **settings)
        interrupted = stop_requested()
    print("\n".join(summary(run, args.eval_instances)))
    if interrupted and run.state.phase != "done":
        cfg, phase = run.config, run.state.phase
        both = phase == "upper" and cfg.parallel_pretrain and cfg.pretrain_upper and cfg.pretrain_lower
        kept = both and finished_upper_seconds(Path(args.out)) is not None
        layers = ("the lower layer (the upper one finished and is kept)" if kept else
                  "both layers" if both else f"the {phase} layer")
        where = (f"checkpoint in {args.out} at {run.state.cross_episodes} cross-training episodes"
                 if phase == "cross" else
                 f"{args.out} stopped in the pre-training of {layers}, which --resume runs again")
        print(f"interrupted: {where}; continue with --resume", file=sys.stderr)
        return EXIT_INTERRUPTED
    return 0


def add_cli(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("train", help="integration training method (Algorithm 1): pre-train, then cross-train",
                              epilog=f"Ctrl-C (SIGINT) or SIGTERM: cross-training finishes its current episode and "
                              "writes its checkpoint, a pre-training phase stops at once (and runs again on resume); "
                              f"the command exits with status {EXIT_INTERRUPTED} and --resume continues the run.")
    defer_arguments(p, _arguments)
    p.set_defaults(func=_cli)


def _arguments(p: argparse.ArgumentParser) -> None:
    from agents.itm.config import ABLATIONS, PRESETS
    from agents.itm.run import train_itm

    d = signature_defaults(train_itm)
    p.add_argument("--config", default=None, metavar="FILE",
                   help="YAML settings (an 'itm:' mapping of preset, ablation and ITMConfig fields, e.g. the best "
                   "trial that swarm-hrl tune writes); the options below override it")
    p.add_argument("--scenario", default=None, help=f"scenario preset (default {d['scenario']})")
    p.add_argument("--preset", default=None, choices=sorted(PRESETS), help=f"(default {d['preset']})")
    p.add_argument("--ablation", default=None, choices=sorted(ABLATIONS), help=f"(default {d['ablation']})")
    p.add_argument("--seed", type=int, default=d["seed"], help=f"training seed (default {d['seed']})")
    p.add_argument("--out", default=d["out"], help=f"output folder (default {d['out']})")
    p.add_argument("--resume", action="store_true",
                   help="continue the run in --out from its last checkpoint (an error where --out holds no run)")
    p.add_argument("--until-episodes", type=int, default=None,
                   help="stop cross-training after this many episodes in all, 0: after the pre-training (--resume "
                        "later continues exactly)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override an ITMConfig field of the preset, e.g. --set outcome_reward=20 (repeatable)")
    p.add_argument("--tensorboard-log", default=None, metavar="DIR",
                   help="TensorBoard root: one folder per phase (default OUT/tb; docs/usage.md, 'TensorBoard')")
    p.add_argument("--eval-instances", type=int, default=SUMMARY_INSTANCES,
                   help=f"the closing summary's W.R. of a finished run on this many fixed instances (default "
                        f"{SUMMARY_INSTANCES}, at most {MAX_INSTANCES}; 0: skip it)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars or progress lines")
    p.add_argument("--verbose", type=int, default=0, help="SB3 verbosity, and the run's own messages (default 0)")

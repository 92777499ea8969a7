"""``swarm-hrl reproduce EXPERIMENT``: one of the paper's tables or figures (agents/reproduce)."""

from __future__ import annotations

import argparse

from agents.common.cli import defer_arguments, signature_defaults
from swarm_gym.scenario import scenario_argument


def _cli(args: argparse.Namespace) -> int:
    from agents.reproduce import reproduce, status

    if args.status:
        print("\n".join(status(args.experiment, quick=args.quick, seeds=args.seeds, out=args.out,
                                jobs_root=args.jobs, preset=args.preset, sizes=args.sizes)))
        return 0
    paths = reproduce(args.experiment, quick=args.quick, seeds=args.seeds, workers=args.workers,
                      ray_address=args.ray, out=args.out, jobs_root=args.jobs, preset=args.preset,
                      sizes=args.sizes)
    for p in paths:
        print(f"wrote {p}")
    return 0


def add_cli(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("reproduce", help="one of the paper's tables or figures: train, evaluate, write "
                              "CSV/Markdown/PNG under OUT/EXPERIMENT")
    defer_arguments(p, _arguments)
    p.set_defaults(func=_cli)


def _arguments(p: argparse.ArgumentParser) -> None:
    from agents.itm.config import PRESETS
    from agents.reproduce import EXPERIMENTS, reproduce

    d = signature_defaults(reproduce)
    p.add_argument("experiment", choices=list(EXPERIMENTS), help="the table or figure to reproduce")
    p.add_argument("--quick", action="store_true", help="tiny budgets (seconds per job), for a first look")
    p.add_argument("--seeds", type=int, nargs="+", default=list(d["seeds"]), help="training seeds (default 0 1 2)")
    p.add_argument("--workers", type=int, default=d["workers"], help="local worker processes (default 1)")
    p.add_argument("--ray", default=None, metavar="ADDRESS", help="run the jobs on this Ray cluster (the 'ray' "
                   "extra)")
    p.add_argument("--out", default=d["out"], help=f"results folder (default {d['out']})")
    p.add_argument("--jobs", default=None, help="job folders (default OUT/jobs); a finished job is reused "
                   "while its arguments and code are unchanged")
    p.add_argument("--preset", default=d["preset"], choices=sorted(PRESETS),
                   help=f"ITM budgets of a full run (default {d['preset']}: the paper's E_pu and E_pl with E_c = 30, "
                   "as the method's results were trained)")
    p.add_argument("--sizes", nargs="+", default=None, metavar="SIZE", type=scenario_argument,
                   help="only these of the experiment's sizes (training sizes; table3: test sizes), e.g. V10")
    p.add_argument("--status", action="store_true",
                   help="list the experiment's jobs (done, stale, running, partial, to run) without running any")

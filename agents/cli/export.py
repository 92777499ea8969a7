"""``swarm-hrl export RUN_DIR --out BUNDLE``: a finished ITM run as a deployment bundle."""

from __future__ import annotations

import argparse


def _cli(args: argparse.Namespace) -> int:
    from agents.deploy.export import export_run

    path = export_run(args.run_dir, args.out, onnx=not args.no_onnx)
    print(f"wrote bundle {path}: " + ", ".join(sorted(p.name for p in path.iterdir())))
    return 0


def add_cli(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("export", help="write a trained run's networks as safetensors + JSON (+ ONNX), "
                              "for SwarmCommander and other runtimes")
    p.add_argument("run_dir", metavar="RUN_DIR", help="a finished ITM run folder (swarm-hrl train --out)")
    p.add_argument("--out", required=True, metavar="BUNDLE", help="the bundle folder to write")
    p.add_argument("--no-onnx", action="store_true", help="skip the ONNX graphs")
    p.set_defaults(func=_cli)

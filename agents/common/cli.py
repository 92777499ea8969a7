"""The one convention for running a subcommand's module directly: ``python -m MODULE ARGS`` is
``swarm-hrl COMMAND ARGS`` (the module's ``add_cli(subparsers)`` adds the subcommand to both)."""

from __future__ import annotations

import argparse
import inspect
import sys
from collections.abc import Callable, Sequence
from typing import Any


def subcommand_main(add_cli: Callable[[Any], Any], command: str, argv: Sequence[str] | None = None) -> int:
    """Parse ``argv`` (default: the process's arguments) as ``swarm-hrl COMMAND argv`` and run it.

    :return: the exit status: the subcommand's integer result, else 0.
    """
    parser = argparse.ArgumentParser(prog="swarm-hrl")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    add_cli(sub)
    if command not in sub.choices:
        raise RuntimeError(f"add_cli did not add the subcommand {command!r}")
    args = parser.parse_args([command, *(sys.argv[1:] if argv is None else argv)])
    return run_parsed(parser, args)


def run_parsed(parser: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    """Run the parsed subcommand; a ValueError (bad input) becomes argparse's one-line error, exit 2.

    :return: the exit status: the subcommand's integer result, else 0.
    """
    try:
        result = args.func(args)
    except ValueError as exc:
        parser.error(str(exc))
    return result if isinstance(result, int) else 0


def signature_defaults(fn: Callable[..., Any]) -> dict[str, Any]:
    """The keyword defaults of ``fn``: a subcommand's defaults come from the function it calls, so
    that each default is written once (in the signature) and the help text quotes it."""
    return {name: prm.default for name, prm in inspect.signature(fn).parameters.items()
            if prm.default is not inspect.Parameter.empty}

"""What every subcommand shares: how it runs (bad input is a one-line error) and where its
defaults come from (the signature of the function it calls)."""

from __future__ import annotations

import argparse
import inspect
from collections.abc import Callable
from typing import Any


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

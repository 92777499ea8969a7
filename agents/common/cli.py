"""What every subcommand shares: how it runs (bad input is a one-line error, exit status 2),
where its defaults come from (the signature of the function it calls), and when its options are
added (:func:`defer_arguments`: when it is used, so that ``swarm-hrl --help`` and ``--version``
import none of the libraries the subcommands need)."""

from __future__ import annotations

import argparse
import inspect
from collections.abc import Callable, Sequence
from typing import Any, NoReturn

#: exit status of bad input (argparse's), and of an interrupted command (128 + SIGINT)
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130
#: exceptions that mean bad input (a value, a path the user gave): one line, not a traceback
INPUT_ERRORS: tuple[type[BaseException], ...] = (ValueError, OSError)


class OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line, ``PROG: error: MESSAGE``, exit status 2
    (argparse prints its usage first; the usage is in ``--help``)."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {one_line(message)} (see {self.prog} --help)\n")


class SubcommandParser(OneLineParser):
    """The parser of one subcommand (``prog`` is ``swarm-hrl COMMAND``).

    Its options may wait until it is used (:func:`defer_arguments`): they are added when it parses
    or formats its help, so that building the whole command line imports only what the
    subcommands' names and one-line help need. An argument it does not know is its own error,
    ``swarm-hrl COMMAND: error: unrecognized arguments: ... (see swarm-hrl COMMAND --help)``, not the
    top-level parser's (argparse hands a subcommand's leftovers up to it)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._deferred: list[Callable[[argparse.ArgumentParser], None]] = []

    def defer(self, build: Callable[[argparse.ArgumentParser], None]) -> None:
        """Call ``build(self)`` when the parser is first used."""
        self._deferred.append(build)

    def complete(self) -> None:
        """Add the deferred options now (a caller that walks ``_actions`` calls it first)."""
        while self._deferred:
            self._deferred.pop(0)(self)

    def parse_known_args(self, args: Sequence[str] | None = None,
                         namespace: argparse.Namespace | None = None) -> tuple[argparse.Namespace, list[str]]:
        self.complete()
        namespace, extras = super().parse_known_args(args, namespace)
        if extras:
            self.error(f"unrecognized arguments: {' '.join(extras)}")
        return namespace, extras

    def format_usage(self) -> str:
        self.complete()
        return super().format_usage()

    def format_help(self) -> str:
        self.complete()
        return super().format_help()


def defer_arguments(parser: argparse.ArgumentParser, build: Callable[[argparse.ArgumentParser], None]) -> None:
    """Add the options of ``build(parser)`` when ``parser`` is used if it is a
    :class:`SubcommandParser` (``swarm-hrl``'s own), else now (any other ``argparse`` parser)."""
    if isinstance(parser, SubcommandParser):
        parser.defer(build)
    else:
        build(parser)


def one_line(text: str) -> str:
    return " ".join(str(text).split())


def run_parsed(parser: argparse.ArgumentParser, args: argparse.Namespace, debug: bool = False) -> int:
    """Run the parsed subcommand.

    Bad input (:data:`INPUT_ERRORS`) ends in one line ``swarm-hrl COMMAND: error: MESSAGE`` on
    stderr and exit status 2; Ctrl-C in ``swarm-hrl COMMAND: interrupted`` and 130. With ``debug``
    both propagate with their traceback. Any other exception is a bug and keeps its traceback.

    :return: the exit status: the subcommand's integer result, else 0.
    :raises SystemExit: on bad input or an interrupt.
    """
    prog = f"{parser.prog} {args.command}" if getattr(args, "command", None) else parser.prog
    try:
        result = args.func(args)
    except INPUT_ERRORS as exc:
        if debug:
            raise
        parser.exit(EXIT_USAGE, f"{prog}: error: {one_line(str(exc)) or type(exc).__name__}\n")
    except KeyboardInterrupt:
        if debug:
            raise
        parser.exit(EXIT_INTERRUPTED, f"{prog}: interrupted\n")
    return result if isinstance(result, int) and not isinstance(result, bool) else 0


def signature_defaults(fn: Callable[..., Any]) -> dict[str, Any]:
    """The keyword defaults of ``fn``: a subcommand's defaults come from the function it calls, so
    that each default is written once (in the signature) and the help text quotes it."""
    return {name: prm.default for name, prm in inspect.signature(fn).parameters.items()
            if prm.default is not inspect.Parameter.empty}

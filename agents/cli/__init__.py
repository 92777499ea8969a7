"""The ``swarm-hrl`` command line (``python -m agents.cli``)."""

from agents.cli.main import BUILTIN_SUBCOMMANDS, SUBCOMMANDS, build_parser, main, register_subcommands

__all__ = ["BUILTIN_SUBCOMMANDS", "SUBCOMMANDS", "build_parser", "main", "register_subcommands"]

"""The command line's own text: ``--version`` and ``--help`` import none of the heavy libraries,
every option says what it does, help is plain text, and a subcommand's errors name it."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

import pytest

from agents import cli

ROOT = Path(__file__).resolve().parents[1]
#: what the subcommands need and the command line's own text must not import
HEAVY = ("torch", "stable_baselines3", "matplotlib", "optuna", "onnx", "onnxruntime")


@pytest.mark.parametrize("argv", [["--version"], ["--help"]])
def test_version_and_help_import_no_heavy_library(argv, tmp_path):
    code = ("import sys\nfrom agents.cli.main import main\ntry:\n    main(sys.argv[1:])\nexcept SystemExit as e:\n"
            f"    assert e.code == 0, e.code\nprint(sorted(m for m in {HEAVY!r} if m in sys.modules))\n")
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    res = subprocess.run([sys.executable, "-c", code, *argv], cwd=tmp_path, env=env, capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.splitlines()[-1] == "[]"
    assert ("swarm-hrl " if argv == ["--version"] else "usage: swarm-hrl") in res.stdout


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    return next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices


def test_every_option_of_every_command_has_help():
    parser = cli.build_parser()
    missing = []
    for name, p in [("swarm-hrl", parser), *_subparsers(parser).items()]:
        if hasattr(p, "complete"):                  # the options that wait until the subcommand is used
            p.complete()
        for action in p._actions:
            if isinstance(action, (argparse._HelpAction, argparse._VersionAction, argparse._SubParsersAction)):
                continue
            if not action.help or action.help == argparse.SUPPRESS:
                missing.append(f"{name} {'/'.join(action.option_strings) or action.dest}")
    assert missing == []


def test_subcommand_options_wait_until_it_is_used():
    parser = cli.build_parser()
    train = _subparsers(parser)["train"]
    assert "--seed" not in train._option_string_actions       # building the command line added none yet
    args = parser.parse_args(["train", "--seed", "3"])
    assert args.seed == 3 and "--seed" in train._option_string_actions


def test_help_is_plain_text(capsys):
    with pytest.raises(SystemExit):
        cli.main(["pretrain-upper", "--help"])
    text = capsys.readouterr().out
    assert "E_pu" in text and "eq. 43" in text
    for markup in (":func:", ":class:", ":mod:", "``", "~agents"):
        assert markup not in text


@pytest.mark.parametrize("argv", [["train", "--bogus", "1"], ["eval", "--n-instances", "2", "extra"],
                                  ["render", "a", "b"]])
def test_an_unknown_argument_of_a_subcommand_names_it(capsys, argv):
    with pytest.raises(SystemExit) as exc:
        cli.main(argv)
    assert exc.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    command = argv[0]
    assert len(lines) == 1
    assert lines[0].startswith(f"swarm-hrl {command}: error: unrecognized arguments: ")
    assert lines[0].endswith(f"(see swarm-hrl {command} --help)")


def test_an_unknown_command_is_the_top_levels_error(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["trian"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("swarm-hrl: error: argument COMMAND: invalid choice: 'trian'")
    assert err.endswith("(see swarm-hrl --help)")

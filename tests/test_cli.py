"""The swarm-hrl command line: every registered subcommand is there, and registration fails loudly."""

from __future__ import annotations

import argparse
import sys

import pytest
from PIL import Image

from agents import cli
from swarm_gym.scenario import preset


def test_every_registered_subcommand_is_present():
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    expected = set(cli.BUILTIN_SUBCOMMANDS) | set(cli.SUBCOMMANDS)
    assert expected == set(sub.choices)
    for command in expected:                       # each parses its --help without error
        with pytest.raises(SystemExit) as exc:
            parser.parse_args([command, "--help"])
        assert exc.value.code == 0


@pytest.fixture
def fake_package(tmp_path, monkeypatch):
    pkg = tmp_path / "fakeplug"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "good.py").write_text(
        "def add_cli(sub):\n"
        "    p = sub.add_parser('hello')\n"
        "    p.add_argument('--n', type=int, default=2)\n"
        "    p.set_defaults(func=lambda a: a.n + 1)\n")
    (pkg / "silent.py").write_text("def add_cli(sub):\n    pass\n")
    (pkg / "nohook.py").write_text("X = 1\n")
    (pkg / "broken.py").write_text("import a_module_that_does_not_exist_xyz\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    yield
    for name in [m for m in sys.modules if m.startswith("fakeplug")]:
        monkeypatch.delitem(sys.modules, name)


def test_registered_module_adds_its_subcommand(fake_package):
    parser = cli.build_parser({"hello": "fakeplug.good"})
    args = parser.parse_args(["hello", "--n", "4"])
    assert args.func(args) == 5


@pytest.mark.parametrize("registry, error, match", [
    ({"hello": "fakeplug.missing"}, ModuleNotFoundError, "fakeplug.missing"),
    ({"hello": "nopackage_xyz.mod"}, ModuleNotFoundError, "nopackage_xyz"),
    ({"hello": "fakeplug.broken"}, ModuleNotFoundError, "a_module_that_does_not_exist_xyz"),
    ({"hello": "fakeplug.nohook"}, RuntimeError, "has no add_cli"),
    ({"hello": "fakeplug.silent"}, RuntimeError, "did not add its subcommand.*hello"),
    ({"hello": "fakeplug.good", "bye": "fakeplug.good"}, RuntimeError, "bye"),
])
def test_registration_fails_loudly(fake_package, registry, error, match):
    """A renamed or broken module makes the command line fail, not lose a subcommand silently."""
    with pytest.raises(error, match=match):
        cli.build_parser(registry)


def test_cli_calibrate_subcommand(capsys):
    assert cli.main(["calibrate", "--scenarios", "V10", "--n-instances", "3", "--policies", "stand-still"]) == 0
    assert f"| V10 | {preset('V10').capture_radius_scale:g} | 300 | 3 |" in capsys.readouterr().out


def test_cli_demo_writes_gif_and_png(tmp_path, capsys):
    # without a trained run the demo evaluates and films the scripted policies only
    assert cli.main(["demo", "--out", str(tmp_path), "--no-train", "--n-instances", "0", "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "episode.gif" in text
    with Image.open(tmp_path / "episode.gif") as im:
        assert im.format == "GIF" and im.n_frames > 20 and im.size == (640, 360)
    with Image.open(tmp_path / "trajectory.png") as im:
        assert im.format == "PNG" and im.size[0] > 1000


def test_bad_input_is_a_one_line_error(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["pretrain-upper", "--episodes", "0"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["swarm-hrl pretrain-upper: error: episodes must be a positive integer, got 0"]


@pytest.mark.parametrize("command, fn, pairs", [
    ("pretrain-upper", "agents.upper.pretrain:pretrain_upper",
     {"scenario": "scenario", "episodes": "episodes", "instances": "n_instances", "seed": "seed", "out": "out_dir"}),
    ("pretrain-lower", "agents.lower.pretrain:pretrain_lower",
     {"scenario": "scenario", "episodes": "episodes", "n_envs": "n_envs", "seed": "seed", "out": "out_dir",
      "share_actor": "share_actor", "action_head": "action_head"}),
    ("train", "agents.itm.run:train_itm",
     {"scenario": "scenario", "preset": "preset", "ablation": "ablation", "seed": "seed", "out": "out"}),
])
def test_subcommand_defaults_are_the_functions(command, fn, pairs):
    """Each default is written once, in the signature of the function the subcommand calls."""
    import importlib
    import inspect

    module, name = fn.split(":")
    sig = inspect.signature(getattr(importlib.import_module(module), name)).parameters
    args = cli.build_parser().parse_args([command])
    effective = vars(args)
    if command == "train":                 # scenario, preset, ablation: the signature's unless --config sets them
        from agents.cli.train import run_settings

        effective = {**effective, **run_settings(args)}
    for arg, param in pairs.items():
        assert effective[arg] == sig[param].default, (arg, param)


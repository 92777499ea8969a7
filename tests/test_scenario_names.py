"""One rule for scenario names: a preset may be written in any case (``v10``, ``V20_o8``), and
every command and the Python API carry it on in its canonical spelling (``V10``, ``V20-O8``), so
that a run's files, its resume and its tables name one scenario; an unknown name is an error
everywhere."""

from __future__ import annotations

import argparse

import pytest

from agents import cli
from agents.itm.config import ITMConfig, make_config
from swarm_gym.scenario import preset, resolve, scenario_name

SPELLINGS = [("v10", "V10"), ("V10-O4", "V10"), ("v20_o8", "V20-O8"), ("v15-PAPER", "V15-paper"),
             ("V35-O8-paper", "V35-O8-paper")]


@pytest.mark.parametrize("text, name", SPELLINGS)
def test_any_case_is_the_preset_and_its_canonical_name(text, name):
    assert scenario_name(text) == name == preset(text).name == resolve(text).name
    assert preset(text) == preset(name)


@pytest.mark.parametrize("bad", ["V11", "x10", "V10-O5", ""])
def test_an_unknown_name_is_an_error_in_any_spelling(bad):
    with pytest.raises(ValueError, match="unknown"):
        scenario_name(bad)
    with pytest.raises(ValueError, match="unknown"):
        ITMConfig(scenario=bad)


def test_a_run_config_keeps_the_canonical_name():
    """config.json is compared on resume: ``--scenario v10`` and ``--scenario V10`` are one run."""
    assert ITMConfig(scenario="v20_o8").scenario == "V20-O8"
    assert make_config("quick", scenario="v10").to_json() == make_config("quick", scenario="V10").to_json()


def _choices(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    return next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices


@pytest.mark.parametrize("command, option", [("eval", "--scenario"), ("demo", "--scenario"), ("render", "--scenario"),
                                             ("pretrain-upper", "--scenario"), ("pretrain-lower", "--scenario"),
                                             ("calibrate", "--scenarios"), ("reproduce", "--sizes")])
def test_every_command_reads_a_scenario_in_any_case(command, option, capsys):
    parser = cli.build_parser()
    head = [command, "table2"] if command == "reproduce" else [command]
    args = parser.parse_args([*head, option, "v20_o8"])
    value = getattr(args, option.lstrip("-").replace("-", "_"))
    assert value in ("V20-O8", ["V20-O8"])
    with pytest.raises(SystemExit) as exc:
        parser.parse_args([*head, option, "V11"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"swarm-hrl {command}: error: argument {option}: unknown scenario 'V11'; presets are ")


def test_train_and_tune_carry_the_canonical_name(tmp_path):
    """(Their --scenario may come from a config file: ITMConfig spells it.)"""
    from agents.cli.train import run_settings
    from agents.cli.tune import base_settings

    parser = cli.build_parser()
    args = parser.parse_args(["train", "--scenario", "v15", "--out", str(tmp_path)])
    assert make_config(**run_settings(args)).scenario == "V15"
    args = parser.parse_args(["tune", "--scenario", "v15"])
    assert base_settings(args)["scenario"] == "V15"


def test_reproduce_takes_sizes_in_any_case(tmp_path):
    from agents.reproduce import status

    lines = status("table2", quick=True, sizes=["v10"], out=tmp_path)
    assert any("/V10/" in line for line in lines) and not any("v10" in line for line in lines)

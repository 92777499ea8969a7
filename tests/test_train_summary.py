"""``swarm-hrl train`` ends with a summary: where the models are and how to bundle them, the wall
time of each phase, and the W.R. of a finished run on a few fixed instances."""

from __future__ import annotations

import json

import yaml

from agents.cli.main import main
from agents.cli.run_summary import seconds_text, wall_time_text
from agents.itm.branch import branch
from agents.itm.config import make_config
from tests.test_itm import TINY


def test_wall_times_read_as_phases():
    assert [seconds_text(s) for s in (0.4, 42, 65, 3599.6, 11_220)] == ["0 s", "42 s", "1 min 05 s", "1 h 00 min",
                                                                        "3 h 07 min"]
    assert wall_time_text({"pretrain": 130.0, "upper": 100.0, "lower": 125.0, "cross": 60.0}) == (
        "pre-training 2 min 10 s (upper 1 min 40 s and lower 2 min 05 s, at once), cross-training 1 min 00 s; "
        "3 min 10 s in all")
    assert wall_time_text({"upper": 10.0, "lower": 20.0}) == (
        "upper pre-training 10 s, lower pre-training 20 s; 30 s in all")
    assert wall_time_text({}) == "none yet"


def _tiny_config_file(tmp_path):
    path = tmp_path / "tiny.yml"
    path.write_text(yaml.safe_dump(json.loads(json.dumps(TINY))))
    return path


def test_a_finished_run_ends_with_its_models_wall_times_and_win_rate(tmp_path, itm_run, capsys):
    out = branch(itm_run, tmp_path / "run", make_config("quick", **TINY))       # pre-trained: cross-train only
    assert main(["train", "--config", str(_tiny_config_file(tmp_path)), "--out", str(out), "--resume",
                 "--eval-instances", "3", "--no-progress"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == f"trained {out} (V10, seed 0): 2 of 2 cross-training episodes"
    assert lines[1] == (f"  models: {out / 'upper.zip'} and {out / 'lower.zip'}; a bundle for SwarmCommander and "
                        f"ONNX: swarm-hrl export {out} --out {tmp_path / 'run-bundle'}")
    assert lines[2].startswith("  wall time: pre-training ") and "cross-training " in lines[2]
    assert lines[3].startswith("  W.R. on 3 V10 instances (seeds 10000..10002): ")
    assert lines[4] == f"  run state: {out / 'state.json'}"
    assert len(lines) == 5


def test_the_win_rate_can_be_skipped_and_a_budgeted_run_says_how_to_go_on(tmp_path, itm_run, capsys):
    out = branch(itm_run, tmp_path / "run", make_config("quick", **TINY))
    assert main(["train", "--config", str(_tiny_config_file(tmp_path)), "--out", str(out), "--resume",
                 "--until-episodes", "1", "--eval-instances", "0", "--no-progress"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == (f"stopped {out} (V10, seed 0) at 1 of 2 cross-training episodes; the same command with "
                        "--resume continues it")
    assert lines[1] == (f"  pre-trained layers: {out / 'upper_pretrain' / 'model.zip'} and "
                        f"{out / 'lower_pretrain' / 'model.zip'}")
    assert not any("W.R." in line for line in lines)

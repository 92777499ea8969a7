"""The training subcommands' handlers run end to end: pretrain-lower, train (--config, --set), the
demo's automatic resume."""

from __future__ import annotations

import json

import pytest
import yaml

from agents.cli.main import main
from agents.deploy.model_files import load_layer
from agents.itm.generations import checkpoint_dir
from tests.test_itm import TINY


def test_pretrain_lower_handler_writes_a_model_and_compares_it(tmp_path, capsys):
    out = tmp_path / "lower"
    assert main(["pretrain-lower", "--scenario", "V10", "--episodes", "1", "--n-envs", "2", "--out", str(out),
                 "--net-arch", "16", "--batch-size", "64", "--warm-start", "none", "--anchor", "none",
                 "--eval-instances", "2", "--verbose", "0", "--gamma", "0.9"]) == 0
    text = capsys.readouterr().out
    assert f"model written to {out / 'model.zip'}" in text and "pursuit" in text
    model = load_layer(out / "model.zip", "lower")
    assert model.gamma == 0.9 and model.batch_size == 64 and model.num_timesteps > 0


def test_train_handler_takes_the_config_file_and_set_on_top(tmp_path, capsys):
    cfg = tmp_path / "tiny.yml"
    cfg.write_text(yaml.safe_dump({**json.loads(json.dumps(TINY)), "e_c": 4}))
    out = tmp_path / "run"
    assert main(["train", "--config", str(cfg), "--out", str(out), "--until-episodes", "1", "--set", "e_c=3",
                 "--seed", "1", "--no-progress"]) == 0
    assert "at 1 of 3 cross-training episodes" in capsys.readouterr().out      # the handler's summary
    state = json.loads((out / "state.json").read_text())
    saved = json.loads((out / "config.json").read_text())
    assert saved["e_c"] == 3 and saved["e_pu"] == TINY["e_pu"]            # --set over the file over the preset
    assert state["phase"] == "cross" and state["cross_episodes"] == 1
    assert load_layer(checkpoint_dir(out) / "upper.zip", "upper").num_timesteps == state["upper_timesteps"]


@pytest.mark.slow
def test_demo_resumes_an_interrupted_run(tmp_path, capsys, monkeypatch):
    from agents.itm import config
    from agents.itm.run import train_itm

    monkeypatch.setitem(config.PRESETS, "tiny", {**TINY, "e_c": 2})     # a preset small enough for a test
    out = tmp_path / "demo"
    train_itm("V10", "tiny", seed=0, out=out / "itm", until_episodes=1)   # an interrupted demo run
    assert main(["demo", "--out", str(out), "--preset", "tiny", "--n-instances", "2", "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "(resuming)" in text
    state = json.loads((out / "itm" / "state.json").read_text())
    assert state["phase"] == "done" and state["cross_episodes"] == 2
    assert (out / "itm" / "upper.zip").is_file() and "| UQ-HRL |" in (out / "results.md").read_text()

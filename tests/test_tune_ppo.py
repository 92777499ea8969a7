"""swarm-hrl tune --algo e2e-ppo: the end-to-end PPO baseline's search space and settings, and a real
two-trial study on SQLite that a second worker resumes, through the command line."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

optuna = pytest.importorskip("optuna")

from agents.baselines.e2e_ppo import PPO_DEFAULTS, PPO_KEYS, REWARD_DEFAULTS, WIDTH  # noqa: E402
from agents.tune.ppo import (  # noqa: E402
    PPO_KNOBS,
    PPOObjective,
    default_params,
    score,
    stage_budget,
    study_settings,
    train_kwargs,
)
from agents.tune.space import settings_from_params, suggest_params  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)}
#: a study of tiny trials: one world of 40 steps, two stages of 16 world steps each
TINY_SET = ["n_worlds=1", "env_steps=32", "wall_seconds=null", "overrides.max_steps=40", "ppo.n_steps=16",
            "ppo.batch_size=80", "ppo.n_epochs=1"]
#: the knobs a tiny study samples (n_steps and batch_size stay the tiny ones)
TINY_KNOBS = "learning_rate,ent_coef,capture_reward,outcome_reward,progress_shaping,width"


def test_every_knob_lands_in_a_setting_train_e2e_ppo_takes() -> None:
    trial = optuna.trial.FixedTrial({k.name: k.choices[0] if k.choices else k.low for k in PPO_KNOBS})
    base = study_settings({})
    settings = settings_from_params(suggest_params(trial, PPO_KNOBS), base, PPO_KNOBS)
    assert set(settings["ppo"]) <= set(PPO_KEYS) and set(settings["reward"]) <= set(REWARD_DEFAULTS)
    assert len(settings["ppo"]) + len(settings["reward"]) + 1 == len(PPO_KNOBS)          # + width
    kwargs = train_kwargs(settings)
    assert kwargs["learning_rate"] == 5e-5 and kwargs["width"] == 32 and "ppo" not in kwargs
    assert base == {"scenario": "V10", "n_worlds": 8, "wall_seconds": 180.0}              # the study's default


def test_the_learners_defaults_are_a_point_of_the_space() -> None:
    params = default_params()
    for knob in PPO_KNOBS:
        value = params[knob.name]
        assert value in knob.choices if knob.choices else knob.low <= value <= knob.high, knob.name
    settings = settings_from_params(params, study_settings({}), PPO_KNOBS)
    assert settings["ppo"] == {k: PPO_DEFAULTS[k] for k in settings["ppo"]}
    assert settings["reward"] == REWARD_DEFAULTS and settings["width"] == WIDTH


def test_study_settings_are_checked_before_any_trial() -> None:
    assert study_settings({"ppo.gamma": 0.95, "overrides.max_steps": 40})["ppo"] == {"gamma": 0.95}
    with pytest.raises(ValueError, match="not a setting"):
        study_settings({"e_c": 3})
    with pytest.raises(ValueError, match="gamma"):
        study_settings({"ppo.gamma": "high"})
    with pytest.raises(ValueError, match="reward: bonus"):
        study_settings({"reward.bonus": 1.0})
    with pytest.raises(ValueError, match="budget"):
        study_settings({"wall_seconds": None})
    assert stage_budget({"wall_seconds": 180.0, "env_steps": 100}, 1, 3) == {"wall_seconds": 60.0, "env_steps": 34}


def test_the_value_is_the_win_rate_with_ties_broken_by_captures() -> None:
    assert score(1, 0.0, 50) > score(0, 1.0, 50)                   # no number of captures outranks a win
    assert score(0, 0.5, 50) > score(0, 0.2, 50) > score(0, 0.0, 50) == 0.0
    assert score(7, 0.3, 50) == pytest.approx(7 / 50 + 0.3 / 51)


def test_the_held_out_instances_are_never_a_tuning_set(tmp_path) -> None:
    with pytest.raises(ValueError, match="held-out"):
        PPOObjective(study_settings({}), tmp_path, n_instances=20, eval_seed=19_990)
    PPOObjective(study_settings({}), tmp_path, n_instances=20, eval_seed=30_000)


def tune(tmp_path: Path, n_trials: int) -> str:
    cmd = [sys.executable, "-m", "agents.cli", "tune", "--algo", "e2e-ppo", "--study-name", "ppo",
           "--n-trials", str(n_trials), "--stages", "2", "--n-instances", "4", "--out", str(tmp_path / "tune"),
           "--sampler", "random", "--sampler-seed", "0", "--knobs", TINY_KNOBS, "--no-progress"]
    for item in TINY_SET:
        cmd += ["--set", item]
    done = subprocess.run(cmd, cwd=tmp_path, env=ENV, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    return done.stdout


def test_a_two_trial_study_on_sqlite_and_its_resume(tmp_path) -> None:
    out = tune(tmp_path, 2)
    assert "ran 2 trial(s); the study holds 2" in out
    storage = f"sqlite:///{tmp_path / 'tune' / 'ppo.db'}"
    study = optuna.load_study(study_name="ppo", storage=storage)
    assert len(study.trials) == 2
    assert {t.state for t in study.trials} <= {optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED}
    knobs = TINY_KNOBS.split(",")
    assert study.trials[0].params == {k: v for k, v in default_params().items() if k in knobs}     # measured first
    for t in study.trials:
        assert set(t.params) == set(knobs)
        assert t.intermediate_values and all(0.0 <= v <= 1.0 + 1 / 5 for v in t.intermediate_values.values())
        assert set(t.user_attrs["stage_1"]) == {"world_steps", "wins", "captured"}
    trial_dir = tmp_path / "tune" / "ppo" / "trials" / f"trial_{study.trials[0].number}"
    assert json.loads((trial_dir / "config.json").read_text())["trained_steps"] >= 16
    best = tmp_path / "tune" / "ppo" / "best.json"
    if any(t.state == optuna.trial.TrialState.COMPLETE for t in study.trials):
        settings = json.loads(best.read_text())["settings"]
        assert "env_steps" not in settings and settings["overrides"] == {"max_steps": 40}
    summary = (tmp_path / "tune" / "ppo" / "summary.md").read_text()
    table = [line for line in summary.splitlines() if line.startswith("| ")]
    assert len(table) == 1 + 2 and "| progress_shaping |" in table[0]               # a header, a row per trial
    assert "ran 1 trial(s); the study holds 3" in tune(tmp_path, 3)            # a second worker resumes it


@pytest.mark.parametrize("args, message", [
    (["--set", "e_c=3"], "--set e_c: not a setting of the end-to-end PPO study"),
    (["--preset", "quick"], "--preset: not settings of --algo e2e-ppo"),
    (["--knobs", "omega1"], "--knobs 'omega1': choose from learning_rate"),
    (["--eval-seed", "20000"], "overlap the held-out set"),
])
def test_bad_study_settings_are_one_line_errors(tmp_path, monkeypatch, capsys, args, message) -> None:
    from agents import cli

    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:
        cli.main(["tune", "--algo", "e2e-ppo", "--no-progress", *args])
    lines = capsys.readouterr().err.strip().splitlines()
    assert exc.value.code == 2 and len(lines) == 1 and message in lines[0], lines
    assert not (tmp_path / "runs").exists()                              # nothing written

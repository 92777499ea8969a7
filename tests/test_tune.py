"""swarm-hrl tune: the search space, config files, pruning of diverging trials, and workers sharing a
study on SQLite and on a real PostgreSQL server (started by .ci/run)."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import uuid
from pathlib import Path

import pytest

optuna = pytest.importorskip("optuna")

from agents.cli.tune import base_settings  # noqa: E402
from agents.itm.config_file import config_from_settings, read_config_file  # noqa: E402
from agents.tune import KNOBS, Objective, report_points, settings_from_params  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)}
#: the environment variable through which .ci/run hands the tests its PostgreSQL server
PG_DSN_VAR = "SWARM_HRL_TEST_POSTGRES_DSN"
TINY_YAML = """\
itm:
  preset: quick
  e_pu: 20
  e_pl: 1
  e_c: 2
  lower_envs: 2
  checkpoint_every: 1
  n_instances: 10
  cross_train_upper: true
  lower_warm_start: null
  overrides: {max_steps: 40}
  upper_kwargs: {learning_starts: 20, batch_size: 16, buffer_size: 5000, imve_starts: 2,
                 ensemble_gradient_steps: 0, policy_kwargs: {net_arch: [16]}}
  ensemble: {n_members: 3, hidden_sizes: [16, 16]}
  imitation_iterations: 1
  imitation_games: 2
  imitation_updates: 20
  cross_guard_instances: 0
"""


@pytest.fixture
def tiny_yaml(tmp_path):
    path = tmp_path / "tiny.yml"
    path.write_text(TINY_YAML)
    return path


def tiny_base(path: Path) -> dict:
    return base_settings(argparse.Namespace(config=str(path), scenario=None, preset=None, ablation=None, set=[]))


def workers(tmp_path: Path, storage: str | None, study: str, n_trials: int, n: int = 2) -> list[str]:
    """Start ``n`` tune workers at once on one study; wait; return each one's stdout."""
    cmd = [sys.executable, "-m", "agents.cli", "tune", "--config", str(tmp_path / "tiny.yml"), "--study-name", study,
           "--n-trials", str(n_trials), "--stages", "2", "--n-instances", "4", "--out", str(tmp_path / "tune"),
           "--sampler", "random", "--no-progress"] + (["--storage", storage] if storage else [])
    procs = [subprocess.Popen(cmd, cwd=tmp_path, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(n)]
    outs = [p.communicate(timeout=600) for p in procs]
    for p, (_out, err) in zip(procs, outs, strict=True):
        assert p.returncode == 0, err[-3000:]
    return [o for o, _ in outs]


# ---- pure parts ------------------------------------------------------------------------------
def test_report_points_spread_over_cross_training():
    assert report_points(6, 3) == [2, 4, 6]
    assert report_points(2, 3) == [1, 2]
    assert report_points(60, 1) == [60]
    with pytest.raises(ValueError, match="stages"):
        report_points(6, 0)


def test_every_knob_lands_in_a_valid_config(tiny_yaml):
    """A random point of the whole space is an ITMConfig with each value at its knob's place."""
    base = tiny_base(tiny_yaml)
    trial = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=1)).ask()
    from agents.tune import suggest_params

    params = suggest_params(trial)
    assert set(params) == {k.name for k in KNOBS}
    assert params["h_min"] <= params["h_max"]
    config = config_from_settings(settings_from_params(params, base))
    assert config.overrides["w1"] == params["omega1"] and config.overrides["max_steps"] == 40
    assert config.truncation["omega3"] == params["omega3"] and config.truncation["n_max"] == params["n_max"]
    assert config.ensemble["n_members"] == params["n_members"] and config.ensemble["hidden_sizes"] == [16, 16]
    assert config.upper_kwargs["learning_rate"] == params["upper_learning_rate"]
    assert config.upper_kwargs["buffer_size"] == 5000                    # the base's other keys stay
    assert config.outcome_reward == params["outcome_reward"]
    with pytest.raises(ValueError, match="unknown tuning parameter 'omega9'"):
        settings_from_params({"omega9": 1.0}, base)


@pytest.mark.parametrize("text, match", [
    ("itm:\n  e_cc: 3\n", r"unknown key.*e_cc"),
    ("itm:\n  e_c: three\n", r"e_c must be int, got str"),
    ("itm:\n  use_imve: 1\n", r"use_imve must be bool"),
    ("itm:\n  e_c: true\n", r"e_c must be int, got bool"),
    ("itm:\n  truncation: {omega9: 1.0}\n", r"truncation: unknown key.*omega9"),
    ("itm:\n  truncation: {h_min: 15, h_max: 13}\n", r"h_min=15 must not exceed h_max=13"),
    ("itm:\n  ensemble: {members: 3}\n", r"ensemble: unknown key.*members"),
    ("itm:\n  preset: huge\n", r"preset must be one of"),
    ("itm:\n  e_c: 0\n", r"ITMConfig\.e_c"),
    ("other: {}\n", r"unknown key.*other"),
    ("itm: {}\nextra: 1\n", r"unknown key.*extra"),
    ("itm: !!python/object/apply:os.system ['echo hi']\n", "not safe YAML"),
])
def test_config_file_errors_name_the_field(tmp_path, text, match):
    """tune's best.yml layout (an ``itm:`` mapping) goes through the same checks as any config file
    (tests/test_config_file.py): each error names the file and the field."""
    path = tmp_path / "bad.yml"
    path.write_text(text)
    with pytest.raises(ValueError, match=match) as exc:
        read_config_file(path)
    assert str(exc.value).startswith(path.name)


def test_a_diverging_trial_is_pruned_not_a_crash(tmp_path, tiny_yaml):
    """An upper learning rate of 1e9 sends the Q-loss to inf: the trial is pruned and says why; the
    study goes on with the next trial."""
    knobs = tuple(k for k in KNOBS if k.name == "upper_learning_rate")
    objective = Objective(tiny_base(tiny_yaml), tmp_path / "trials", n_instances=4, stages=2, knobs=knobs)
    study = optuna.create_study(direction="maximize")
    with pytest.warns(UserWarning, match="out of range"):
        study.enqueue_trial({"upper_learning_rate": 1e9})
        study.optimize(objective, n_trials=1)
    trial = study.trials[0]
    assert trial.state == optuna.trial.TrialState.PRUNED
    assert trial.user_attrs["pruned_because"].startswith("diverged:")
    assert "inf" in trial.user_attrs["pruned_because"] or "nan" in trial.user_attrs["pruned_because"].lower()


@pytest.mark.parametrize("pruner", ["median", "halving"])
def test_a_trial_below_earlier_ones_is_pruned_at_its_first_report(tmp_path, tiny_yaml, pruner):
    """The staged reports reach the pruner: after an earlier trial that reported 2.0 at every step
    (above any win rate), a real trial is stopped at its first report (1 episode of 2)."""
    from optuna.distributions import FloatDistribution

    from agents.tune import make_pruner

    study = optuna.create_study(direction="maximize", pruner=make_pruner(pruner, n_startup_trials=1))
    dist = {"omega3": FloatDistribution(0.1, 8.0, log=True)}
    # (successive halving reads an earlier trial's rungs from its system attributes)
    study.add_trial(optuna.trial.create_trial(params={"omega3": 4.0}, distributions=dist, value=2.0,
                                              intermediate_values={1: 2.0, 2: 2.0},
                                              system_attrs={"completed_rung_0": 2.0, "completed_rung_1": 2.0}))
    knobs = tuple(k for k in KNOBS if k.name == "omega3")
    study.optimize(Objective(tiny_base(tiny_yaml), tmp_path / "trials", n_instances=4, stages=2, knobs=knobs),
                   n_trials=1)
    trial = study.trials[1]
    assert trial.state == optuna.trial.TrialState.PRUNED
    assert list(trial.intermediate_values) == [1] and trial.intermediate_values[1] <= 1.0
    assert trial.user_attrs["pruned_because"].endswith("after 1 episodes")


@pytest.mark.parametrize("backend", ["sqlite", "postgresql"])
def test_the_budget_lock_excludes_a_second_worker(tmp_path, backend):
    """Counting the trials and asking for one is a critical section: a second holder waits."""
    import threading
    import time

    from agents.tune.study import budget_lock, driver_url, make_storage

    if backend == "postgresql":
        url = os.environ.get(PG_DSN_VAR)
        if not url:
            pytest.skip(f"{PG_DSN_VAR} is not set: .ci/run starts a PostgreSQL 15 server and sets it")
    else:
        url = f"sqlite:///{tmp_path / 'lock.db'}"
    rdb = make_storage(url)
    study = optuna.create_study(storage=rdb, study_name=f"lock-{uuid.uuid4().hex[:8]}")
    order: list[str] = []
    b_waiting = threading.Event()

    def second() -> None:
        b_waiting.set()
        with budget_lock(study, driver_url(url), rdb):
            order.append("B in")

    with budget_lock(study, driver_url(url), rdb):
        order.append("A in")
        thread = threading.Thread(target=second)
        thread.start()
        b_waiting.wait(10)
        time.sleep(0.5)                              # B is at the lock by now (no timing is asserted)
        order.append("A out")
    thread.join(30)
    assert order == ["A in", "A out", "B in"]


# ---- workers ---------------------------------------------------------------------------------
@pytest.mark.slow       # the default suite runs two workers on PostgreSQL (.ci/run) and the SQLite budget lock
def test_two_workers_on_one_sqlite_file_respect_n_trials_in_total(tmp_path, tiny_yaml):
    outs = workers(tmp_path, None, "sq", n_trials=3)
    storage = f"sqlite:///{tmp_path / 'tune' / 'sq.db'}"
    study = optuna.load_study(study_name="sq", storage=storage)
    trials = study.get_trials(deepcopy=False)
    assert len(trials) == 3
    finished = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)
    assert all(t.state in finished for t in trials)
    assert all(t.intermediate_values for t in trials if t.state == optuna.trial.TrialState.COMPLETE)
    assert sum(int(o.split("this worker ran ")[1].split()[0]) for o in outs) == 3
    assert read_config_file(tmp_path / "tune" / "sq" / "best.yml")["e_c"] == 2


def in_process_worker(tmp_path: Path, tiny_yaml: Path, study: str, n_trials: int, **base_changes):
    from agents.tune import run_worker
    from agents.tune.study import default_storage

    base = {**tiny_base(tiny_yaml), **base_changes}
    objective = Objective(base, tmp_path / study, n_instances=4, stages=2)
    return run_worker(objective, default_storage(tmp_path, study), study, n_trials, "random",
                      best_file=tmp_path / study / "best.yml")


def test_resuming_a_study_by_name_adds_to_it(tmp_path, tiny_yaml):
    in_process_worker(tmp_path, tiny_yaml, "again", 1)
    result = in_process_worker(tmp_path, tiny_yaml, "again", 2)
    assert result.ran == 1 and [t.number for t in result.study.trials] == [0, 1]
    with pytest.raises(ValueError, match="other fixed settings"):
        in_process_worker(tmp_path, tiny_yaml, "again", 3, e_c=4)


@pytest.mark.slow
def test_best_trial_is_a_config_that_train_runs(tmp_path, tiny_yaml):
    import json

    result = in_process_worker(tmp_path, tiny_yaml, "best", 1)
    best = result.study.best_trial
    res = subprocess.run([sys.executable, "-m", "agents.cli", "train", "--config", str(result.best_file), "--out",
                          str(tmp_path / "itm"), "--no-progress", "--set", "e_c=1"],
                         cwd=tmp_path, env=ENV, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    saved = json.loads((tmp_path / "itm" / "config.json").read_text())
    assert saved["truncation"]["omega3"] == best.params["omega3"] and saved["e_c"] == 1
    assert saved["overrides"]["w2"] == best.params["omega2"]


def test_two_workers_on_postgresql_share_one_study(tmp_path, tiny_yaml):
    dsn = os.environ.get(PG_DSN_VAR)
    if not dsn:
        pytest.skip(f"{PG_DSN_VAR} is not set: .ci/run starts a PostgreSQL 15 server and sets it")
    pytest.importorskip("psycopg2", reason="psycopg2-binary is in the tune extra")
    name = f"pg-{uuid.uuid4().hex[:8]}"
    workers(tmp_path, dsn, name, n_trials=3)
    from agents.tune.study import make_storage

    study = optuna.load_study(study_name=name, storage=make_storage(dsn))
    trials = study.get_trials(deepcopy=False)
    assert len(trials) == 3
    assert len({t.user_attrs["worker"] for t in trials}) == 2          # both workers' trials, one study


def test_the_example_config_file_is_the_quick_preset():
    from agents.itm.config import make_config

    assert config_from_settings(read_config_file(ROOT / "zoo_configs" / "itm.yml")).to_json() \
        == make_config("quick").to_json()

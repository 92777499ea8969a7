"""rl-zoo3 through the launcher: its own train and -optimize run IMVEDQN and MADDPG on tiny budgets."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

optuna = pytest.importorskip("optuna")
pytest.importorskip("rl_zoo3", reason="rl-zoo3 is the zoo extra (pip install -e '.[zoo]')")

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)}


def zoo(tmp_path: Path, *args: str, launcher: tuple[str, ...] = ("-m", "agents.zoo")) -> subprocess.CompletedProcess:
    common = ["--gym-packages", "swarm_gym", "-f", str(tmp_path / "logs"), "--seed", "3", "--num-threads", "1",
              "--verbose", "0"]
    return subprocess.run([sys.executable, *launcher, *args, *common],
                          cwd=tmp_path, env=ENV, capture_output=True, text=True, timeout=600)


def test_register_adds_both_algorithms_to_rl_zoo3_tables():
    import rl_zoo3
    import rl_zoo3.hyperparams_opt as opt

    from agents.lower import MADDPG
    from agents.upper import IMVEDQN
    from agents.zoo import register

    register()
    assert rl_zoo3.ALGOS["imvedqn"] is IMVEDQN and rl_zoo3.ALGOS["maddpg"] is MADDPG
    assert {"imvedqn", "maddpg"} <= set(opt.HYPERPARAMS_SAMPLER) & set(opt.HYPERPARAMS_CONVERTER)


@pytest.mark.parametrize("name", ["imvedqn", "maddpg"])
def test_converter_gives_the_sampled_keywords(name):
    """rl-zoo3's --trial-id reloads a trial through the converter: it must equal what the sampler gave."""
    from agents.zoo import CONVERTERS, SAMPLERS

    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
    trial = study.ask()
    sampled = SAMPLERS[name](trial, 2, 1, {"using_her_replay_buffer": False})
    assert CONVERTERS[name](trial.params) == sampled
    assert 0 < sampled["gamma"] < 1 and sampled["policy_kwargs"]["net_arch"]


def test_zoo_train_imvedqn_on_swarm_alloc(tmp_path):
    res = zoo(tmp_path, "train", "--algo", "imvedqn", "--env", "SwarmAlloc-v0",
              "--conf-file", str(ROOT / "zoo_configs" / "imvedqn.yml"), "-n", "250", "--eval-freq", "-1")
    assert res.returncode == 0, res.stderr[-3000:]
    model = tmp_path / "logs" / "imvedqn" / "SwarmAlloc-v0_1" / "SwarmAlloc-v0.zip"
    assert model.is_file()
    from agents.upper import IMVEDQN

    assert IMVEDQN.load(model, device="cpu").num_timesteps >= 250
    res = zoo(tmp_path, "enjoy", "--algo", "imvedqn", "--env", "SwarmAlloc-v0", "--exp-id", "1", "--no-render",
              "-n", "30")                                   # rl-zoo3's enjoy plays the saved model
    assert res.returncode == 0, res.stderr[-3000:]
    assert f"Loading {model}" in res.stdout


def test_zoo_train_maddpg_on_swarm_path_through_swarm_hrl_zoo(tmp_path):
    res = zoo(tmp_path, "zoo", "train", "--algo", "maddpg", "--env", "SwarmPath-v0",
              "--conf-file", str(ROOT / "zoo_configs" / "maddpg.yml"), "-n", "300", "--eval-freq", "-1",
              "-params", "n_envs:2", "learning_starts:100", "batch_size:64", launcher=("-m", "agents.cli"))
    assert res.returncode == 0, res.stderr[-3000:]
    model = tmp_path / "logs" / "maddpg" / "SwarmPath-v0_1" / "SwarmPath-v0.zip"
    assert model.is_file()
    from agents.lower import MADDPG

    loaded = MADDPG.load(model, device="cpu")
    assert loaded.num_timesteps >= 300 and loaded.batch_size == 64


@pytest.mark.slow     # rl-zoo3's Optuna mode; the samplers and converters are tested above, our tuning in test_tune
def test_zoo_optimize_two_trials_with_a_pruner(tmp_path):
    storage = f"sqlite:///{tmp_path / 'zoo.db'}"
    res = zoo(tmp_path, "optimize", "--algo", "imvedqn", "--env", "SwarmAlloc-v0",
              "--conf-file", str(ROOT / "zoo_configs" / "imvedqn.yml"), "-n", "240", "--n-trials", "2",
              "--n-evaluations", "2", "--eval-episodes", "2", "--n-startup-trials", "1", "--pruner", "median",
              "--sampler", "random", "--no-optim-plots", "--storage", storage, "--study-name", "zoo-test")
    assert res.returncode == 0, res.stderr[-3000:]
    study = optuna.load_study(study_name="zoo-test", storage=storage)
    trials = study.get_trials(deepcopy=False)
    assert len(trials) == 2
    done = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)
    assert all(t.state in done for t in trials)
    assert all(t.intermediate_values for t in trials)        # reported, so the pruner had values to judge
    assert list((tmp_path / "logs" / "imvedqn").glob("report_SwarmAlloc-v0_2-trials-*.csv"))


def test_zoo_train_imvedqn_with_the_ensemble_on_swarm_hrl(tmp_path):
    """The SwarmHRL-v0 section: ensemble and truncation keywords are YAML mappings that reach IMVEDQN.
    The conf file is named by its file name alone: the packaged one (the command runs in tmp_path)."""
    res = zoo(tmp_path, "train", "--algo", "imvedqn", "--env", "SwarmHRL-v0",
              "--conf-file", "imvedqn.yml", "-n", "40", "--eval-freq", "-1")
    assert res.returncode == 0, res.stderr[-3000:]
    assert f"Loading hyperparameters from: {ROOT / 'zoo_configs' / 'imvedqn.yml'}" in res.stdout
    from agents.upper import IMVEDQN

    model = IMVEDQN.load(tmp_path / "logs" / "imvedqn" / "SwarmHRL-v0_1" / "SwarmHRL-v0.zip", device="cpu")
    assert model.use_ensemble and model.ensemble_kwargs["n_members"] == 5
    assert model.truncation.h_min == 13 and model.truncation.h_max == 19


def test_an_unknown_conf_file_name_is_one_line_listing_the_packaged_names(tmp_path, monkeypatch, capsys):
    from agents import cli

    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:
        cli.main(["zoo", "train", "--algo", "imvedqn", "--env", "SwarmAlloc-v0", "--gym-packages", "swarm_gym",
                  "-f", str(tmp_path / "logs"), "--conf-file", "imvdqn.yml", "-n", "40"])
    assert exc.value.code == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        "swarm-hrl zoo: error: --conf-file 'imvdqn.yml' does not exist, and no packaged config has that name "
        "(packaged: imvedqn.yml, itm.yml, maddpg.yml)"]

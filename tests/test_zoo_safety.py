"""``swarm-hrl zoo`` runs no code from a run folder, a zoo conf file or an argument: payloads that
rl-zoo3 alone would run (its UnsafeLoader YAML, ``eval``, ``.py`` conf files, config-named classes,
SB3's unpickling load) are one-line errors, exit status 2, and their sentinel file never appears."""

from __future__ import annotations

import json
import pickle
import shutil
from pathlib import Path

import pytest
import yaml

pytest.importorskip("rl_zoo3", reason="rl-zoo3 is the zoo extra (pip install -e '.[zoo]')")

from agents import cli  # noqa: E402
from tests.test_safe_load import Payload, _b64, _data, _rewrite_zip  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
ENV_ID = "SwarmAlloc-v0"
COMMON = ["--env", ENV_ID, "--gym-packages", "swarm_gym", "--seed", "3", "--verbose", "0"]
TRAIN = ["train", "--algo", "imvedqn", *COMMON, "--num-threads", "1", "--eval-freq", "-1"]


def _code(sentinel: Path) -> str:
    """Python that writes the sentinel: what an attacker's file would run."""
    return f"exec(\"open({str(sentinel)!r}, 'w').write('ran')\")"


def _tag(sentinel: Path) -> str:
    """A YAML value that UnsafeLoader turns into that call."""
    return f"!!python/object/apply:builtins.exec [\"open({str(sentinel)!r}, 'w').write('ran')\"]"


def _refused(capsys, args: list[str], message: str, sentinel: Path) -> None:
    with pytest.raises(SystemExit) as exc:
        cli.main(["zoo", *args])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("swarm-hrl zoo: error: ") and message in lines[0], lines[0]
    assert not sentinel.exists(), "the payload ran"


@pytest.fixture(scope="module")
def zoo_run(tmp_path_factory) -> Path:
    """The logs folder of one tiny ``swarm-hrl zoo train`` of IMVEDQN (test_zoo.py's recipe)."""
    logs = tmp_path_factory.mktemp("zoo") / "logs"
    conf = str(ROOT / "zoo_configs" / "imvedqn.yml")
    assert cli.main(["zoo", *TRAIN, "-f", str(logs), "--conf-file", conf, "-n", "250"]) == 0
    assert (logs / "imvedqn" / f"{ENV_ID}_1" / f"{ENV_ID}.zip").is_file()
    return logs


@pytest.fixture
def run_copy(zoo_run, tmp_path) -> Path:
    """A copy of :func:`zoo_run` to plant payloads in."""
    logs = tmp_path / "logs"
    shutil.copytree(zoo_run, logs)
    return logs


def _enjoy(logs: Path, algo: str = "imvedqn") -> list[str]:
    return ["enjoy", "--algo", algo, *COMMON, "-f", str(logs), "--exp-id", "1", "--no-render", "-n", "30"]


def test_rl_zoo3_alone_runs_the_payloads(run_copy, tmp_path):
    """The controls: without the launcher's guard rl-zoo3 runs the YAML tag and the eval payload."""
    import argparse

    import rl_zoo3.utils

    stats = run_copy / "imvedqn" / f"{ENV_ID}_1" / ENV_ID
    (stats / "config.yml").write_text(f"planted: {_tag(tmp_path / 'yaml_ran')}\n")
    rl_zoo3.utils.get_saved_hyperparams(str(stats))
    assert (tmp_path / "yaml_ran").exists()
    parser = argparse.ArgumentParser()
    parser.add_argument("--env-kwargs", nargs="+", action=rl_zoo3.utils.StoreDict)
    parser.parse_args(["--env-kwargs", f"x:{_code(tmp_path / 'eval_ran')}"])
    assert (tmp_path / "eval_ran").exists()


def test_a_zoo_run_still_enjoys(zoo_run, capsys):
    """rl-zoo3's run files (OrderedDict tags) load; the model loads through the safe loader; every
    patch is undone afterwards."""
    import rl_zoo3.enjoy
    import rl_zoo3.utils
    from stable_baselines3.common.vec_env import VecNormalize

    load = VecNormalize.load
    assert cli.main(["zoo", *_enjoy(zoo_run)]) == 0
    assert f"Loading {zoo_run / 'imvedqn' / f'{ENV_ID}_1' / f'{ENV_ID}.zip'}" in capsys.readouterr().out
    assert rl_zoo3.utils.yaml is yaml and rl_zoo3.enjoy.ALGOS is rl_zoo3.ALGOS
    assert "eval" not in vars(rl_zoo3.utils) and VecNormalize.load == load


def _plant_yaml(stats: Path, name: str, sentinel: Path) -> None:
    text = (stats / name).read_text()
    assert text.startswith("!!python/object/apply:collections.OrderedDict\n- - - ")
    (stats / name).write_text(text.replace("- - - ", f"- - - planted\n    - {_tag(sentinel)}\n  - - ", 1))


def _plant_zip(stats: Path, sentinel: Path) -> None:
    model = stats.parent / f"{ENV_ID}.zip"
    data = _data(model)
    data["exploit"] = {":type:": "<class 'builtins.object'>", ":serialized:": _b64(sentinel)}
    _rewrite_zip(model, stats / "m.zip", {"data": json.dumps(data).encode()})
    shutil.move(stats / "m.zip", model)


def _plant_vec_normalize(stats: Path, sentinel: Path) -> None:
    text = (stats / "config.yml").read_text()
    (stats / "config.yml").write_text(text.replace("- - - ", "- - - normalize\n    - true\n  - - ", 1))
    (stats / "vecnormalize.pkl").write_bytes(pickle.dumps(Payload(sentinel)))


def _plant_other_algo(stats: Path, sentinel: Path) -> None:
    _plant_zip(stats, sentinel)
    shutil.copytree(stats.parents[1], stats.parents[2] / "ppo")       # logs/ppo/SwarmAlloc-v0_1/...


ENJOY_CASES = {
    "config.yml tag": (lambda stats, s: _plant_yaml(stats, "config.yml", s), "imvedqn", "config.yml: not plain YAML"),
    "args.yml tag": (lambda stats, s: _plant_yaml(stats, "args.yml", s), "imvedqn", "args.yml: not plain YAML"),
    "pickle in the zip": (_plant_zip, "imvedqn", "'exploit'"),
    "VecNormalize pickle": (_plant_vec_normalize, "imvedqn", "vecnormalize.pkl is a pickle"),
    "another algorithm": (_plant_other_algo, "ppo", "loads only imvedqn and maddpg models"),
}


@pytest.mark.parametrize("case", list(ENJOY_CASES))
def test_enjoy_refuses_a_planted_run(run_copy, tmp_path, capsys, case):
    plant, algo, message = ENJOY_CASES[case]
    sentinel = tmp_path / "ran"
    plant(run_copy / "imvedqn" / f"{ENV_ID}_1" / ENV_ID, sentinel)
    _refused(capsys, _enjoy(run_copy, algo), message, sentinel)


def _conf(tmp_path: Path, **extra) -> str:
    """zoo_configs/imvedqn.yml's SwarmAlloc-v0 section with ``extra`` keys, as a new conf file."""
    section = yaml.safe_load((ROOT / "zoo_configs" / "imvedqn.yml").read_text())[ENV_ID]
    (tmp_path / "conf.yml").write_text(yaml.safe_dump({ENV_ID: {**section, **extra}}))
    return str(tmp_path / "conf.yml")


def _train_case(case: str, tmp_path: Path, sentinel: Path) -> tuple[list[str], str]:
    """(the arguments after ``train``'s common ones, the error's words) of one payload."""
    if case == "policy_kwargs string":
        return ["--conf-file", _conf(tmp_path, policy_kwargs=f"{_code(sentinel)} or {{}}")], "not a Python literal"
    if case == "normalize string":
        return ["--conf-file", _conf(tmp_path, normalize=f"{_code(sentinel)} or {{}}")], "not a Python literal"
    if case in (".py conf file", "module conf file"):
        (tmp_path / "evil_conf.py").write_text(f"{_code(sentinel)}\nhyperparams = {{}}\n")
        name = str(tmp_path / "evil_conf.py") if case == ".py conf file" else "evil_conf"
        return ["--conf-file", name], "reads only YAML conf files"
    if case == "env_wrapper module":
        (tmp_path / "evil_wrapper.py").write_text(f"{_code(sentinel)}\nWrapper = object\n")
        return ["--conf-file", _conf(tmp_path, env_wrapper="evil_wrapper.Wrapper")], "'evil_wrapper.Wrapper'"
    if case == "callback function":
        return ["--conf-file", _conf(tmp_path, callback=[{"builtins.open": {"file": str(sentinel), "mode": "w"}}])], \
            "'builtins.open' is not a class"
    if case == "callback in an allowed package":
        (tmp_path / "evil.pkl").write_bytes(pickle.dumps(Payload(sentinel)))
        name = "stable_baselines3.common.save_util.load_from_pkl"
        return ["--conf-file", _conf(tmp_path, callback=[{name: {"path": str(tmp_path / "evil.pkl")}}])], \
            f"'{name}' is not a class"
    if case == "--env-kwargs code":
        return ["--conf-file", _conf(tmp_path), "--env-kwargs", f"x:{_code(sentinel)}"], "not a Python literal"
    assert case == "--hyperparams code"
    return ["--conf-file", _conf(tmp_path), "-params", f"gamma:{_code(sentinel)}"], "not a Python literal"


TRAIN_CASES = ["policy_kwargs string", "normalize string", ".py conf file", "module conf file", "env_wrapper module",
               "callback function", "callback in an allowed package", "--env-kwargs code", "--hyperparams code"]


@pytest.mark.parametrize("case", TRAIN_CASES)
def test_train_refuses_code_in_a_conf_file_or_argument(tmp_path, monkeypatch, capsys, case):
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))                       # where a named module would import from
    sentinel = tmp_path / "ran"
    args, message = _train_case(case, tmp_path, sentinel)
    _refused(capsys, [*TRAIN, "-f", str(tmp_path / "logs"), "-n", "50", *args], message, sentinel)


@pytest.mark.parametrize("plant", ["pickle in the zip", "replay buffer pickle"])
def test_train_refuses_a_planted_trained_agent(run_copy, tmp_path, capsys, plant):
    stats = run_copy / "imvedqn" / f"{ENV_ID}_1" / ENV_ID
    sentinel = tmp_path / "ran"
    if plant == "pickle in the zip":
        _plant_zip(stats, sentinel)
    else:
        (stats.parent / "replay_buffer.pkl").write_bytes(pickle.dumps(Payload(sentinel)))
    message = "'exploit'" if plant == "pickle in the zip" else "replay_buffer.pkl is a pickle"
    _refused(capsys, [*TRAIN, "-f", str(tmp_path / "out"), "-n", "50", "--conf-file", _conf(tmp_path),
                      "--trained-agent", str(stats.parent / f"{ENV_ID}.zip")], message, sentinel)


def test_train_continues_a_trained_agent_through_the_safe_loader(zoo_run, tmp_path, capsys):
    """--trained-agent loads through the safe loader: the 30 steps stay below learning_starts, so the
    continued model keeps the trained Q-network (rl-zoo3 restarts the step count)."""
    import torch as th

    from agents.deploy.model_files import load_layer

    model = zoo_run / "imvedqn" / f"{ENV_ID}_1" / f"{ENV_ID}.zip"
    out = tmp_path / "out"
    assert cli.main(["zoo", *TRAIN, "-f", str(out), "-n", "30", "--conf-file", _conf(tmp_path),
                     "--trained-agent", str(model)]) == 0
    assert "Loading pretrained agent" in capsys.readouterr().out
    trained, again = (load_layer(p, "upper").policy.state_dict() for p in
                      (model, out / "imvedqn" / f"{ENV_ID}_1" / f"{ENV_ID}.zip"))
    online = [k for k in trained if "target" not in k]
    assert online and all(th.equal(trained[k], again[k]) for k in online)


def test_run_file_loader_builds_rl_zoo3s_tags_from_plain_data(tmp_path):
    """What rl-zoo3's ``yaml.dump`` writes (OrderedDict, tuple) loads; every other Python tag is refused."""
    from collections import OrderedDict

    from agents.common.errors import ConfigError
    from agents.zoo.safety import load_run_file

    written = OrderedDict([("env_kwargs", {"size": (3, 4)}), ("seed", 3)])
    (tmp_path / "args.yml").write_text(yaml.dump(written))
    with open(tmp_path / "args.yml") as f:
        assert load_run_file(f) == written
    for text in ("x: !!python/name:os.system", "!!python/object/apply:collections.OrderedDict [[a, b]]",
                 "x: !!python/object/new:collections.OrderedDict []"):
        (tmp_path / "bad.yml").write_text(text)
        with open(tmp_path / "bad.yml") as f, pytest.raises(ConfigError, match="bad.yml: not plain YAML"):
            load_run_file(f)

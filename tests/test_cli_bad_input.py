"""Bad input that was a traceback, a silent acceptance or a process without bound is one line,
``swarm-hrl COMMAND: error: ...``, exit status 2: instance counts past :data:`MAX_INSTANCES`, run
folders whose ``config.json`` or ``state.json`` is damaged, layer widths and batch sizes of zero,
``train --until-episodes -1`` and ``train --resume`` where there is no run.

Where a command would go on to work (train, evaluate, allocate millions of worlds) the work is
replaced by a stand-in that fails the test, so nothing here trains beyond the shared tiny run."""

from __future__ import annotations

import functools
import json
import shutil
from pathlib import Path

import pytest

from agents import cli
from agents.common.errors import CorruptModelError, ModelFileError
from agents.common.json_files import read_json_object
from swarm_gym.constants import MAX_INSTANCES

HUGE = "1000000000000"
BOUND = f"must be at most {MAX_INSTANCES}, got {HUGE}"


def _stand_in(fn):
    """``fn``'s signature (the command line takes its defaults from it), and a failed test if called."""

    @functools.wraps(fn)
    def fail(*args, **kwargs):
        raise AssertionError(f"the command went on to {fn.__name__} on bad input")

    return fail


def _one_line_error(capsys, command: str, argv: list[str]) -> str:
    with pytest.raises(SystemExit) as exc:
        cli.main([command, *argv])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"swarm-hrl {command}: error: "), lines[0]
    assert "Traceback" not in err
    return lines[0]


# --------------------------------------------------------------------------------------------
# 1. instance counts have an upper bound, checked before any work
@pytest.fixture
def no_work(monkeypatch):
    """Every command's work replaced by a :func:`_stand_in` (in the modules that define it: the
    subcommands import it when they run)."""
    import agents.evaluation.evaluate as evaluate
    import agents.evaluation.trained as trained
    import agents.lower.pretrain as lower
    import agents.tune as tune
    import agents.upper.pretrain as upper
    import swarm_gym.calibrate.runner as calibrate
    from agents.itm.run import ITMRun

    for module, name in ((evaluate, "compare"), (trained, "build_policies"), (calibrate, "calibration_table"),
                         (lower, "pretrain_lower"), (upper, "pretrain_upper"), (tune, "Objective"), (ITMRun, "run")):
        monkeypatch.setattr(module, name, _stand_in(getattr(module, name)))


COUNTS = [
    ("eval", ["--n-instances", HUGE], f"n_instances {BOUND}"),
    ("demo", ["--no-train", "--n-instances", HUGE], f"--n-instances {BOUND}"),
    ("calibrate", ["--n-instances", HUGE], f"--n-instances {BOUND}"),
    ("pretrain-lower", ["--eval-instances", HUGE], f"--eval-instances {BOUND}"),
    ("pretrain-upper", ["--instances", HUGE], f"--instances {BOUND}"),
    ("pretrain-upper", ["--eval-instances", HUGE], f"--eval-instances {BOUND}"),
    ("pretrain-upper", ["--instances", "-1"], "--instances must be a non-negative integer, got -1"),
    ("pretrain-lower", ["--eval-instances", "-1"], "--eval-instances must be a non-negative integer, got -1"),
    ("tune", ["--n-instances", HUGE], f"--n-instances {BOUND}"),
    ("train", ["--set", f"n_instances={HUGE}"], f"ITMConfig.n_instances {BOUND}"),
    ("train", ["--set", "cross_guard_instances=" + HUGE], f"ITMConfig.cross_guard_instances {BOUND}"),
]


@pytest.mark.parametrize("command, args, message", COUNTS, ids=[f"{c} {' '.join(a)}" for c, a, _ in COUNTS])
def test_instance_counts_are_bounded(tmp_path, monkeypatch, capsys, no_work, command, args, message):
    monkeypatch.chdir(tmp_path)
    assert message in _one_line_error(capsys, command, args)
    assert not any(tmp_path.iterdir())                        # nothing written


def test_the_library_bounds_instance_sets_too():
    from agents.evaluation.evaluate import instance_seeds
    from agents.itm.config import make_config

    assert len(instance_seeds(MAX_INSTANCES)) == MAX_INSTANCES
    with pytest.raises(ValueError, match=f"n_instances must be at most {MAX_INSTANCES}, got {MAX_INSTANCES + 1}"):
        instance_seeds(MAX_INSTANCES + 1)
    with pytest.raises(ValueError, match=f"ITMConfig.n_instances must be at most {MAX_INSTANCES}"):
        make_config("quick", "none", n_instances=MAX_INSTANCES + 1)
    with pytest.raises(ValueError, match="ITMConfig.n_instances must be a positive integer, got 0"):
        make_config("quick", "none", n_instances=0)


def test_pretrain_upper_says_what_zero_instances_means(capsys):
    """0 is the library's "no pool, a fresh random instance every episode", not an empty pool."""
    with pytest.raises(SystemExit):
        cli.main(["pretrain-upper", "--help"])
    assert "0: no pool, a fresh random instance every episode" in " ".join(capsys.readouterr().out.split())


# --------------------------------------------------------------------------------------------
# 3. widths and batch sizes of the lower layer
LOWER = [
    (["--net-arch", "0"], "--net-arch takes hidden-layer sizes from 1 to 4096, got 0"),
    (["--net-arch", "-4"], "--net-arch takes hidden-layer sizes from 1 to 4096, got -4"),
    (["--net-arch", "64", "0"], "got 64 0"),
    (["--net-arch", "100000000"], "from 1 to 4096"),
    (["--batch-size", "0"], "--batch-size must be a positive integer, got 0"),
]


@pytest.mark.parametrize("args, message", LOWER, ids=[" ".join(a) for a, _ in LOWER])
def test_pretrain_lower_refuses_empty_layers_and_batches(tmp_path, monkeypatch, capsys, no_work, args, message):
    monkeypatch.chdir(tmp_path)
    assert message in _one_line_error(capsys, "pretrain-lower", ["--out", "lower", *args])
    assert not (tmp_path / "lower").exists()


def test_maddpg_refuses_empty_layers_and_batches():
    from agents.lower import MADDPG
    from swarm_gym.envs.path import SwarmPathVecEnv

    env = SwarmPathVecEnv(1, "V10", seed=0)
    for arch in ([0], [-4], [16, 0], dict(pi=[16], qf=[0])):
        with pytest.raises(ValueError, match="net_arch: a hidden-layer size must be a positive integer"):
            MADDPG("MlpPolicy", env, policy_kwargs=dict(net_arch=arch), buffer_size=100)
    with pytest.raises(ValueError, match="batch_size must be a positive integer, got 0"):
        MADDPG("MlpPolicy", env, batch_size=0, buffer_size=100, policy_kwargs=dict(net_arch=[16]))


# --------------------------------------------------------------------------------------------
# 4. train's counts and --resume
def test_train_until_episodes_must_be_a_count(tmp_path, monkeypatch, capsys, no_work):
    monkeypatch.chdir(tmp_path)
    line = _one_line_error(capsys, "train", ["--until-episodes", "-1", "--out", "run"])
    assert "--until-episodes must be a non-negative integer, got -1" in line
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("make", [False, True], ids=["no folder", "folder without a run"])
def test_train_resume_needs_a_run(tmp_path, monkeypatch, capsys, no_work, make):
    monkeypatch.chdir(tmp_path)
    if make:
        (tmp_path / "run").mkdir()
    line = _one_line_error(capsys, "train", ["--resume", "--out", "run"])
    assert "--resume: there is no run to resume in run" in line
    assert sorted(p.name for p in tmp_path.rglob("*")) == (["run"] if make else [])


# --------------------------------------------------------------------------------------------
# 2. a run folder's config.json, for every command that reads one
@pytest.fixture
def run_files(itm_run, tmp_path):
    """A copy of the tiny run's models and config.json (all that export, render, eval and demo read)."""
    run = tmp_path / "demo" / "itm"
    run.mkdir(parents=True)
    for name in ("upper.zip", "lower.zip", "config.json"):
        shutil.copy(itm_run / name, run / name)
    return run


CONFIGS = [
    ("[]", "the run config must be a JSON object, got an array"),
    ("7", "the run config must be a JSON object, got a number"),
    ('{"scenario": "V1', "the run config is not valid JSON (Unterminated string"),
    ("", "the run config is empty"),
    (b"\xff\xfe{}", "the run config is not JSON (not UTF-8 text"),
    ('{"fixed_h": "x"}', "fixed_h must be a positive integer, got 'x'"),
    ('{"end_on_loss": 1}', "end_on_loss must be true or false, got 1"),
]
COMMANDS = {
    "export": lambda run: [str(run), "--out", str(run.parent / "bundle"), "--no-onnx"],
    "render": lambda run: [str(run), "--out", str(run.parent / "x.gif"), "--no-progress"],
    "eval": lambda run: ["--policies", "uq_hrl", "--upper", str(run / "upper.zip"), "--lower", str(run / "lower.zip"),
                         "--n-instances", "1"],
    "demo": lambda run: ["--out", str(run.parent), "--no-train", "--n-instances", "1", "--no-progress"],
}


@pytest.mark.parametrize("command", list(COMMANDS))
@pytest.mark.parametrize("text, message", CONFIGS, ids=[repr(t)[:12] for t, _ in CONFIGS])
def test_a_damaged_run_config_is_one_line_naming_it(run_files, capsys, command, text, message):
    path = run_files / "config.json"
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    line = _one_line_error(capsys, command, COMMANDS[command](run_files))
    assert f"{path}: " in line and message in line, line
    assert not (run_files.parent / "bundle").exists() and not (run_files.parent / "x.gif").exists()


# --------------------------------------------------------------------------------------------
# 5. a damaged state.json of an ITM run: `train --resume` refuses it
@pytest.fixture
def resumable(itm_run, tmp_path):
    """(folder, train arguments that resume it): the tiny run's state.json and config.json, and a
    --config file of that configuration."""
    run = tmp_path / "run"
    run.mkdir()
    for name in ("state.json", "config.json"):
        shutil.copy(itm_run / name, run / name)
    (tmp_path / "run.yml").write_text(json.dumps({"itm": json.loads((run / "config.json").read_text())}))
    return run, ["--resume", "--out", str(run), "--config", str(tmp_path / "run.yml"), "--no-progress"]


def _damaged(state: dict, **changes) -> dict:
    out = {**state, **changes}
    return {k: v for k, v in out.items() if v is not _DROP}


_DROP = object()
STATES = [
    (dict(phase="bogus"), "phase must be one of 'upper', 'lower', 'cross', 'done', got 'bogus'"),
    (dict(phase=_DROP), "the run state has no phase"),
    (dict(cross_episodes=10**9), "cross_episodes must be an integer from 0 to E_c = 2, got 1000000000"),
    (dict(cross_episodes=-1), "cross_episodes must be an integer from 0 to E_c = 2, got -1"),
    (dict(cross_episodes="2"), "cross_episodes must be an integer from 0 to E_c = 2, got '2'"),
    (dict(cross_episodes=True), "cross_episodes must be an integer from 0 to E_c = 2, got True"),
    (dict(cross_episodes=1), "cross_episodes must be E_c = 2 in phase 'done', got 1"),
    (dict(phase="lower"), "cross_episodes must be 0 in phase 'lower'"),
    (dict(wall_seconds=[]), "wall_seconds must be an object of seconds >= 0 by phase"),
    (dict(wall_seconds={"cross": -3}), "wall_seconds must be an object of seconds >= 0 by phase"),
    (dict(wall_seconds=_DROP), "the run state has no wall_seconds"),
    (dict(lower_steps=-5), "lower_steps must be an integer >= 0, got -5"),
    (dict(upper_timesteps=1.5), "upper_timesteps must be an integer >= 0, got 1.5"),
    (dict(seed="0"), "seed must be an integer, got '0'"),
    (dict(cross_generation=0), "cross_generation must be an integer >= 1, got 0"),
    (dict(buffer_sha256="abc"), "buffer_sha256 must be an object of file name -> sha256"),
    (dict(buffer_sha256={"upper_buffer.pkl": 3}), "buffer_sha256 must be an object of file name -> sha256"),
    (dict(resume_sha256=[]), "resume_sha256 must be null or an object of file name -> sha256"),
    (dict(cross_guard="pre"), "cross_guard must be an object, got 'pre'"),
]


def _state_id(changes: dict) -> str:
    return ",".join(f"{k}={'missing' if v is _DROP else json.dumps(v)[:12]}" for k, v in changes.items())


@pytest.mark.parametrize("changes, message", STATES, ids=[_state_id(c) for c, _ in STATES])
def test_a_damaged_run_state_is_one_line_naming_the_field(resumable, capsys, changes, message):
    run, argv = resumable
    path = run / "state.json"
    path.write_text(json.dumps(_damaged(json.loads(path.read_text()), **changes)))
    before = path.read_bytes()
    line = _one_line_error(capsys, "train", argv)
    assert f"{path}: " in line and message in line, line
    assert path.read_bytes() == before and sorted(p.name for p in run.iterdir()) == ["config.json", "state.json"]


@pytest.mark.parametrize("text, message", [
    ("[]", "the run state must be a JSON object, got an array"),
    ('{"phase": "cross", "cross_epi', "the run state is not valid JSON"),
    ("", "the run state is empty"),
    (b"\x00\xff\x13", "the run state is not JSON (not UTF-8 text"),
], ids=["array", "truncated", "empty", "binary"])
def test_an_unreadable_run_state_is_one_line_naming_it(resumable, capsys, text, message):
    run, argv = resumable
    path = run / "state.json"
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    line = _one_line_error(capsys, "train", argv)
    assert f"{path}: " in line and message in line, line


def test_a_damaged_config_of_a_run_to_resume_is_one_line_naming_it(resumable, capsys):
    run, argv = resumable
    (run / "config.json").write_text('{"scenario": ')
    line = _one_line_error(capsys, "train", argv)
    assert f"{run / 'config.json'}: the run config is not valid JSON" in line


def test_a_sound_state_resumes_and_unknown_keys_are_kept(resumable, capsys):
    """The undamaged copy resumes (done: nothing to run); fields a later version adds are kept."""
    run, argv = resumable
    path = run / "state.json"
    path.write_text(json.dumps({**json.loads(path.read_text()), "cross_generation": 3, "future_field": [1]}))
    from agents.itm.config import ITMConfig
    from agents.itm.run import ITMRun

    assert cli.main(["train", *argv]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"trained {run} (V10, seed 0): 2 of 2 cross-training episodes")
    assert "W.R.: not measured (upper model file" in out            # the copy holds no models
    resumed = ITMRun(ITMConfig(**json.loads((run / "config.json").read_text())), run)
    assert resumed.load_state()
    state = resumed.state
    assert state.phase == "done" and state.cross_generation == 3 and state.extra == {"future_field": [1]}


def test_check_state_accepts_every_phase_a_run_writes(itm_run):
    from agents.itm.run_state import check_state

    state = json.loads((itm_run / "state.json").read_text())
    fresh = {"phase": "upper", "cross_episodes": 0, "seed": 0, "wall_seconds": {}}
    for ok in (state, fresh, {**fresh, "phase": "lower"}, {**state, "phase": "cross", "cross_episodes": 1},
               {**state, "phase": "cross"}, {**state, "resume_sha256": {"resume.npz": "a" * 64}},
               {**state, "upper_timesteps": None}):
        assert check_state(ok, "state.json", e_c=2) is ok
    with pytest.raises(CorruptModelError, match="^x/state.json: phase must be"):
        check_state({**state, "phase": None}, "x/state.json", e_c=2)


# --------------------------------------------------------------------------------------------
# 6. the reader of JSON objects, and the other folders it guards
def test_read_json_object_names_the_file(tmp_path):
    path = tmp_path / "f.json"
    with pytest.raises(ModelFileError, match=f"^{path}: the thing does not exist$"):
        read_json_object(path, "thing")
    with pytest.raises(ModelFileError, match=f"^{tmp_path}: the thing cannot be read"):
        read_json_object(tmp_path, "thing")                        # a folder
    path.write_text("[" * 100_000)
    with pytest.raises(CorruptModelError, match=f"^{path}: the thing is"):
        read_json_object(path, "thing")
    path.write_text('{"a": 1}')
    assert read_json_object(path) == {"a": 1}


@pytest.mark.parametrize("text", ["[]", '{"run": "x"', "null"])
def test_a_damaged_job_result_names_its_file(tmp_path, text):
    from agents.reproduce.jobs import load_result, result_path

    path = result_path(tmp_path, "job")
    path.parent.mkdir()
    path.write_text(text)
    with pytest.raises(CorruptModelError, match=f"^{path}: the job result .*; remove it to run the job again$"):
        load_result(tmp_path, "job")


def test_branching_from_a_damaged_pretraining_names_the_file(itm_run, tmp_path):
    from agents.itm.branch import branch
    from agents.itm.config import ITMConfig

    pre = tmp_path / "pre"
    pre.mkdir()
    (pre / "state.json").write_text("[]")
    config = ITMConfig(**json.loads((itm_run / "config.json").read_text()))
    with pytest.raises(CorruptModelError, match=f"{pre / 'state.json'}: the run state must be a JSON object"):
        branch(pre, tmp_path / "out", config)
    (pre / "state.json").write_text('{"phase": "cross"}')
    (pre / "config.json").write_text("")
    with pytest.raises(CorruptModelError, match=f"{pre / 'config.json'}: the run config is empty"):
        branch(pre, tmp_path / "out", config)
    assert not (tmp_path / "out").exists()


def test_paths_in_messages_are_the_paths_given():
    """The messages quote the path as the user gave it (relative stays relative)."""
    with pytest.raises(ModelFileError, match="^no/such/state.json: the run state does not exist$"):
        read_json_object(Path("no/such/state.json"), "run state")

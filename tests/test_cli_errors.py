"""Every command's bad input ends in one line, ``swarm-hrl COMMAND: error: ...``, exit status 2,
no traceback; ``--debug`` shows the traceback; ``--version``."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from agents import cli

ROOT = Path(__file__).resolve().parents[1]

CASES = [
    ("eval", ["--scenario", "V11"], "unknown scenario 'V11'"),
    ("eval", ["--n-instances", "0"], "n_instances must be a positive integer, got 0"),
    ("eval", ["--n-instances", "abc"], "argument --n-instances: invalid int value: 'abc'"),
    ("eval", ["--policies", "nosuch", "--n-instances", "2"], "unknown policy 'nosuch'"),
    ("eval", ["--policies", "uq_hrl", "--upper", "missing.zip"], "upper model file 'missing.zip' does not exist"),
    ("train", ["--set", "e_c=-1"], "ITMConfig.e_c must be a positive integer, got -1"),
    ("train", ["--set", "nosuch=1"], "--set nosuch: not an ITMConfig field"),
    ("train", ["--set", "e_c"], "--set expects KEY=VALUE, got 'e_c'"),
    # --set goes through the config file's checks (one validation path), before anything runs
    ("train", ["--set", "upper_kwargs.gamma=5"], "upper_kwargs.gamma must be a finite number in [0.0, 1.0], got 5"),
    ("train", ["--set", "lower_noise=-1"], "lower_noise must be a finite number in [0.0, inf], got -1"),
    ("train", ["--set", "lower_learning_rate=NaN"], "lower_learning_rate must be a finite number"),
    ("train", ["--set", "ensemble.n_members=0"], "ensemble.n_members must be a finite number in [1, inf], got 0"),
    ("train", ["--set", "truncation.h_min=50"], "h_min=50 must not exceed h_max"),
    ("train", ["--set", "n_instances=0"], "n_instances must be a positive integer, got 0"),
    ("train", ["--set", "upper_kwargs.nosuch=1"], "upper_kwargs: unknown key(s) ['nosuch']"),
    ("train", ["--set", "ensemble.hidden_sizes=[64,0]"], "ensemble.hidden_sizes must be a list of 1 to 16 integers"),
    ("train", ["--config", "{bomb}"], "bomb.yml: more than 10000 values once its aliases are expanded"),
    ("tune", ["--set", "upper_kwargs.gamma=5"], "upper_kwargs.gamma must be a finite number in [0.0, 1.0], got 5"),
    ("train", ["--preset", "huge"], "argument --preset: invalid choice: 'huge'"),
    ("train", ["--config", "missing.yml"], "config file 'missing.yml' does not exist"),
    ("train", ["--config", "{bad}"], "bad.yml: unknown key(s) ['e_cc']"),
    ("train", ["--config", "{tagged}"], "not safe YAML"),
    ("pretrain-upper", ["--episodes", "0"], "episodes must be a positive integer, got 0"),
    ("pretrain-upper", ["--scenario", "V11"], "unknown scenario 'V11'"),
    ("pretrain-lower", ["--episodes", "0"], "episodes must be a positive integer, got 0"),
    ("calibrate", ["--scenarios", "V11"], "unknown scenario 'V11'"),
    ("demo", ["--no-train", "--n-instances", "-1"], "--n-instances must be a non-negative integer, got -1"),
    ("demo", ["--no-train", "--scenario", "V11"], "unknown scenario 'V11'"),
    ("tune", ["--n-trials", "0"], "--n-trials must be a positive integer, got 0"),
    ("tune", ["--storage", "nourl"], "--storage must be a database URL"),
    ("tune", ["--knobs", "omega9"], "--knobs 'omega9': choose from"),
    ("tune", ["--set", "e_pu=0"], "ITMConfig.e_pu must be a positive integer, got 0"),
    ("zoo", [], "the following arguments are required: script"),
    ("zoo", ["train", "--algo", "imvedqn", "--env", "NoSuchEnv-v0"], "NoSuchEnv-v0 not found in gym registry"),
    ("render", ["{missing}", "--out", "x.mp4"], "is not a run folder"),
    ("render", ["--out", "x.avi"], "--out must end in .mp4 or .gif"),
    ("render", ["--out", "x.mp4", "--scenario", "V11"], "unknown scenario 'V11'"),
    ("render", ["--out", "x.mp4", "--seed", "-3"], "--seed must be a non-negative integer, got -3"),
]


def _expand(args: list[str], tmp_path: Path) -> list[str]:
    (tmp_path / "bad.yml").write_text("itm:\n  e_cc: 3\n")
    (tmp_path / "tagged.yml").write_text("itm: !!python/object/apply:os.system ['echo planted']\n")
    # a 1.5 kB alias bomb: 4 levels of 60 aliases, 60^4 values once expanded
    bomb = [f"a0: &a0 [{', '.join(['1'] * 60)}]"] + [
        f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 60)}]" for i in range(1, 4)]
    (tmp_path / "bomb.yml").write_text("\n".join(bomb) + "\nitm:\n  ensemble:\n    hidden_sizes: *a3\n")
    files = {"{bomb}": str(tmp_path / "bomb.yml"), "{bad}": str(tmp_path / "bad.yml"),
             "{tagged}": str(tmp_path / "tagged.yml"), "{missing}": str(tmp_path / "no_run")}
    return [files.get(a, a) for a in args]


@pytest.mark.parametrize("command, args, message", CASES, ids=[f"{c} {' '.join(a)}" for c, a, _ in CASES])
def test_bad_input_is_one_line_and_exit_2(tmp_path, monkeypatch, capsys, command, args, message):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:
        cli.main([command, *_expand(args, tmp_path)])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"swarm-hrl {command}: error: "), lines[0]
    assert message in lines[0]
    assert "Traceback" not in err


def test_the_installed_command_prints_one_line_and_exits_2(tmp_path):
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)}
    res = subprocess.run([sys.executable, "-m", "agents.cli", "train", "--set", "e_c=-1"], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 2
    assert res.stderr.splitlines() == [
        "swarm-hrl train: error: --set: ITMConfig.e_c must be a positive integer, got -1"]


def test_debug_shows_the_traceback(capsys):
    with pytest.raises(ValueError, match="n_instances must be a positive integer, got 0"):
        cli.main(["--debug", "eval", "--n-instances", "0"])


def test_version(capsys):
    from agents.cli.main import package_version

    with pytest.raises(SystemExit) as exc:
        cli.main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"swarm-hrl {package_version()}"
    import swarm_gym

    assert package_version() == swarm_gym.__version__

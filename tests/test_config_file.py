"""ITM configuration files: yaml.safe_load only, and every bad field named."""

from __future__ import annotations

from pathlib import Path

import pytest

from agents.common.errors import ConfigError
from agents.itm.config_file import find_config, load_config, packaged_configs, read_config_file


def _write(tmp_path, text):
    p = tmp_path / "run.yml"
    p.write_text(text)
    return p


def test_a_valid_file_gives_the_config(tmp_path):
    cfg = load_config(_write(tmp_path, "preset: quick\ne_c: 4\nlower_noise: 0.1\nfixed_h: 16\n"
                                       "truncation: {h_base: 18.0, omega3: 2.0, h_min: 13, h_max: 19}\n"
                                       "upper_kwargs: {gamma: 0.9, batch_size: 32}\n"))
    assert cfg.e_c == 4 and cfg.lower_noise == 0.1 and cfg.fixed_h == 16 and cfg.truncation["h_base"] == 18.0
    assert cfg.e_pu == 150                                 # the rest from the preset
    zoo = load_config(_write(tmp_path, "SwarmHRL-v0:\n  e_c: 3\n  ablation: H13\n"))
    assert zoo.e_c == 3 and zoo.fixed_h == 13


def test_python_tags_never_construct_objects(tmp_path):
    sentinel = tmp_path / "ran"
    text = f"e_c: !!python/object/apply:os.system ['touch {sentinel}']\n"
    with pytest.raises(ConfigError, match=r"line 1.*python/object"):
        load_config(_write(tmp_path, text))
    with pytest.raises(ConfigError, match="not safe YAML"):
        load_config(_write(tmp_path, "e_c: !!python/object:agents.itm.config.ITMConfig {}\n"))
    assert not sentinel.exists()


@pytest.mark.parametrize("text, field", [
    ("e_cc: 3\n", "unknown key.*e_cc"),
    ("e_c: three\n", "e_c must be int"),
    ("e_c: 2.5\n", "e_c must be int"),
    ("cross_train_upper: 1\n", "cross_train_upper must be bool"),
    ("e_c: -1\n", "ITMConfig.e_c must be a positive integer"),
    ("lower_noise: -0.1\n", "lower_noise must be a finite number in"),
    ("outcome_reward: .nan\n", "outcome_reward must be a finite number"),
    ("option_discount: sometimes\n", "option_discount must be one of"),
    ("upper_kwargs: {gamma: 2}\n", r"upper_kwargs.gamma must be a finite number in \[0.0, 1.0\]"),
    ("upper_kwargs: {gama: 0.9}\n", "upper_kwargs: unknown key.*gama"),
    ("truncation: {h_min: 20, h_max: 19}\n", "truncation: h_min=20 must not exceed h_max=19"),
    ("truncation: {omega9: 1}\n", "truncation: unknown key.*omega9"),
    ("ensemble: {n_members: -3}\n", "ensemble.n_members must be a finite number"),
    ("preset: huge\n", "preset must be one of"),
    ("- e_c\n- 3\n", "must be a mapping"),
    ("overrides: {max_steps: -5}\n", "max_steps"),
])
def test_bad_fields_are_named(tmp_path, text, field):
    with pytest.raises(ConfigError, match=field) as exc:
        load_config(_write(tmp_path, text))
    assert "\n" not in str(exc.value) and str(exc.value).startswith("run.yml")


def test_train_cli_reads_the_config_and_reports_errors_in_one_line(tmp_path, capsys):
    from agents.cli.main import main

    bad = _write(tmp_path, "e_c: -1\n")
    with pytest.raises(SystemExit) as exc:
        main(["train", "--config", str(bad), "--out", str(tmp_path / "run")])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "error: run.yml: ITMConfig.e_c must be a positive integer, got -1" in err[-1]
    assert not (tmp_path / "run").exists()


# ---- the packaged configs, found by file name --------------------------------------------------
ROOT = Path(__file__).resolve().parents[1]


def test_the_packaged_configs_are_the_files_of_zoo_configs():
    import zoo_configs

    assert zoo_configs.names() == sorted(p.name for p in (ROOT / "zoo_configs").glob("*.yml"))
    assert {"imvedqn.yml", "itm.yml", "maddpg.yml"} <= set(packaged_configs())
    with pytest.raises(KeyError):
        zoo_configs.path("__init__.py")


@pytest.mark.parametrize("name", ["itm.yml", "zoo_configs/itm.yml"])
def test_a_packaged_config_is_found_by_its_file_name_outside_a_checkout(tmp_path, monkeypatch, name):
    import zoo_configs

    monkeypatch.chdir(tmp_path)                                      # no such file here
    assert find_config(name) == zoo_configs.FOLDER / "itm.yml"
    assert read_config_file(name) == read_config_file(ROOT / "zoo_configs" / "itm.yml")


def test_a_real_path_wins_over_a_packaged_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "itm.yml").write_text("itm:\n  e_c: 3\n")
    assert find_config("itm.yml") == Path("itm.yml")
    assert read_config_file("itm.yml")["e_c"] == 3                   # the packaged file says 6
    (tmp_path / "zoo_configs").mkdir()
    (tmp_path / "zoo_configs" / "itm.yml").write_text("itm:\n  e_c: 5\n")
    assert read_config_file("zoo_configs/itm.yml")["e_c"] == 5


@pytest.mark.parametrize("value", ["nosuch.yml", "runs/itm.yml"])
def test_an_unknown_name_is_one_line_listing_the_packaged_names(tmp_path, monkeypatch, capsys, value):
    """A path in another folder is not looked up by its name: ``runs/itm.yml`` is the user's file."""
    from agents.cli.main import main

    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:
        main(["train", "--config", value, "--out", str(tmp_path / "run")])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"swarm-hrl train: error: config file {value!r} does not exist, and no packaged config has "
                   "that name (packaged: imvedqn.yml, itm.yml, maddpg.yml)"]
    assert not (tmp_path / "run").exists()

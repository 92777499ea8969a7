"""One default per setting: the upper layer's hyperparameters and its ensemble's are defined once
(``agents/upper/hyperparameters.py``, beside ``TruncationConfig``), every signature and ITM's
config read them from there, nothing falls back to a value of its own, and the YAML files of
``zoo_configs/`` (which cannot import them) repeat them exactly.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
from pathlib import Path
from typing import Any

import pytest
import yaml

import zoo_configs
from agents.itm.config import ITMConfig, make_config
from agents.itm.config_file import load_config
from agents.upper import IMVEDQN, UpperTransitionModel
from agents.upper.ensemble import ProbabilisticEnsemble
from agents.upper.hyperparameters import ENSEMBLE_DEFAULTS, UPPER_DEFAULTS, EnsembleConfig, UpperHyperparameters
from agents.upper.pretrain import PRETRAIN_DEFAULTS
from agents.upper.truncation import TruncationConfig

ROOT = Path(__file__).resolve().parents[1]
#: the settings that had two disagreeing defaults, each now with one literal definition
SETTINGS = ("imve_starts", "exploration_final_eps", "hidden_sizes", "n_members")
#: keys of ITM's dicts that were read with a fallback of their own (``.get(key, default)``)
FALLBACK_KEYS = (*SETTINGS, "buffer_size", "gamma", "learning_starts")
#: what rl-zoo3 reads from a hyperparameter section itself (rl_zoo3.exp_manager), not the algorithm
ZOO_KEYS = {"n_timesteps", "policy", "n_envs", "normalize", "env_kwargs", "monitor_kwargs", "frame_stack",
            "env_wrapper", "vec_env_wrapper", "callback"}
#: IMVEDQN keywords a zoo section may set that are not hyperparameters of how it learns
ZOO_IMVEDQN_KEYS = {"use_ensemble", "ensemble_kwargs", "truncation_kwargs"}
#: the values of a zoo section that are its own choice, not a repeated default
OWN_CHOICES = {"SwarmAlloc-v0": set(), "SwarmHRL-v0": {"exploration_fraction"}}


# ---- one literal definition ---------------------------------------------------------------------
def _is_literal(node: ast.AST) -> bool:
    if isinstance(node, ast.Constant):
        return node.value is not None
    if isinstance(node, ast.UnaryOp):
        return _is_literal(node.operand)
    return isinstance(node, ast.Tuple | ast.List) and all(_is_literal(e) for e in node.elts)


def literal_bindings(tree: ast.AST, names: tuple[str, ...]) -> list[tuple[str, int]]:
    """(name, line) of every literal value bound to one of ``names``: a parameter's default, a
    keyword argument, a dict entry, an assignment, or the default of ``.get("name", default)``."""
    found: list[tuple[str, int]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            args = node.args
            positional = [*args.posonlyargs, *args.args]
            pairs = [*zip(positional[len(positional) - len(args.defaults):], args.defaults, strict=True),
                     *((a, d) for a, d in zip(args.kwonlyargs, args.kw_defaults, strict=True) if d is not None)]
            found += [(a.arg, d.lineno) for a, d in pairs if a.arg in names and _is_literal(d)]
        elif isinstance(node, ast.Call):
            found += [(k.arg, k.value.lineno) for k in node.keywords if k.arg in names and _is_literal(k.value)]
            func = node.func
            if (isinstance(func, ast.Attribute) and func.attr == "get" and len(node.args) == 2
                    and isinstance(node.args[0], ast.Constant) and node.args[0].value in names):
                found.append((node.args[0].value, node.lineno))
        elif isinstance(node, ast.Dict):
            found += [(k.value, v.lineno) for k, v in zip(node.keys, node.values, strict=True)
                      if isinstance(k, ast.Constant) and k.value in names and _is_literal(v)]
        elif isinstance(node, ast.Assign | ast.AnnAssign) and node.value is not None and _is_literal(node.value):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            found += [(t.id, node.lineno) for t in targets if isinstance(t, ast.Name) and t.id in names]
    return found


def _bindings(folder: Path, names: tuple[str, ...]) -> dict[str, list[str]]:
    where: dict[str, list[str]] = {name: [] for name in names}
    for path in sorted(folder.rglob("*.py")):
        for name, line in literal_bindings(ast.parse(path.read_text(encoding="utf-8")), names):
            where[name].append(f"{path.relative_to(ROOT)}:{line}")
    return where


def test_the_scan_finds_each_kind_of_binding():
    """The scanner below would see a second definition, however it is written."""
    code = """
def f(imve_starts=500, *, n_members=3): ...
IMVEDQN(hidden_sizes=(128, 128))
kw = {"exploration_final_eps": 0.05}
gamma = 0.9
cfg.get("learning_starts", 120)
class C:
    buffer_size: int = 50_000
"""
    found = sorted(name for name, _ in literal_bindings(ast.parse(code), FALLBACK_KEYS))
    assert found == sorted(FALLBACK_KEYS)
    assert literal_bindings(ast.parse("f(imve_starts=D.imve_starts, hidden_sizes=None)"), SETTINGS) == []


def test_each_setting_has_one_literal_definition():
    where = _bindings(ROOT / "agents", SETTINGS)
    for name in SETTINGS:
        assert len(where[name]) == 1 and where[name][0].startswith("agents/upper/hyperparameters.py:"), \
            f"{name} is defined at {where[name]}"


def test_nothing_falls_back_to_a_default_of_its_own():
    """No ``.get(key, default)`` on the upper layer's settings in the upper layer, the hierarchy,
    ITM or deployment: a missing key takes the dataclass's default."""
    for folder in ("agents/upper", "agents/hrl", "agents/itm", "agents/deploy"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "get"
                        and len(node.args) == 2 and isinstance(node.args[0], ast.Constant)):
                    assert node.args[0].value not in FALLBACK_KEYS, f"{path.relative_to(ROOT)}:{node.lineno}"


# ---- the signatures read the dataclasses ------------------------------------------------------
def _signature_defaults(fn: Any) -> dict[str, Any]:
    return {k: p.default for k, p in inspect.signature(fn).parameters.items() if p.default is not p.empty}


def test_imvedqn_and_the_ensemble_take_their_defaults_from_the_dataclasses():
    imvedqn = _signature_defaults(IMVEDQN.__init__)
    for f in dataclasses.fields(UpperHyperparameters):
        assert imvedqn[f.name] == getattr(UPPER_DEFAULTS, f.name), f.name
    ensemble = _signature_defaults(ProbabilisticEnsemble.__init__)
    for f in dataclasses.fields(EnsembleConfig):
        assert ensemble[f.name] == getattr(ENSEMBLE_DEFAULTS, f.name), f.name
    model = UpperTransitionModel(6)                             # no ensemble keywords: the defaults
    widths = [layer.weight.shape[2] for layer in model.ensemble.body if hasattr(layer, "weight")]
    assert widths == list(ENSEMBLE_DEFAULTS.hidden_sizes) and model.ensemble.n_members == ENSEMBLE_DEFAULTS.n_members


def test_the_trained_methods_values_are_the_defaults():
    cfg = ITMConfig()
    assert cfg.ensemble_config() == ENSEMBLE_DEFAULTS
    hp = cfg.upper_hyperparameters()
    assert hp.imve_starts == UPPER_DEFAULTS.imve_starts
    assert hp.exploration_final_eps == UPPER_DEFAULTS.exploration_final_eps
    assert PRETRAIN_DEFAULTS["exploration_final_eps"] == UPPER_DEFAULTS.exploration_final_eps
    # a dict that leaves a key out takes the dataclass's default, as IMVEDQN would
    partial = ITMConfig(upper_kwargs={"gamma": 0.9}, ensemble={"n_members": 3})
    assert partial.upper_hyperparameters() == dataclasses.replace(UPPER_DEFAULTS, gamma=0.9)
    assert partial.ensemble_config() == dataclasses.replace(ENSEMBLE_DEFAULTS, n_members=3)


def test_config_json_of_an_unchanged_config_is_what_every_run_folder_holds():
    """``ITMRun.load_state`` compares a run's config.json with ``to_json()`` exactly."""
    saved = ITMConfig().to_json()
    assert saved["ensemble"] == {"n_members": 5, "hidden_sizes": [64, 64]}
    assert saved["upper_kwargs"] == {
        "learning_rate": 0.0001, "gamma": 0.95, "tau": 0.01, "batch_size": 120, "exploration_final_eps": 0.02,
        "exploration_fraction": 0.3, "policy_kwargs": {"net_arch": [64, 64]}, "buffer_size": 50000,
        "learning_starts": 120, "gradient_steps": 1, "exploration_initial_eps": 0.2, "imve_starts": 20,
        "ensemble_gradient_steps": 0, "anchor_coef": 5.0}
    assert ITMConfig(**saved).to_json() == saved


@pytest.mark.parametrize("field, value, message", [
    ("upper_kwargs", {"gama": 0.9}, r"ITMConfig.upper_kwargs: unknown key\(s\) \['gama'\]"),
    ("upper_kwargs", {"seed": 3}, r"ITMConfig.upper_kwargs: unknown key\(s\) \['seed'\]"),   # ITM sets it
    ("ensemble", {"hiden_sizes": [8]}, r"ITMConfig.ensemble: unknown key\(s\) \['hiden_sizes'\]"),
    ("truncation", {"omega9": 1.0}, r"ITMConfig.truncation: unknown key\(s\) \['omega9'\]"),
    ("ensemble", [5], "ITMConfig.ensemble must be a mapping"),
])
def test_a_dict_field_with_a_bad_key_is_a_one_line_error(field, value, message):
    with pytest.raises(ValueError, match=message) as exc:
        ITMConfig(**{field: value})
    assert "\n" not in str(exc.value)


def test_a_bad_value_is_named_where_the_run_reads_it():
    cfg = ITMConfig(upper_kwargs={"loss": "l1"})              # config files and --set refuse it before
    with pytest.raises(ValueError, match="ITMConfig.upper_kwargs: loss must be 'mse' or 'huber', got 'l1'"):
        cfg.upper_hyperparameters()


def test_imvedqn_keeps_every_field_of_its_ensemble():
    import gymnasium as gym

    model = IMVEDQN("SwarmQPolicy", gym.make("SwarmAlloc-v0"), ensemble_kwargs={"n_members": 2})
    assert model.ensemble_kwargs == {**ENSEMBLE_DEFAULTS.kwargs(), "n_members": 2}
    with pytest.raises(ValueError, match=r"IMVEDQN.ensemble_kwargs: unknown key\(s\) \['width'\]"):
        IMVEDQN("SwarmQPolicy", gym.make("SwarmAlloc-v0"), ensemble_kwargs={"width": 8})


# ---- zoo_configs/*.yml ------------------------------------------------------------------------
def _yaml(name: str) -> Any:
    return yaml.safe_load(zoo_configs.path(name).read_text(encoding="utf-8"))


def _same(a: Any, b: Any) -> bool:
    """Equal as YAML sees them (a tuple and a list of the same items are the same)."""
    if isinstance(a, tuple | list) and isinstance(b, tuple | list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return a == b


def _check_imvedqn(data: dict[str, Any]) -> None:
    upper = {f.name for f in dataclasses.fields(UpperHyperparameters)}
    assert set(data) == set(OWN_CHOICES), f"imvedqn.yml sections {sorted(data)}: say which values are defaults"
    for env_id, section in data.items():
        unknown = set(section) - upper - ZOO_IMVEDQN_KEYS - ZOO_KEYS
        assert not unknown, f"imvedqn.yml {env_id}: unknown key(s) {sorted(unknown)}"
        hyper = {k: v for k, v in section.items() if k in upper}
        UpperHyperparameters.from_kwargs(hyper, f"imvedqn.yml {env_id}")
        base = {**UPPER_DEFAULTS.kwargs(), **(PRETRAIN_DEFAULTS if env_id == "SwarmAlloc-v0" else {})}
        assert not OWN_CHOICES[env_id] & set(SETTINGS)
        for key, value in hyper.items():
            if key == "policy_kwargs":        # the pre-training's widths, beside the Q-network's other defaults
                assert value.items() >= PRETRAIN_DEFAULTS["policy_kwargs"].items(), env_id
            elif key not in OWN_CHOICES[env_id]:
                assert _same(value, base[key]), f"imvedqn.yml {env_id}.{key} is {value!r}, the default {base[key]!r}"
        ensemble = EnsembleConfig.from_kwargs(section.get("ensemble_kwargs"), f"imvedqn.yml {env_id}.ensemble_kwargs")
        assert all(_same(getattr(ensemble, f.name), getattr(ENSEMBLE_DEFAULTS, f.name))
                   for f in dataclasses.fields(EnsembleConfig)), f"imvedqn.yml {env_id}: {ensemble}"
        truncation = section.get("truncation_kwargs") or {}
        assert set(truncation) <= {f.name for f in dataclasses.fields(TruncationConfig)}, env_id
        assert TruncationConfig(**truncation) == TruncationConfig(), f"imvedqn.yml {env_id}: {truncation}"


def _check_itm(data: dict[str, Any]) -> None:
    """itm.yml is the quick preset written out: every value it names is the preset's or the default."""
    assert load_config(zoo_configs.path("itm.yml")).to_json() == make_config("quick").to_json()
    assert EnsembleConfig.from_kwargs(data["itm"]["ensemble"]) == dataclasses.replace(
        ENSEMBLE_DEFAULTS, hidden_sizes=list(ENSEMBLE_DEFAULTS.hidden_sizes))


def _check_maddpg(data: dict[str, Any]) -> None:
    from agents.lower import MADDPG

    params = set(inspect.signature(MADDPG.__init__).parameters) - {"self", "policy", "env"}
    for env_id, section in data.items():
        unknown = set(section) - params - ZOO_KEYS
        assert not unknown, f"maddpg.yml {env_id}: unknown key(s) {sorted(unknown)}"


CHECKS = {"imvedqn.yml": _check_imvedqn, "itm.yml": _check_itm, "maddpg.yml": _check_maddpg}


@pytest.mark.parametrize("name", zoo_configs.names())
def test_zoo_configs_match_the_defaults(name):
    assert name in CHECKS, f"zoo_configs/{name} has no check here: add one"
    CHECKS[name](_yaml(name))


def test_a_zoo_value_that_disagrees_with_a_default_fails():
    data = _yaml("imvedqn.yml")
    data["SwarmHRL-v0"]["imve_starts"] = 500
    with pytest.raises(AssertionError, match="imve_starts"):
        _check_imvedqn(data)
    data = _yaml("imvedqn.yml")
    data["SwarmHRL-v0"]["ensemble_kwargs"]["hidden_sizes"] = [128, 128]
    with pytest.raises(AssertionError, match="hidden_sizes=\\[128, 128\\]"):
        _check_imvedqn(data)
    data = _yaml("imvedqn.yml")
    data["SwarmAlloc-v0"]["exploraton_final_eps"] = 0.05
    with pytest.raises(AssertionError, match="unknown key"):
        _check_imvedqn(data)

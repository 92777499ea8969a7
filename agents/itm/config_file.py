"""ITM configurations from YAML files (``swarm-hrl train --config FILE``), validated field by field.

The file is read with ``yaml.safe_load`` only (a ``!!python/...`` tag is an error, never an
object), and must be a mapping of :class:`~agents.itm.config.ITMConfig` fields, either at the top
or under the single key ``itm`` (what ``swarm-hrl tune`` writes, ``zoo_configs/itm.yml``) or
``SwarmHRL-v0`` (the rl-baselines3-zoo layout), with two optional keys of its own: ``preset`` and
``ablation``::

    itm:
      preset: quick          # budgets to start from (PRESETS)
      ablation: none         # ABLATIONS
      scenario: V10
      e_c: 6                 # any ITMConfig field
      truncation: {omega3: 4.0, h_base: 19.0, h_min: 13, h_max: 19}

A file name with no file at that path names a config installed with the package
(:func:`find_config`): ``swarm-hrl train --config itm.yml`` reads ``zoo_configs/itm.yml`` wherever
it runs. Unknown keys, wrong types and values out of range are
:class:`~agents.common.errors.ConfigError` naming the field, e.g. ``config.yml:
upper_kwargs.gamma must be a finite number in [0, 1], got 2``.
"""

from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path
from typing import Any

from agents.common.errors import ConfigError
from agents.itm.config import ABLATIONS, PRESETS, ITMConfig, make_config
from agents.upper.hyperparameters import EnsembleConfig, UpperHyperparameters

ZOO_KEY = "SwarmHRL-v0"
CONFIG_KEY = "itm"
#: the keys of the file that are not ITMConfig fields
RUN_KEYS = ("preset", "ablation")
#: ``(type, minimum, maximum)`` of the scalar fields that need more than their annotation says
RANGES: dict[str, tuple[float | None, float | None]] = {
    "n_instances": (1, None), "upper_random_start": (0, None), "lower_gradient_steps": (1, None),
    "lower_noise": (0.0, None), "upper_reward_scale": (0.0, None), "round_path_weight": (0.0, None),
    "round_allo_weight": (0.0, None), "arrival_penalty": (0.0, None),
    "fixed_h": (1, None),
}
UNIT_INTERVAL = {"gamma", "tau", "exploration_final_eps", "exploration_initial_eps", "exploration_fraction"}
CHOICES = {"lower_warm_start": (None, "lead", "pursuit", "intercept"), "option_discount": ("option", "decision")}
#: a config is a few dozen values: more is a mistake or a YAML alias bomb, refused before anything expands it
MAX_VALUES, MAX_DEPTH, MAX_TEXT = 10_000, 8, 10_000
#: nested keys that are layer widths
WIDTHS = ("hidden_sizes", "net_arch")
MAX_LAYERS, MAX_WIDTH = 16, 4096


def _check_size(where: str, data: Any) -> None:
    """Plain YAML values only (mappings with text keys, lists, text, numbers, booleans, null), at
    most :data:`MAX_VALUES` of them counted with every alias expanded, nested at most :data:`MAX_DEPTH`."""
    stack, seen = [(data, 0)], 0
    while stack:
        node, depth = stack.pop()
        seen += 1
        if seen > MAX_VALUES:
            raise ConfigError(f"{where}: more than {MAX_VALUES} values once its aliases are expanded; a config holds "
                              f"a few dozen")
        if depth > MAX_DEPTH:
            raise ConfigError(f"{where}: nested deeper than {MAX_DEPTH} levels")
        if isinstance(node, dict):
            bad = [k for k in node if not isinstance(k, str)]
            if bad:
                raise ConfigError(f"{where}: keys must be text, got {bad[0]!r}")
            stack.extend((v, depth + 1) for v in node.values())
        elif isinstance(node, list | tuple):
            stack.extend((v, depth + 1) for v in node)
        elif isinstance(node, str):
            if len(node) > MAX_TEXT:
                raise ConfigError(f"{where}: a text value of {len(node)} characters")
        elif not isinstance(node, bool | int | float) and node is not None:
            raise ConfigError(f"{where}: {type(node).__name__} is not a plain YAML value")


def _check_values(where: str, value: Any) -> None:
    """Every number inside a dict field finite; layer widths a short list of positive integers."""
    if isinstance(value, dict):
        for k, v in value.items():
            if k in WIDTHS and not (isinstance(v, list | tuple) and 0 < len(v) <= MAX_LAYERS and all(
                    isinstance(h, int) and not isinstance(h, bool) and 1 <= h <= MAX_WIDTH for h in v)):
                raise ConfigError(f"{where}.{k} must be a list of 1 to {MAX_LAYERS} integers in [1, {MAX_WIDTH}], "
                                  f"got {v!r}")
            _check_values(f"{where}.{k}", v)
    elif isinstance(value, list | tuple):
        for i, v in enumerate(value):
            _check_values(f"{where}[{i}]", v)
    elif isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(f"{where} must be a finite number, got {value!r}")


def _type_ok(value: Any, annotation: str) -> bool:
    kinds = [k.strip() for k in annotation.split("|")]
    for kind in kinds:
        if kind == "None" and value is None:
            return True
        if kind == "bool" and isinstance(value, bool):
            return True
        if kind == "int" and isinstance(value, int) and not isinstance(value, bool):
            return True
        if kind == "float" and isinstance(value, int | float) and not isinstance(value, bool):
            return True
        if kind == "str" and isinstance(value, str):
            return True
        if kind.startswith("dict") and isinstance(value, dict):
            return True
    return False


def _check_range(where: str, value: Any, lo: float | None, hi: float | None) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float):
        return
    if not math.isfinite(value) or (lo is not None and value < lo) or (hi is not None and value > hi):
        span = f"in [{lo if lo is not None else '-inf'}, {hi if hi is not None else 'inf'}]"
        raise ConfigError(f"{where} must be a finite number {span}, got {value!r}")


def _check_keys(where: str, mapping: dict[str, Any], allowed: set[str]) -> None:
    unknown = sorted(set(mapping) - allowed)
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; allowed: {sorted(allowed)}")


def _check_nested(name: str, field_name: str, value: dict[str, Any]) -> None:
    where = f"{name}: {field_name}"
    if field_name == "upper_kwargs":
        _check_keys(where, value, {f.name for f in dataclasses.fields(UpperHyperparameters)})
        for k, v in value.items():
            if k in UNIT_INTERVAL:
                _check_range(f"{where}.{k}", v, 0.0, 1.0)
            elif isinstance(v, int | float) and not isinstance(v, bool):
                _check_range(f"{where}.{k}", v, 0.0, None)
    elif field_name == "truncation":
        from agents.upper.truncation import TruncationConfig

        _check_keys(where, value, {f.name for f in dataclasses.fields(TruncationConfig)})
        try:
            TruncationConfig(**value)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"{where}: {exc}") from None
    elif field_name == "ensemble":
        _check_keys(where, value, {f.name for f in dataclasses.fields(EnsembleConfig)})
        for k, v in value.items():
            _check_range(f"{where}.{k}", v, 1 if k == "n_members" else 0.0, None)


def config_fields(data: Any, name: str = "config") -> tuple[str, str, dict[str, Any]]:
    """(preset, ablation, ITMConfig fields) of a parsed mapping, each field checked (ConfigError naming it)."""
    _check_size(name, data)
    if isinstance(data, dict) and len(data) == 1 and next(iter(data)) in (ZOO_KEY, CONFIG_KEY):
        data = next(iter(data.values()))
    if not isinstance(data, dict):
        raise ConfigError(f"{name}: must be a mapping of ITMConfig fields, got {type(data).__name__}")
    data = dict(data)
    preset, ablation = data.pop("preset", "quick"), data.pop("ablation", "none")
    if not isinstance(preset, str) or preset not in PRESETS:
        raise ConfigError(f"{name}: preset must be one of {sorted(PRESETS)}, got {preset!r}")
    if not isinstance(ablation, str) or ablation not in ABLATIONS:
        raise ConfigError(f"{name}: ablation must be one of {sorted(ABLATIONS)}, got {ablation!r}")
    fields = {f.name: f for f in dataclasses.fields(ITMConfig)}
    _check_keys(name, data, set(fields) | {"preset", "ablation"})
    for key, value in data.items():
        annotation = str(fields[key].type)
        if not _type_ok(value, annotation):
            raise ConfigError(f"{name}: {key} must be {annotation}, got {type(value).__name__} {value!r}")
        if key in CHOICES and value not in CHOICES[key]:
            raise ConfigError(f"{name}: {key} must be one of {CHOICES[key]}, got {value!r}")
        if key in RANGES:
            _check_range(f"{name}: {key}", value, *RANGES[key])
        elif isinstance(value, int | float):
            _check_range(f"{name}: {key}", value, None, None)
        if isinstance(value, dict):
            _check_values(f"{name}: {key}", value)
            _check_nested(name, key, value)
    try:
        make_config(preset, ablation, **data)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{name}: {str(exc).splitlines()[0]}") from None
    return preset, ablation, data


def config_from_mapping(data: Any, name: str = "config") -> ITMConfig:
    """An ITMConfig from a parsed mapping (see the module docstring); ConfigError naming the field."""
    preset, ablation, fields = config_fields(data, name)
    return make_config(preset, ablation, **fields)


def packaged_configs() -> list[str]:
    """The file names of the configs installed with the package (``zoo_configs``); none where the
    ``zoo_configs`` package cannot be imported (an editable install made before it existed)."""
    try:
        import zoo_configs
    except ImportError:
        return []
    return zoo_configs.names()


def find_config(value: str | os.PathLike[str], option: str = "config file") -> Path:
    """The config file that ``value`` names: the file at that path where there is one, else the
    packaged config of that file name (``itm.yml``, or ``zoo_configs/itm.yml`` as in a checkout),
    so that the commands find the packaged files outside a checkout.

    :param option: how the message names the value (``--config``, ``--conf-file``).
    :raises ConfigError: no file at ``value`` and no packaged config of that name; the message
        lists the packaged names.
    """
    path = Path(value)
    if path.is_file():
        return path
    packaged = packaged_configs()
    if path.name in packaged and path.parent in (Path("."), Path("zoo_configs")):
        import zoo_configs

        return zoo_configs.path(path.name)
    raise ConfigError(f"{option} {str(value)!r} does not exist, and no packaged config has that name (packaged: "
                      f"{', '.join(packaged) or 'none'})")


def _parse_yaml(path: str | os.PathLike[str]) -> Any:
    import yaml

    path = find_config(path)
    try:
        return yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" (line {mark.line + 1})" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(f"{path.name}{where}: not safe YAML: {problem}") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{path.name}: not a UTF-8 text file") from None


def read_config_file(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The checked settings of a YAML file (ITMConfig fields plus ``preset``/``ablation``), read
    with ``yaml.safe_load``; ConfigError naming the file and the field."""
    preset, ablation, fields = config_fields(_parse_yaml(path), Path(path).name)
    return {"preset": preset, "ablation": ablation, **fields}


def load_config(path: str | os.PathLike[str]) -> ITMConfig:
    """The ITMConfig of a YAML file, read with ``yaml.safe_load`` (never constructing objects)."""
    return config_from_mapping(_parse_yaml(path), Path(path).name)


def check_settings(settings: Any, where: str = CONFIG_KEY) -> dict[str, Any]:
    """Check one settings mapping (see the module docstring); return it unchanged."""
    config_fields(settings, where)
    return settings


def config_from_settings(settings: dict[str, Any], where: str = CONFIG_KEY) -> ITMConfig:
    """The ITMConfig of a settings mapping (preset, then ablation, then the fields)."""
    return config_from_mapping(settings, where)


def checked_config(settings: dict[str, Any], where: str = "--set") -> ITMConfig:
    """The ITMConfig of merged settings (a config file's, the command's options, ``--set`` with its
    ``FIELD.KEY`` entries), every field of the result checked as a config file's are: one
    validation path, whatever set the value. ConfigError naming the field."""
    data = dict(settings)
    _check_size(where, data)
    preset, ablation = data.pop("preset", "quick"), data.pop("ablation", "none")
    try:
        config = make_config(preset, ablation, **data)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: {str(exc).splitlines()[0]}") from None
    config_fields({"preset": preset, "ablation": ablation, **config.to_json()}, where)
    return config


def config_yaml(settings: dict[str, Any], header: str = "") -> str:
    """``settings`` as the text of a config file under ``itm:`` (``header`` lines become comments)."""
    import yaml

    check_settings(settings)
    comments = "".join(f"# {line}\n" for line in header.splitlines())
    return comments + yaml.safe_dump({CONFIG_KEY: settings}, sort_keys=False, default_flow_style=None)


__all__ = ["CONFIG_KEY", "ZOO_KEY", "check_settings", "checked_config", "config_fields", "config_from_mapping",
           "config_from_settings",
           "config_yaml", "find_config", "load_config", "packaged_configs", "read_config_file"]

"""ITM configuration files: YAML in the ``zoo_configs`` style (one top-level key, :data:`CONFIG_KEY`,
holding the run's settings), read with ``yaml.safe_load`` and checked field by field.

``swarm-hrl train --config FILE`` reads them and ``swarm-hrl tune`` writes its best trial as one::

    itm:
      preset: quick          # budgets to start from (PRESETS)
      ablation: none         # ABLATIONS
      scenario: V10
      e_c: 6                 # any ITMConfig field
      truncation: {omega3: 4.0, h_base: 19.0, h_min: 13, h_max: 19}

Every error names the file and the field (``FILE: itm.truncation.omega9: ...``). Nothing in the
file runs as code: ``safe_load`` refuses Python tags such as ``!!python/object``.
"""

from __future__ import annotations

import dataclasses
import inspect
import os
from typing import Any

import yaml

from agents.hrl.config import ABLATIONS, PRESETS, ITMConfig, make_config
from agents.upper.ensemble import ProbabilisticEnsemble
from agents.upper.truncation import TruncationConfig

CONFIG_KEY = "itm"
#: the keys of the file that are not ITMConfig fields
RUN_KEYS = ("preset", "ablation")
#: ITMConfig field -> the Python types its values may have (from the field's annotation)
_TYPES: dict[str, tuple[type, ...]] = {"int": (int,), "float": (int, float), "bool": (bool,), "str": (str,),
                                       "None": (type(None),), "dict[str, Any]": (dict,)}


def _field_types(annotation: str) -> tuple[type, ...]:
    return tuple(t for part in annotation.split("|") for t in _TYPES[part.strip()])


def _check_type(where: str, value: Any, types: tuple[type, ...]) -> None:
    # a YAML bool is an int to Python: accept it only where a bool is expected
    ok = isinstance(value, types) and not (isinstance(value, bool) and bool not in types)
    if not ok:
        names = " or ".join(sorted({"null" if t is type(None) else t.__name__ for t in types}))
        raise ValueError(f"{where}: expected {names}, got {type(value).__name__} {value!r}")


def _check_keys(where: str, mapping: dict[str, Any], allowed: set[str], what: str) -> None:
    for key in mapping:
        if key not in allowed:
            raise ValueError(f"{where}.{key}: not {what}; choose from {', '.join(sorted(allowed))}")


def check_settings(settings: Any, where: str = CONFIG_KEY) -> dict[str, Any]:
    """Check one ``itm:`` mapping (names, types, nested truncation and ensemble keys); return it.

    :raises ValueError: naming the first bad field as ``where.field``.
    """
    if not isinstance(settings, dict):
        raise ValueError(f"{where}: expected a mapping of settings, got {type(settings).__name__}")
    types = {f.name: _field_types(str(f.type)) for f in dataclasses.fields(ITMConfig)}
    _check_keys(where, settings, set(types) | set(RUN_KEYS), "an ITMConfig field")
    for key, value in settings.items():
        if key == "preset" and value not in PRESETS:
            raise ValueError(f"{where}.preset: unknown preset {value!r}; choose from {', '.join(sorted(PRESETS))}")
        if key == "ablation" and value not in ABLATIONS:
            raise ValueError(f"{where}.ablation: unknown ablation {value!r}; "
                             f"choose from {', '.join(sorted(ABLATIONS))}")
        if key in types:
            _check_type(f"{where}.{key}", value, types[key])
    if "truncation" in settings:
        _check_keys(f"{where}.truncation", settings["truncation"],
                    {f.name for f in dataclasses.fields(TruncationConfig)}, "a TruncationConfig field")
        for key, value in settings["truncation"].items():
            _check_type(f"{where}.truncation.{key}", value, (int, float))
    if "ensemble" in settings:
        params = set(inspect.signature(ProbabilisticEnsemble).parameters) - {"input_dim", "output_dim", "device"}
        _check_keys(f"{where}.ensemble", settings["ensemble"], params, "an ensemble argument")
    return settings


def config_from_settings(settings: dict[str, Any], where: str = CONFIG_KEY) -> ITMConfig:
    """The ITMConfig of a checked ``itm:`` mapping (preset, then ablation, then the fields)."""
    settings = dict(check_settings(settings, where))
    preset, ablation = settings.pop("preset", "quick"), settings.pop("ablation", "none")
    try:
        config = make_config(preset, ablation, **settings)
        TruncationConfig(**config.truncation)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}: {exc}") from exc
    return config


def read_config_file(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The checked ``itm:`` settings of a YAML file.

    :raises ValueError: the file is missing or not YAML, or a field is bad (the message names it).
    """
    try:
        with open(path, encoding="utf-8") as f:
            data = yaml.safe_load(f)
    except OSError as exc:
        raise ValueError(f"{path}: cannot read the config file ({exc.strerror})") from exc
    except yaml.YAMLError as exc:
        raise ValueError(f"{path}: not a safe YAML file: {' '.join(str(exc).split())}") from exc
    if not isinstance(data, dict) or CONFIG_KEY not in data:
        raise ValueError(f"{path}: expected a top-level '{CONFIG_KEY}:' mapping")
    _check_keys(str(path), data, {CONFIG_KEY}, "a config section")
    try:
        config_from_settings(data[CONFIG_KEY])
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from exc
    return data[CONFIG_KEY]


def config_yaml(settings: dict[str, Any], header: str = "") -> str:
    """``settings`` as the text of a config file (``header`` lines become comments)."""
    check_settings(settings)
    comments = "".join(f"# {line}\n" for line in header.splitlines())
    return comments + yaml.safe_dump({CONFIG_KEY: settings}, sort_keys=False, default_flow_style=None)

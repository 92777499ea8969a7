"""The fitted presets' table as data: ``swarm_gym/fitted_presets.json``, read without running code.

``python -m swarm_gym.calibrate --fit`` writes the table (:func:`write_fitted`: atomically, keys
sorted, every float in Python's shortest round-trip spelling, so that a refit's diff shows only the
values that moved) and :func:`swarm_gym.scenario.preset` reads it (:func:`fitted_presets`). The
file is one JSON object::

    {
      "fit": {"bands": {"4": [0.6, 0.8], "8": [0.55, 0.85]}, "floor_max": 0.1,
              "n_instances": 100, "seed": 10000, "subset": 60, "target": 0.7},
      "format": 1,
      "presets": {
        "V10": {"capture_radius_scale": 0.75, "max_steps": 300,
                "strongest": {"policy": "expert-system", "subset_win_rate": 0.683..., "win_rate": 0.68}},
        "V10-O8": {...}, ...
      }
    }

``presets`` holds one entry per preset of the calibrated family, named as the preset (``"V20"``:
20 pursuers and evaders, 4 obstacles; ``"V20-O8"``: 8 obstacles): the fitted
``ScenarioConfig.capture_radius_scale`` and ``max_steps``, and the strongest scripted policy with
its win rate at those values on the fit's instances and on their first ``subset``. ``fit`` records
how the table was fitted. A field of the wrong type or range, a missing or an unknown field is a
:class:`FittedPresetsError`: one line naming the file and the field.
"""

from __future__ import annotations

import functools
import json
import math
import numbers
import os
import re
from dataclasses import dataclass
from pathlib import Path

from swarm_gym.io import atomic_write_text

#: the table that the presets read and ``calibrate --fit`` rewrites (package data, see setup.cfg)
FITTED_PATH = Path(__file__).with_name("fitted_presets.json")
#: the version of the file's layout; a file of another version is refused
FORMAT = 1

_KEY = re.compile(r"V([1-9][0-9]*)(?:-O(0|[1-9][0-9]*))?")


class FittedPresetsError(ValueError):
    """A fitted-presets file that cannot be used: the message is one line naming the file and field."""


@dataclass(frozen=True)
class Strongest:
    """The strongest scripted policy at a preset's fitted values, and its win rates."""

    policy: str
    win_rate: float
    subset_win_rate: float


@dataclass(frozen=True)
class FittedPreset:
    """The fitted fields of one calibrated preset."""

    capture_radius_scale: float
    max_steps: int
    strongest: Strongest


@dataclass(frozen=True)
class FitSettings:
    """How the table was fitted: the instance set, the target and the bands it was held to."""

    seed: int
    n_instances: int
    subset: int
    target: float
    bands: dict[int, tuple[float, float]]
    floor_max: float


@dataclass(frozen=True)
class FittedPresets:
    """The whole table: ``presets[(n, k)]`` is the preset with n agents per side and k obstacles."""

    fit: FitSettings
    presets: dict[tuple[int, int], FittedPreset]


def preset_key(n: int, n_obstacles: int) -> str:
    """The name of a table entry: ``(20, 4)`` -> ``"V20"``, ``(20, 8)`` -> ``"V20-O8"``."""
    return f"V{n}" + ("" if n_obstacles == 4 else f"-O{n_obstacles}")


# --------------------------------------------------------------------------------------------
# reading
class _Reader:
    """Field checks of one file: each failure is a one-line error naming ``source`` and the field."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, field: str, message: str) -> FittedPresetsError:
        return FittedPresetsError(f"{self.source}: {field or 'the file'} {message}")

    def obj(self, field: str, value: object, keys: tuple[str, ...] | None = None) -> dict:
        if not isinstance(value, dict):
            raise self.fail(field, f"must be a JSON object, got {value!r}")
        if keys is not None:
            missing = [k for k in keys if k not in value]
            unknown = sorted(set(value) - set(keys))
            if missing:
                raise self.fail(f"{field}.{missing[0]}" if field else missing[0], "is missing")
            if unknown:
                raise self.fail(field, f"has unknown field(s) {', '.join(map(repr, unknown))}")
        return value

    def integer(self, field: str, value: object, minimum: int) -> int:
        if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
            raise self.fail(field, f"must be an integer >= {minimum}, got {value!r}")
        return value

    def number(self, field: str, value: object, low: float, high: float, open_low: bool = False) -> float:
        if (isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value)
                or not (low < value if open_low else low <= value) or value > high):
            bounds = f"({low}, {high}]" if open_low else f"[{low}, {high}]"
            raise self.fail(field, f"must be a number in {bounds}, got {value!r}")
        return float(value)

    def rate(self, field: str, value: object) -> float:
        return self.number(field, value, 0.0, 1.0)


def _reject_duplicates(pairs: list[tuple[str, object]]) -> dict:
    out: dict = {}
    for key, value in pairs:
        if key in out:
            raise FittedPresetsError(f"the key {key!r} appears twice")
        out[key] = value
    return out


def _fit_settings(r: _Reader, data: object) -> FitSettings:
    d = r.obj("fit", data, ("bands", "floor_max", "n_instances", "seed", "subset", "target"))
    bands = {}
    for key, band in r.obj("fit.bands", d["bands"]).items():
        field = f"fit.bands.{key}"
        if not key.isdigit():
            raise r.fail(field, "must be named by an obstacle count (a non-negative integer)")
        if not (isinstance(band, list) and len(band) == 2):
            raise r.fail(field, f"must be a [low, high] pair, got {band!r}")
        low, high = r.rate(f"{field}[0]", band[0]), r.rate(f"{field}[1]", band[1])
        if low > high:
            raise r.fail(field, f"must have low <= high, got {band!r}")
        bands[int(key)] = (low, high)
    return FitSettings(seed=r.integer("fit.seed", d["seed"], 0),
                       n_instances=r.integer("fit.n_instances", d["n_instances"], 1),
                       subset=r.integer("fit.subset", d["subset"], 1), target=r.rate("fit.target", d["target"]),
                       bands=dict(sorted(bands.items())), floor_max=r.rate("fit.floor_max", d["floor_max"]))


def _preset(r: _Reader, name: str, data: object) -> tuple[tuple[int, int], FittedPreset]:
    field = f"presets.{name}"
    match = _KEY.fullmatch(name)
    if match is None or match.group(2) == "4":
        raise r.fail(field, "must be named as a preset: V<n> (4 obstacles) or V<n>-O<k>")
    key = (int(match.group(1)), int(match.group(2) or 4))
    d = r.obj(field, data, ("capture_radius_scale", "max_steps", "strongest"))
    s = r.obj(f"{field}.strongest", d["strongest"], ("policy", "subset_win_rate", "win_rate"))
    if not isinstance(s["policy"], str) or not s["policy"]:
        raise r.fail(f"{field}.strongest.policy", f"must be a policy name, got {s['policy']!r}")
    strongest = Strongest(policy=s["policy"], win_rate=r.rate(f"{field}.strongest.win_rate", s["win_rate"]),
                          subset_win_rate=r.rate(f"{field}.strongest.subset_win_rate", s["subset_win_rate"]))
    scale = r.number(f"{field}.capture_radius_scale", d["capture_radius_scale"], 0.0, math.inf, open_low=True)
    return key, FittedPreset(capture_radius_scale=scale,
                             max_steps=r.integer(f"{field}.max_steps", d["max_steps"], 1), strongest=strongest)


def parse_fitted(data: object, source: str = "fitted presets") -> FittedPresets:
    """The table from the JSON value ``data``, every field checked.

    :param source: what the error messages name (the file).
    :raises FittedPresetsError: naming the first field that is missing, unknown or malformed.
    """
    r = _Reader(source)
    d = r.obj("", data, ("fit", "format", "presets"))
    if isinstance(d["format"], bool) or d["format"] != FORMAT:
        raise r.fail("format", f"must be {FORMAT}, got {d['format']!r}")
    presets = dict(_preset(r, name, value) for name, value in r.obj("presets", d["presets"]).items())
    return FittedPresets(fit=_fit_settings(r, d["fit"]), presets=dict(sorted(presets.items())))


def read_fitted(path: str | os.PathLike[str] = FITTED_PATH) -> FittedPresets:
    """The table of the JSON file at ``path`` (parsed as data: nothing in it runs)."""
    text = Path(path).read_text(encoding="utf-8")
    try:
        data = json.loads(text, object_pairs_hook=_reject_duplicates)
    except json.JSONDecodeError as exc:
        raise FittedPresetsError(f"{path}: not valid JSON ({exc})") from None
    except FittedPresetsError as exc:
        raise FittedPresetsError(f"{path}: {exc}") from None
    return parse_fitted(data, str(path))


@functools.cache
def fitted_presets() -> FittedPresets:
    """The package's table (:data:`FITTED_PATH`), read once; :func:`write_fitted` clears the cache."""
    return read_fitted(FITTED_PATH)


# --------------------------------------------------------------------------------------------
# writing
def to_json_value(table: FittedPresets) -> dict[str, object]:
    """The table as the JSON value of the file (floats as floats, integers as integers)."""
    fit = table.fit
    return {
        "format": FORMAT,
        "fit": {"seed": int(fit.seed), "n_instances": int(fit.n_instances), "subset": int(fit.subset),
                "target": float(fit.target), "floor_max": float(fit.floor_max),
                "bands": {str(k): [float(lo), float(hi)] for k, (lo, hi) in sorted(fit.bands.items())}},
        "presets": {preset_key(n, k): {"capture_radius_scale": float(p.capture_radius_scale),
                                       "max_steps": int(p.max_steps),
                                       "strongest": {"policy": p.strongest.policy,
                                                     "win_rate": float(p.strongest.win_rate),
                                                     "subset_win_rate": float(p.strongest.subset_win_rate)}}
                    for (n, k), p in sorted(table.presets.items())},
    }


def dumps_fitted(table: FittedPresets) -> str:
    """The file's text: two-space indents, sorted keys, a final newline; refuses NaN and infinity."""
    return json.dumps(to_json_value(table), indent=2, sort_keys=True, allow_nan=False) + "\n"


def write_fitted(table: FittedPresets, path: str | os.PathLike[str] = FITTED_PATH) -> Path:
    """Check ``table`` as the reader would (a bad value is a :class:`FittedPresetsError` naming its
    field, and ``path`` keeps its old text), write it to ``path`` atomically and forget the cached
    :func:`fitted_presets`, so that the presets of this process read the new values."""
    parse_fitted(to_json_value(table), str(path))
    out = atomic_write_text(path, dumps_fitted(table))
    fitted_presets.cache_clear()
    return out

"""Loading the two layers' SB3 ``.zip`` files without unpickling anything.

SB3's ``load`` decodes every entry of the zip's ``data`` JSON that carries a ``":serialized:"``
field with cloudpickle, which runs whatever code the file's author put there (SB3 issues #1852,
#2281). :func:`load_sb3_zip` never lets it: it parses ``data`` with :mod:`json`, rebuilds each
serialised entry from the entry's readable fields through an allow-list (the policy and replay
buffer classes of this package and SB3, Gymnasium spaces from their repr, the scripted anchor
policies of :mod:`swarm_gym.policies`; schedules, last observations and episode deques are left
for SB3 to recompute or start empty) and hands SB3 every one of them through ``custom_objects``,
so that ``json_to_data`` never reaches its cloudpickle branch. An entry it cannot rebuild is
refused with :class:`~agents.common.errors.UnsafeModelError`, which points to the bundle
(``swarm-hrl export``, :mod:`agents.deploy.bundle`). The ``.pth`` entries are read by SB3
with ``torch.load(weights_only=True)`` (tensors only).

What is lost: the pickled schedule objects (rebuilt from the plain numbers beside them),
``_last_obs`` (a resumed ``learn`` resets the env first, as SB3 does when ``env`` is given) and
the episode-info deques (they start empty). ``train_freq`` is not readable in the file: it is the
algorithm's default unless the caller passes it (the ITM passes its configuration's).
"""

from __future__ import annotations

import ast
import importlib
import inspect
import json
import os
import re
import zipfile
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np

from agents.common.errors import CorruptModelError, ModelFileError, UnsafeModelError

#: classes a zip may name as its policy or replay buffer: (module, name); the old module paths
#: of the layers (``agents.imve_dqn``, ``agents.maddpg``, packages since removed) are the same classes
ALLOWED_CLASSES: dict[str, set[tuple[str, str]]] = {
    "policy_class": {("agents.upper.policies", "SwarmQPolicy"), ("agents.upper.policies", "MultiInputPolicy"),
                     ("agents.lower.policies", "MADDPGPolicy"),
                     ("stable_baselines3.common.policies", "ActorCriticPolicy")},
    "replay_buffer_class": {("stable_baselines3.common.buffers", "ReplayBuffer"),
                            ("stable_baselines3.common.buffers", "DictReplayBuffer"),
                            ("agents.upper.buffers", "OptionDictReplayBuffer"),
                            ("agents.lower.buffers", "MultiAgentReplayBuffer")},
    "rollout_buffer_class": {("stable_baselines3.common.buffers", "RolloutBuffer")},
}
MODULE_ALIASES = {"agents.imve_dqn.policies": "agents.upper.policies",
                  "agents.imve_dqn.buffers": "agents.upper.buffers",
                  "agents.maddpg.policies": "agents.lower.policies", "agents.maddpg.buffers": "agents.lower.buffers"}
#: objects a zip may hold as plain instances, rebuilt from their readable number fields
ALLOWED_INSTANCES = {"swarm_gym.policies.LeadPursuit", "swarm_gym.policies.StraightLinePursuit",
                     "agents.lower.teachers.InterceptPursuit"}
ACTIVATIONS = {"ReLU", "Tanh", "SiLU", "ELU", "LeakyReLU", "GELU"}
#: entries SB3 recomputes in ``_setup_model`` / ``_setup_learn`` when they are None
RECOMPUTED = {"lr_schedule", "exploration_schedule", "_last_obs", "_last_original_obs", "_last_episode_starts"}
#: PPO's clipping schedules, rebuilt from the constant they hold (None: no clipping)
CLIP_SCHEDULES = ("clip_range", "clip_range_vf")
DTYPES = {"float32", "float64", "int64", "int32", "int8", "uint8", "bool"}
BUNDLE_HINT = ("export the run as a bundle (swarm-hrl export RUN_DIR --out BUNDLE) and load that, or re-save the "
               "model with this package")

_TYPE = re.compile(r"^<class '([\w.]+)'>$")
_FUNC = re.compile(r"^<function (\w+)\.\w+ at 0x[0-9a-f]+>$")
_BOX = re.compile(r"Box\(([^,()]+), ([^,()]+), (\([\d, ]*\)), (\w+)\)")
_SUB = re.compile(r"'(\w+)': (Box\([^,()]+, [^,()]+, \([\d, ]*\), \w+\)|MultiBinary\(\d+\)|Discrete\(\d+\))")
_NUMBER = re.compile(r"[-+]?(?:inf|nan|\d+\.?\d*(?:e[-+]?\d+)?|\.\d+(?:e[-+]?\d+)?)")


def _unsafe(path: Path, key: str, entry: dict[str, Any], why: str = "") -> UnsafeModelError:
    kind = entry.get(":type:", "?")
    return UnsafeModelError(f"{path}: entry {key!r} ({kind}) is pickled code that this loader will not run"
                            f"{': ' + why if why else ''}; {BUNDLE_HINT}")


def _class_of(path: Path, key: str, entry: dict[str, Any]) -> type:
    allowed = ALLOWED_CLASSES.get(key)
    module = MODULE_ALIASES.get(str(entry.get("__module__")), str(entry.get("__module__")))
    names = {m.group(1) for v in entry.values() if isinstance(v, str) for m in [_FUNC.match(v)] if m}
    hits = [(mod, name) for mod, name in sorted(allowed or ()) if mod == module and name in names]
    if len(hits) != 1:
        names = sorted(f"{m}.{n}" for m, n in allowed or ())
        raise _unsafe(path, key, entry, f"not one of the allowed classes {names}")
    return getattr(importlib.import_module(hits[0][0]), hits[0][1])


def _numbers(text: str) -> list[float]:
    return [float(x) for x in _NUMBER.findall(str(text))]


def _bound(text: str, shape: tuple[int, ...], dtype: np.dtype) -> np.ndarray:
    vals = _numbers(text)
    size = int(np.prod(shape)) if shape else 1
    if len(vals) == size and "..." not in str(text):
        return np.asarray(vals, dtype=dtype).reshape(shape)
    if vals and len(set(vals)) == 1:                  # numpy's summarised repr of a uniform bound
        return np.full(shape, vals[0], dtype=dtype)
    raise ValueError(f"cannot read the bound {str(text)[:60]!r}")


def _box(low: Any, high: Any, shape: tuple[int, ...], dtype: str) -> Any:
    from gymnasium import spaces

    if dtype not in DTYPES:
        raise ValueError(f"dtype {dtype!r}")
    dt = np.dtype(dtype)
    return spaces.Box(_bound(low, shape, dt), _bound(high, shape, dt), shape=shape, dtype=dt)


def _space_from_repr(text: str) -> Any:
    from gymnasium import spaces

    m = _BOX.fullmatch(text)
    if m:
        return _box(m.group(1), m.group(2), tuple(ast.literal_eval(m.group(3))), m.group(4))
    m = re.fullmatch(r"MultiBinary\((\d+)\)", text)
    if m:
        return spaces.MultiBinary(int(m.group(1)))
    m = re.fullmatch(r"Discrete\((\d+)\)", text)
    if m:
        return spaces.Discrete(int(m.group(1)))
    raise ValueError(f"unknown space {text[:60]!r}")


def _space(entry: dict[str, Any]) -> Any:
    from gymnasium import spaces

    kind = _TYPE.match(str(entry.get(":type:", "")))
    kind = kind.group(1) if kind else ""
    if kind == "gymnasium.spaces.box.Box":
        shape = tuple(int(s) for s in entry["_shape"])
        return _box(entry["low"], entry["high"], shape, str(entry["dtype"]))
    if kind == "gymnasium.spaces.discrete.Discrete":
        return spaces.Discrete(int(entry["n"]), start=int(entry.get("start", 0)))
    if kind == "gymnasium.spaces.multi_binary.MultiBinary":
        return spaces.MultiBinary(int(entry["n"]))
    if kind == "gymnasium.spaces.dict.Dict":
        text = str(entry["spaces"])
        subs = _SUB.findall(text)
        if not subs or re.sub(_SUB, "", text).strip("{}, ") != "":
            raise ValueError(f"cannot read the Dict space {text[:80]!r}")
        return spaces.Dict({name: _space_from_repr(sub) for name, sub in subs})
    raise ValueError(f"space type {kind!r}")


def _instance(entry: dict[str, Any]) -> Any:
    m = _TYPE.match(str(entry.get(":type:", "")))
    if m is None or m.group(1) not in ALLOWED_INSTANCES:
        raise ValueError("not an allowed instance")
    module, name = m.group(1).rsplit(".", 1)
    cls = getattr(importlib.import_module(module), name)
    params = inspect.signature(cls).parameters
    kwargs = {k: float(entry[k]) for k in params if k in entry}
    return cls(**kwargs)


def _constant(entry: dict[str, Any], what: str) -> float:
    """The value of a pickled constant schedule (SB3's ``FloatSchedule(ConstantSchedule(val))``)."""
    text = str(entry.get("value_schedule", ""))
    value = _numbers(text)
    if len(value) != 1 or "ConstantSchedule" not in text:
        raise ValueError(f"{what} other than a constant")
    return value[0]


def _policy_kwargs(entry: dict[str, Any], extractors: tuple[type, ...] = ()) -> dict[str, Any]:
    """A pickled ``policy_kwargs`` dict: plain values as they are, ``activation_fn`` by its torch class
    name, ``features_extractor_class`` when it names one of ``extractors``."""
    from torch import nn

    out: dict[str, Any] = {}
    for k, v in entry.items():
        if k.startswith(":"):
            continue
        if k == "features_extractor_class":
            m = _TYPE.match(str(v))
            hits = [c for c in extractors if m and m.group(1) == f"{c.__module__}.{c.__qualname__}"]
            if len(hits) != 1:
                raise ValueError(f"features_extractor_class {v!r} is not one of the allowed "
                                 f"{sorted(f'{c.__module__}.{c.__qualname__}' for c in extractors)}")
            out[k] = hits[0]
        elif k == "activation_fn":
            m = _TYPE.match(str(v))
            name = m.group(1).rsplit(".", 1)[-1] if m and m.group(1).startswith("torch.nn.modules.") else ""
            if name not in ACTIVATIONS:
                raise ValueError(f"activation_fn {v!r}")
            out[k] = getattr(nn, name)
        elif isinstance(v, str) and v.startswith("<"):
            raise ValueError(f"policy_kwargs[{k!r}] is an object {v[:60]!r}")
        else:
            out[k] = v
    return out


def rebuild_entries(path: Path, data: dict[str, Any], cls: type, overrides: dict[str, Any],
                    extractors: tuple[type, ...] = ()) -> dict[str, Any]:
    """``custom_objects`` for every serialised entry of ``data`` (UnsafeModelError where none can be built);
    ``extractors``: the features-extractor classes its ``policy_kwargs`` may name."""
    from stable_baselines3.common.type_aliases import TrainFreq, TrainFrequencyUnit

    custom: dict[str, Any] = {}
    for key, entry in data.items():
        if key in overrides:
            custom[key] = overrides[key]
            continue
        if not (isinstance(entry, dict) and ":serialized:" in entry):
            continue
        try:
            if key in ALLOWED_CLASSES:
                custom[key] = _class_of(path, key, entry)
            elif key in ("observation_space", "action_space"):
                custom[key] = _space(entry)
            elif key in RECOMPUTED:
                custom[key] = None
            elif key in CLIP_SCHEDULES:
                custom[key] = _constant(entry, key)
            elif key in ("ep_info_buffer", "ep_success_buffer"):
                custom[key] = deque(maxlen=int(data.get("_stats_window_size", 100)))
            elif key == "train_freq":
                default = inspect.signature(cls.__init__).parameters["train_freq"].default
                freq = default if isinstance(default, tuple) else (int(default), "step")
                custom[key] = TrainFreq(int(freq[0]), TrainFrequencyUnit(freq[1]))
            elif key == "policy_kwargs":
                custom[key] = _policy_kwargs(entry, extractors)
            elif key == "learning_rate":
                custom[key] = _constant(data.get("lr_schedule", {}), "a learning-rate schedule")
            elif key == "anchor_policy":
                custom[key] = _instance(entry)
            else:
                raise _unsafe(path, key, entry)
        except UnsafeModelError:
            raise
        except (ValueError, KeyError, TypeError, AttributeError) as exc:
            raise _unsafe(path, key, entry, str(exc)) from None
    return custom


def read_zip_data(path: Path) -> dict[str, Any]:
    """The ``data`` JSON of an SB3 zip, after checking the archive (CorruptModelError otherwise)."""
    try:
        with zipfile.ZipFile(path) as archive:
            bad = archive.testzip()
            if bad is not None:
                raise CorruptModelError(f"{path}: zip entry {bad} is damaged (CRC mismatch)")
            names = archive.namelist()
            if "data" not in names or "policy.pth" not in names:
                raise CorruptModelError(f"{path} is not an SB3 model: it has no 'data' or 'policy.pth' entry")
            text = archive.read("data").decode("utf-8")
    except (zipfile.BadZipFile, zipfile.LargeZipFile, EOFError, OSError, UnicodeDecodeError) as exc:
        raise CorruptModelError(f"{path} is not a readable zip file ({exc})") from None
    try:
        data = json.loads(text)
    except ValueError as exc:
        raise CorruptModelError(f"{path}: its 'data' entry is not JSON ({exc})") from None
    if not isinstance(data, dict):
        raise CorruptModelError(f"{path}: its 'data' entry must be a JSON object")
    return data


def load_sb3_zip(path: str | os.PathLike[str], cls: type, env: Any = None, device: str = "cpu",
                 extractors: tuple[type, ...] = (), **overrides: Any) -> Any:
    """``cls.load(path)`` with every serialised entry rebuilt here, so nothing in the file runs.

    :param cls: the algorithm (``IMVEDQN``, ``MADDPG``, SB3's ``PPO``).
    :param extractors: the features-extractor classes the file's ``policy_kwargs`` may name (the
        caller's own; none by default).
    :param overrides: entries to use instead of the file's (e.g. ``train_freq``).
    :raises ModelFileError: CorruptModelError (not a readable SB3 zip, or weights that do not fit the
        model), UnsafeModelError (an entry that only unpickling could restore).
    """
    path = Path(path)
    if not path.is_file():
        raise ModelFileError(f"model file {str(path)!r} does not exist")
    data = read_zip_data(path)
    custom = rebuild_entries(path, data, cls, overrides, extractors)
    left = [k for k, v in data.items() if isinstance(v, dict) and ":serialized:" in v and k not in custom]
    if left:                                                    # never reached: a guard for later edits
        raise UnsafeModelError(f"{path}: entries {left} would be unpickled; {BUNDLE_HINT}")
    try:
        return cls.load(path, env=env, device=device, custom_objects=custom)
    except ModelFileError:
        raise
    except Exception as exc:  # a file that parses but does not fit: weights, shapes, a missing key
        raise CorruptModelError(f"{path} does not load as a {cls.__name__} model: "
                                f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}") from None


def load_layer(path: str | os.PathLike[str], kind: str, env: Any = None, **overrides: Any) -> Any:
    """An upper (``IMVEDQN``) or lower (``MADDPG``) model from its zip, safely (see :func:`load_sb3_zip`)."""
    if kind == "upper":
        from agents.upper import IMVEDQN as cls
    elif kind == "lower":
        from agents.lower import MADDPG as cls
    else:
        raise ValueError(f"kind must be 'upper' or 'lower', got {kind!r}")
    return load_sb3_zip(path, cls, env=env, **overrides)


__all__ = ["ALLOWED_CLASSES", "BUNDLE_HINT", "load_layer", "load_sb3_zip", "read_zip_data", "rebuild_entries"]


# --------------------------------------------------------------------------------------------
# replay buffers: plain arrays, read back into the run that wrote them
def file_sha256(path: str | os.PathLike[str]) -> str:
    import hashlib

    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def load_run_buffer(model: Any, path: str | os.PathLike[str], run_dir: str | os.PathLike[str],
                    expected_sha256: str | None) -> None:
    """Fill ``model.replay_buffer`` from the ``.npz`` a checkpoint of this run wrote
    (:func:`agents.common.buffer_files.load_buffer`: arrays only, ``allow_pickle=False``).

    The file cannot carry code; the checks here are for a run folder that was damaged or mixed up:
    the file must lie inside ``run_dir`` and have the sha256 the run recorded when it wrote it.

    :raises CorruptModelError: outside the run folder, another file than the one written, or
        arrays that do not fit the model's buffer.
    """
    from agents.common.buffer_files import load_buffer

    path, run_dir = Path(path).resolve(), Path(run_dir).resolve()
    if run_dir not in path.parents:
        raise CorruptModelError(f"replay buffer {path} is outside the run folder {run_dir}; it is not read")
    if not path.is_file():
        raise CorruptModelError(f"replay buffer {path} is missing: the run folder is damaged; start a new run")
    if expected_sha256 is None or file_sha256(path) != expected_sha256:
        raise CorruptModelError(f"replay buffer {path} is not the one this run wrote (its sha256 is not the one "
                                f"recorded); start a new run")
    try:
        load_buffer(model.replay_buffer, path)
    except ValueError as exc:
        raise CorruptModelError(str(exc)) from None

"""Parameter arrays and specs of the numpy forwards: views of a module's weights, checks, activations."""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any

import numpy as np

#: activations the numpy forward implements, by torch class name
ACTIVATIONS = {"ReLU": "relu", "Tanh": "tanh"}
LAYER_KEY = re.compile(r"^(?P<seq>[a-z_]+)\.(?P<idx>\d+)\.(?P<kind>weight|bias)$")


def activate(x: np.ndarray, name: str) -> np.ndarray:
    if name == "relu":
        return np.maximum(x, 0.0, out=x)
    if name == "tanh":
        return np.tanh(x, out=x)
    raise ValueError(f"activation must be one of {sorted(ACTIVATIONS.values())}, got {name!r}")


def spec_activation(spec: Mapping[str, Any], kind: str, default: str, allowed: Any) -> str:
    """Check ``spec["kind"]`` and return its activation name, which must be in ``allowed``."""
    if spec.get("kind") != kind:
        raise ValueError(f"spec['kind'] must be {kind!r}, got {spec.get('kind')!r}")
    activation = str(spec.get("activation", default))
    if activation not in allowed:
        raise ValueError(f"spec['activation'] must be one of {sorted(allowed)}, got {activation!r}")
    return activation


def as_f32(name: str, a: Any) -> np.ndarray:
    arr = np.asarray(a)
    if arr.dtype != np.float32:
        raise ValueError(f"parameter {name!r} must be float32, got {arr.dtype}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"parameter {name!r} contains NaN or inf")
    return arr


def param_arrays(module: Any) -> dict[str, np.ndarray] | None:
    """The module's parameters and buffers as numpy views (shared memory), None if not on the CPU."""
    out = {}
    for name, t in module.state_dict(keep_vars=True).items():
        if t.device.type != "cpu":
            return None
        out[name] = t.detach().numpy()
    return out


def activation_name(module: Any) -> str | None:
    cls = getattr(module, "activation_fn", None) or type(getattr(module, "activation", None))
    return ACTIVATIONS.get(getattr(cls, "__name__", ""))

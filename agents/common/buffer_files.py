"""Replay buffers written as plain arrays, so that a checkpoint never holds code.

SB3's ``save_replay_buffer`` pickles the whole buffer object, and unpickling it runs whatever the
file asks for. Here a buffer is written as one ``.npz`` of its arrays and plain numbers, and read
back with ``allow_pickle=False`` *into the buffer that the model already built* from its own
settings: a file can only fill in arrays of the shapes and dtypes that buffer has, never choose a
class or a callable (docs/guarantees.md).

What is written: every attribute of the buffer that is a numpy array, a dict of numpy arrays (the
observations of a :class:`~stable_baselines3.common.buffers.DictReplayBuffer`) or a plain number
(``pos``, ``full`` and the counters of our buffers). What is not: the spaces, the device and the
shapes, which come from the model.
"""

from __future__ import annotations

import io
import os
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from swarm_gym.io import atomic_write

#: settings that the file must agree with rather than overwrite
_FIXED = ("buffer_size", "n_envs", "n_agents", "n_steps", "action_dim", "optimize_memory_usage",
          "handle_timeout_termination")
_SCALAR = (bool, int, float, np.bool_, np.integer, np.floating)


def buffer_arrays(buffer: Any) -> dict[str, np.ndarray]:
    """The buffer's state as flat ``name -> array`` (dict entries as ``name/key``, numbers 0-d)."""
    out: dict[str, np.ndarray] = {}
    for name, value in vars(buffer).items():
        if isinstance(value, np.ndarray):
            out[name] = value
        elif isinstance(value, dict) and value and all(isinstance(v, np.ndarray) for v in value.values()):
            out.update({f"{name}/{key}": v for key, v in value.items()})
        elif isinstance(value, _SCALAR):
            out[name] = np.asarray(value)
    return out


def save_buffer(buffer: Any, path: str | os.PathLike[str]) -> Path:
    """Write ``buffer`` to ``path`` (``.npz``) atomically."""

    def write(tmp: str) -> None:
        with open(tmp, "wb") as fh:
            np.savez(fh, **buffer_arrays(buffer))

    return atomic_write(path, write)


def _read(path: Path) -> dict[str, np.ndarray]:
    try:
        with np.load(io.BytesIO(path.read_bytes()), allow_pickle=False) as data:
            return {name: data[name] for name in data.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise ValueError(f"{path}: not a replay buffer this library wrote ({type(exc).__name__}: {exc})") from None


def load_buffer(buffer: Any, path: str | os.PathLike[str]) -> None:
    """Fill ``buffer`` (built by the model from its own settings) from the file :func:`save_buffer` wrote.

    :raises ValueError: a missing or unknown entry, or one whose shape, dtype or setting differs
        from the buffer's; the buffer is left unchanged.
    """
    path = Path(path)
    data, fresh = _read(path), buffer_arrays(buffer)
    missing, unknown = sorted(set(fresh) - set(data)), sorted(set(data) - set(fresh))
    if missing or unknown:
        raise ValueError(f"{path}: does not fit this model's replay buffer ({type(buffer).__name__}): "
                         f"missing {missing or 'nothing'}, unknown {unknown or 'nothing'}")
    for name, value in data.items():
        want = fresh[name]
        if value.dtype != want.dtype or value.ndim != want.ndim:
            raise ValueError(f"{path}: {name!r} is {value.dtype}{list(value.shape)}, this buffer holds "
                             f"{want.dtype}{list(want.shape)}")
        # arrays that grow with the worlds seen start empty; every other one must fit exactly
        if value.shape != want.shape and not (want.ndim and want.shape[0] == 0):
            raise ValueError(f"{path}: {name!r} has shape {list(value.shape)}, this buffer holds {list(want.shape)}")
        if want.ndim == 0 and name in _FIXED and value.item() != want.item():
            raise ValueError(f"{path}: written for {name}={value.item()!r}, this model's buffer has {want.item()!r}")
        if value.dtype.kind == "f" and not np.all(np.isfinite(value)):
            raise ValueError(f"{path}: {name!r} holds NaN or inf")
    pos = int(data["pos"])
    if not 0 <= pos < buffer.buffer_size:
        raise ValueError(f"{path}: pos={pos} lies outside the buffer of {buffer.buffer_size}")
    for name, value in data.items():
        attr, _, key = name.partition("/")
        current = getattr(buffer, attr)
        if key:
            current[key] = value.copy()
        elif value.ndim == 0:
            setattr(buffer, attr, type(current)(value.item()) if isinstance(current, (bool, int, float)) else value[()])
        else:
            setattr(buffer, attr, value.copy())

"""What an ITM run is, apart from its models: its setup (:class:`RunSetup`: the configuration, the
folder, the seed, ...) and its state (:class:`RunState`, the run's ``state.json``: the phase, the
counters, the seconds by phase and the checkpoint's pointers), with the checks a resume makes
before it trusts the file (:func:`check_state`).

A resume acts on the state's phase and counters: a phase it does not know ran nothing and exited 0,
a ``cross_episodes`` past E_c marked the run done, a negative one cross-trained again with
counters that no longer agreed with the checkpoint, and a field of another JSON type ended in a
traceback far from the file. :func:`check_state` refuses each with one line naming the file and the
field. Fields it does not know are kept as they are (a later version may add some).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import re
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from agents.common.errors import CorruptModelError
from agents.common.json_files import json_kind
from swarm_gym.io import atomic_write_text

if TYPE_CHECKING:
    from agents.itm.config import ITMConfig

_SHA256 = re.compile(r"[0-9a-f]{64}")

#: the phases of a run, in order: phase 1 (``upper``), phase 2 (``lower``), cross-training, done
PHASES = ("upper", "lower", "cross", "done")
#: the run's state in its folder
STATE_FILE = "state.json"
#: what a cross-training checkpoint records in the state, in the order it writes them
CHECKPOINT_FIELDS = ("cross_generation", "buffer_sha256", "resume_sha256", "lower_steps", "lower_updates",
                     "upper_timesteps")

__all__ = ["CHECKPOINT_FIELDS", "PHASES", "STATE_FILE", "RunSetup", "RunState", "check_state"]


@dataclass(frozen=True)
class RunSetup:
    """What the phases of a run read and never change.

    :param config: the run's configuration.
    :param out: the run folder.
    :param seed: the run's seed.
    :param tb: the TensorBoard root (the run's ``tensorboard_log``, else ``out/tb``).
    :param verbose: how much the phases print.
    :param progress_bar: show progress bars (and the second process's progress lines).
    """

    config: ITMConfig
    out: Path
    seed: int
    tb: Path
    verbose: int = 0
    progress_bar: bool = False


@dataclass
class RunState:
    """The run's ``state.json``, typed: what the phases advance and a resume continues from.

    :param phase: one of :data:`PHASES`.
    :param cross_episodes: cross-training episodes so far (0 to E_c).
    :param wall_seconds: seconds by phase (``upper``, ``lower``, ``pretrain``: both at once, ``cross``).
    :param seed: the run's seed (None: the file has none).
    :param cross_generation: the checkpoint folder ``cross/gen-NNNNNN`` that the state names
        (:mod:`agents.itm.generations`); None before the first checkpoint.
    :param buffer_sha256: the checkpoint's replay buffers, file name -> sha256.
    :param resume_sha256: the exact-resume files of an early stop's checkpoint, file name -> sha256
        (:mod:`agents.itm.resume`); None for a checkpoint inside a step.
    :param lower_steps, lower_updates: the lower layer's cross-training steps and updates.
    :param upper_timesteps: the upper model's decisions at the checkpoint.
    :param cross_guard: the final guard's measurement (:func:`agents.itm.selection.guard_final_upper`).
    :param extra: the file's fields that this version does not know, kept as they are.

    The optional fields are written when they are set (``resume_sha256`` as null beside the other
    checkpoint fields), so that the file is the one the run wrote before the state was typed.
    """

    phase: str = "upper"
    cross_episodes: int = 0
    wall_seconds: dict[str, float] = dataclasses.field(default_factory=dict)
    seed: int | None = None
    cross_generation: int | None = None
    buffer_sha256: dict[str, str] | None = None
    resume_sha256: dict[str, str] | None = None
    lower_steps: int | None = None
    lower_updates: int | None = None
    upper_timesteps: int | None = None
    cross_guard: dict[str, Any] | None = None
    extra: dict[str, Any] = dataclasses.field(default_factory=dict)

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> RunState:
        """The state of a parsed ``state.json`` (one that :func:`check_state` accepted, for a resume)."""
        known = {f.name for f in dataclasses.fields(cls)} - {"extra"}
        return cls(**{k: v for k, v in data.items() if k in known},
                   extra={k: v for k, v in data.items() if k not in known})

    def to_json(self) -> dict[str, Any]:
        """The ``state.json`` object, its keys in the order the run first writes them."""
        out: dict[str, Any] = {"phase": self.phase, "cross_episodes": self.cross_episodes}
        if self.seed is not None:
            out["seed"] = self.seed
        out["wall_seconds"] = dict(self.wall_seconds)
        for name in CHECKPOINT_FIELDS:
            value = getattr(self, name)
            if value is not None or (name == "resume_sha256" and self.buffer_sha256 is not None):
                out[name] = value
        if self.cross_guard is not None:
            out["cross_guard"] = self.cross_guard
        return {**out, **self.extra}

    def write(self, path: str | Path) -> None:
        """Write the state to ``path`` atomically (one rename: the switch to a new checkpoint)."""
        atomic_write_text(path, json.dumps(self.to_json(), indent=2))

    def add_seconds(self, phase: str, seconds: float) -> None:
        """Count ``seconds`` of wall time to ``phase``."""
        self.wall_seconds[phase] = self.wall_seconds.get(phase, 0.0) + seconds

    @contextlib.contextmanager
    def timed(self, phase: str) -> Iterator[None]:
        """Count the wall time of the block to ``phase`` when it ends without an exception (an
        interrupted phase runs again from scratch, and only that run counts)."""
        t0 = time.perf_counter()
        yield
        self.add_seconds(phase, time.perf_counter() - t0)


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def check_state(state: Any, path: str | Path, e_c: int) -> dict[str, Any]:
    """``state`` (the parsed ``state.json`` of a run of ``e_c`` cross-training episodes) if a resume
    can act on it.

    Required: ``phase`` (one of :data:`PHASES`), ``cross_episodes`` (0 to E_c; 0
    before cross-training, E_c when done) and ``wall_seconds`` (seconds >= 0 by phase). Checked when
    present: ``seed`` (an integer), ``upper_timesteps`` and ``lower_steps`` (integers >= 0),
    ``cross_generation`` (an integer >= 1), ``buffer_sha256`` (file name -> sha256), ``resume_sha256``
    (null or file name -> sha256) and ``cross_guard`` (an object).

    :raises CorruptModelError: one line naming ``path`` and the first field that is wrong.
    """

    def bad(field: str, need: str) -> CorruptModelError:
        got = state.get(field) if isinstance(state, dict) else state
        return CorruptModelError(f"{path}: {field} must be {need}, got {got!r} (a damaged run state; it cannot be "
                                 "resumed)")

    if not isinstance(state, dict):
        raise CorruptModelError(f"{path}: the run state must be a JSON object, got {json_kind(state)}")
    for field in ("phase", "cross_episodes", "wall_seconds"):
        if field not in state:
            raise CorruptModelError(f"{path}: the run state has no {field} (a damaged run state; it cannot be "
                                    "resumed)")
    phase, episodes = state["phase"], state["cross_episodes"]
    if phase not in PHASES:
        raise bad("phase", "one of " + ", ".join(map(repr, PHASES)))
    if not _is_int(episodes) or not 0 <= episodes <= e_c:
        raise bad("cross_episodes", f"an integer from 0 to E_c = {e_c}")
    if phase in ("upper", "lower") and episodes != 0:
        raise bad("cross_episodes", f"0 in phase {phase!r} (cross-training has not started)")
    if phase == "done" and episodes != e_c:
        raise bad("cross_episodes", f"E_c = {e_c} in phase 'done'")
    walls = state["wall_seconds"]
    if not isinstance(walls, dict) or not all(
            isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) and v >= 0
            for v in walls.values()):
        raise bad("wall_seconds", "an object of seconds >= 0 by phase")
    for field, least in (("seed", None), ("upper_timesteps", 0), ("lower_steps", 0), ("cross_generation", 1)):
        value = state.get(field)
        if value is not None and (not _is_int(value) or (least is not None and value < least)):
            raise bad(field, "an integer" + ("" if least is None else f" >= {least}"))
    for field, nullable in (("buffer_sha256", False), ("resume_sha256", True)):
        value = state.get(field)
        if value is None and (nullable or field not in state):
            continue
        if not isinstance(value, dict) or not all(isinstance(h, str) and _SHA256.fullmatch(h)
                                                  for h in value.values()):
            raise bad(field, ("null or " if nullable else "") + "an object of file name -> sha256 (64 hex digits)")
    if "cross_guard" in state and not isinstance(state["cross_guard"], dict):
        raise bad("cross_guard", "an object")
    return state

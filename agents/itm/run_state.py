"""The checks on an ITM run's ``state.json`` before a resume trusts it (:meth:`ITMRun.load_state
<agents.itm.run.ITMRun.load_state>`).

A resume acts on the state's phase and counters: a phase it does not know ran nothing and exited 0,
a ``cross_episodes`` past E_c marked the run done, a negative one cross-trained again with
counters that no longer agreed with the checkpoint, and a field of another JSON type ended in a
traceback far from the file. :func:`check_state` refuses each with one line naming the file and the
field. Fields it does not know are kept as they are (a later version may add some).
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

from agents.common.errors import CorruptModelError
from agents.common.json_files import json_kind, read_json_object

_SHA256 = re.compile(r"[0-9a-f]{64}")


__all__ = ["check_state", "read_json_object"]


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def check_state(state: Any, path: str | Path, e_c: int) -> dict[str, Any]:
    """``state`` (the parsed ``state.json`` of a run of ``e_c`` cross-training episodes) if a resume
    can act on it.

    Required: ``phase`` (one of :data:`agents.itm.run.PHASES`), ``cross_episodes`` (0 to E_c; 0
    before cross-training, E_c when done) and ``wall_seconds`` (seconds >= 0 by phase). Checked when
    present: ``seed`` (an integer), ``upper_timesteps`` and ``lower_steps`` (integers >= 0),
    ``cross_generation`` (an integer >= 1), ``buffer_sha256`` (file name -> sha256), ``resume_sha256``
    (null or file name -> sha256) and ``cross_guard`` (an object).

    :raises CorruptModelError: one line naming ``path`` and the first field that is wrong.
    """
    from agents.itm.run import PHASES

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

"""Cross-training checkpoints that cannot tear: one folder per checkpoint, switched by one rename.

A checkpoint is several files (the two models, their replay buffers, the callback's state and, at
an early stop, the exact-resume state). Replacing them one by one leaves a run that a full disk
or a ``kill -9`` between two of them can no longer resume. So each checkpoint is written whole
into a new folder ``cross/.gen-NNNNNN.tmp``, flushed to disk, renamed to ``cross/gen-NNNNNN``, and
only then named by ``state.json`` (itself replaced by one rename). The folder of the previous
checkpoint is removed after that. At any moment ``state.json`` names a complete folder; whatever a
killed checkpoint left beside it is removed by the next one (docs/guarantees.md).
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable
from pathlib import Path

from agents.common.errors import CorruptModelError
from agents.itm.run_state import STATE_FILE, RunState

PREFIX = "gen-"
#: the field of the run's state that names the current checkpoint (:attr:`RunState.cross_generation`)
STATE_KEY = "cross_generation"


def generation_name(n: int) -> str:
    return f"{PREFIX}{n:06d}"


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_tree(path: Path) -> None:
    for item in sorted(path.rglob("*")):
        if item.is_file():
            with open(item, "rb") as fh:
                os.fsync(fh.fileno())
    _fsync_dir(path)


def write_generation(cross: Path, n: int, write: Callable[[Path], None]) -> Path:
    """Call ``write(folder)`` on a fresh temporary folder, flush it, and rename it to generation ``n``."""
    cross.mkdir(parents=True, exist_ok=True)
    final, tmp = cross / generation_name(n), cross / f".{generation_name(n)}.tmp"
    for stale in (tmp, final):               # left by a checkpoint that was killed before state.json named it
        if stale.exists():
            shutil.rmtree(stale)
    tmp.mkdir()
    try:
        write(tmp)
        _fsync_tree(tmp)
        os.replace(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    _fsync_dir(cross)
    return final


def latest_generation(folder: Path) -> Path | None:
    """The newest complete checkpoint folder in ``folder`` (renamed, so whole); None when there is none.

    For checkpoints that no other file names (the end-to-end baseline's): a folder exists under
    its final name only once :func:`write_generation` has flushed it."""
    if not folder.is_dir():
        return None
    found = sorted(p for p in folder.iterdir()
                   if p.is_dir() and p.name.startswith(PREFIX) and p.name[len(PREFIX):].isdigit())
    return found[-1] if found else None


def generation_number(path: Path | None) -> int:
    """The number of a checkpoint folder's name; 0 for None."""
    return 0 if path is None else int(path.name[len(PREFIX):])


def prune(cross: Path, keep: str) -> None:
    """Remove every checkpoint folder in ``cross`` but ``keep`` (older ones, and a killed one's leftovers)."""
    for item in cross.iterdir():
        if item.name != keep and item.is_dir() and item.name.lstrip(".").startswith(PREFIX):
            shutil.rmtree(item)


def current_generation(run_dir: str | os.PathLike[str], state: RunState) -> Path | None:
    """The checkpoint folder that ``state`` (the run's ``state.json``) names; None before the first one.

    :raises CorruptModelError: a damaged pointer, a missing folder, or a run folder written before
        checkpoints were folders (its replay buffers are pickles, which are never read).
    """
    run_dir = Path(run_dir)
    n = state.cross_generation
    if n is None:
        old = (run_dir / "cross" / "upper_buffer.pkl").exists()
        if state.cross_episodes or state.resume_sha256 or old:
            raise CorruptModelError(f"{run_dir}: its cross-training checkpoint is in the old format (pickled replay "
                                    f"buffers, which are never read); it cannot be resumed: start a new run")
        return None
    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        raise CorruptModelError(f"{run_dir / STATE_FILE}: {STATE_KEY} must be a positive integer, got {n!r}")
    path = run_dir / "cross" / generation_name(n)
    if not path.is_dir():
        raise CorruptModelError(f"{run_dir / STATE_FILE} names the checkpoint {path.name}, which is missing; "
                                f"the run folder is damaged")
    return path


def checkpoint_dir(run_dir: str | os.PathLike[str]) -> Path:
    """The run's current cross-training checkpoint folder, from its ``state.json``."""
    from agents.common.json_files import read_json_object

    run_dir = Path(run_dir)
    path = current_generation(run_dir, RunState.from_json(read_json_object(run_dir / STATE_FILE, "run state")))
    if path is None:
        raise CorruptModelError(f"{run_dir}: no cross-training checkpoint yet")
    return path

"""The progress of a job in another process, shown by its parent.

The job rewrites a small JSON file as it goes (:class:`ProgressFile`: ``{"done", "total",
"unit"}``, atomically, at each new percent); the parent reads it from a thread and prints one line
at each tenth (:class:`ProgressLines`). The file is a view of the job, not its state: a stopped
job leaves it as it last was, nothing reads it back to resume, and a rerun rewrites it. One line
per tenth, not a second bar, because the parent's own bar may be SB3's (rich) live display, which
keeps printed lines above it but not another bar beside it.
"""

from __future__ import annotations

import json
import sys
import threading
from pathlib import Path

from swarm_gym.io import atomic_write_text


class ProgressFile:
    """Write ``done`` of ``total`` to ``path`` at each new percent of ``total`` (and at the end).

    :param path: the file (its folder is made).
    :param total: what the job counts to (its episodes, its iterations).
    :param unit: the word of the count, e.g. ``"episodes"``.
    """

    def __init__(self, path: str | Path, total: int, unit: str) -> None:
        self.path = Path(path)
        self.total = max(1, int(total))
        self.unit = unit
        self._percent = -1
        self.update(0)

    def update(self, done: int) -> None:
        done = min(int(done), self.total)
        percent = 100 * done // self.total
        if percent > self._percent:
            self._percent = percent
            atomic_write_text(self.path, json.dumps({"done": done, "total": self.total, "unit": self.unit}))


def read_progress(path: str | Path) -> tuple[int, int, str] | None:
    """(done, total, unit) of a :class:`ProgressFile`; None while there is none or it is not one."""
    try:
        data = json.loads(Path(path).read_text())
        done, total, unit = int(data["done"]), int(data["total"]), str(data["unit"])
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return (done, total, unit) if 0 <= done <= total and total > 0 else None


class ProgressLines:
    """Print ``LABEL: 40% (120/300 episodes)`` on stderr each time the job writing ``path`` passes a
    tenth of its total, from a daemon thread that reads the file every ``every`` seconds.

    Use as a context manager; leaving it normally reads the file once more (so the last line of a
    finished job is its 100 %), leaving it on an exception stops at once.
    """

    def __init__(self, path: str | Path, label: str, every: float = 0.5) -> None:
        self.path = Path(path)
        self.label = label
        self.every = every
        self._tenth = -1
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._watch, name=f"progress of {label}", daemon=True)

    def poll(self) -> None:
        """Read the file; print a line if the job passed a tenth since the last one."""
        progress = read_progress(self.path)
        if progress is None:
            return
        done, total, unit = progress
        tenth = 10 * done // total
        if tenth > self._tenth:
            self._tenth = tenth
            print(f"{self.label}: {100 * done // total}% ({done}/{total} {unit})", file=sys.stderr, flush=True)

    def _watch(self) -> None:
        while not self._stop.wait(self.every):
            self.poll()

    def __enter__(self) -> ProgressLines:
        self._thread.start()
        return self

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        self._stop.set()
        self._thread.join()
        if exc_type is None:
            self.poll()

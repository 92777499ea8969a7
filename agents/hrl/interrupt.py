"""Stopping a training run cleanly on SIGINT (Ctrl-C) or SIGTERM.

Inside :func:`stop_on_signal` the first signal only asks the run to stop: cross-training finishes
its current episode, writes its checkpoint and returns (a pre-training phase finishes first); the
command then exits with :data:`INTERRUPTED_EXIT` (130, the shell's code for SIGINT) and
``--resume`` continues from the checkpoint. Further signals while it stops are reported and
ignored, so a second Ctrl-C during the save cannot leave a half-written file (every file is
written atomically in any case).
"""

from __future__ import annotations

import signal
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

INTERRUPTED_EXIT = 130
_state = {"requested": False, "active": False}


def stop_requested() -> bool:
    """Whether a signal asked the running job to stop (always False outside :func:`stop_on_signal`)."""
    return _state["active"] and _state["requested"]


def request_stop() -> None:
    _state["requested"] = True


def _handler(signum: int, frame: Any) -> None:
    name = signal.Signals(signum).name
    if _state["requested"]:
        print(f"\n{name} again: already stopping, the checkpoint is being written", file=sys.stderr, flush=True)
        return
    request_stop()
    print(f"\n{name}: stopping after the current episode and writing a checkpoint (resume with --resume)",
          file=sys.stderr, flush=True)


@contextmanager
def stop_on_signal(signals: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM)) -> Iterator[None]:
    """Within the block, SIGINT/SIGTERM set :func:`stop_requested` instead of raising."""
    previous = {s: signal.signal(s, _handler) for s in signals}
    _state.update(requested=False, active=True)
    try:
        yield
    finally:
        _state["active"] = False
        for s, h in previous.items():
            signal.signal(s, h)

"""Stopping a training run cleanly on SIGINT (Ctrl-C) or SIGTERM.

Inside :func:`stop_on_signal` the first signal only asks the run to stop. Cross-training finishes
its current episode, writes its checkpoint and returns; a pre-training phase stops at its next
environment step or update (:class:`StopOnRequest`, :func:`check_stop` raise :class:`Interrupted`)
and writes nothing, so that ``--resume`` runs it again from its start. The command then exits with
:data:`INTERRUPTED_EXIT` (130, the shell's code for SIGINT). Further signals while it stops are
reported and ignored, so a second Ctrl-C during the save cannot leave a half-written file (every
file is written atomically in any case). Outside :func:`stop_on_signal` nothing here stops
anything: a signal is Python's ``KeyboardInterrupt`` as usual.

It lives in ``agents.common`` so that both layers' pre-trainings can check it.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback

INTERRUPTED_EXIT = 130
_state = {"requested": False, "active": False}


class Interrupted(Exception):
    """A pre-training phase stopped on request (:func:`stop_requested`); it wrote nothing."""


def stop_requested() -> bool:
    """Whether a signal asked the running job to stop (always False outside :func:`stop_on_signal`)."""
    return _state["active"] and _state["requested"]


def request_stop() -> None:
    _state["requested"] = True


def check_stop(where: str = "training") -> None:
    """Raise :class:`Interrupted` if a stop was requested (a loop of a pre-training calls it)."""
    if stop_requested():
        raise Interrupted(f"{where} stopped on request")


class StopOnRequest(BaseCallback):
    """An SB3 callback that raises :class:`Interrupted` at the first step after a stop request."""

    def __init__(self, where: str = "training") -> None:
        super().__init__()
        self.where = where

    def _on_step(self) -> bool:
        check_stop(self.where)
        return True


def _handler(signum: int, frame: Any) -> None:
    name = signal.Signals(signum).name
    if _state["requested"]:
        print(f"\n{name} again: already stopping, the checkpoint is being written", file=sys.stderr, flush=True)
        return
    request_stop()
    print(f"\n{name}: stopping (cross-training: after the current episode, with a checkpoint; pre-training: now, "
          "to be run again); resume with --resume", file=sys.stderr, flush=True)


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


# ---- a child process of the run (ITMConfig.parallel_pretrain) --------------------------------
def stop_when_orphaned(parent: int | None = None, every: float = 1.0) -> threading.Thread:
    """Request a stop (:func:`request_stop`, as a signal does) once the process that started this one
    has ended (``parent``, default this process's parent now). A child whose parent was killed
    outright (SIGKILL: nothing could forward a signal) must not go on writing into a run folder
    that a resumed run will use. Effective inside :func:`stop_on_signal`."""
    parent = os.getppid() if parent is None else parent

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(every)
        request_stop()

    thread = threading.Thread(target=watch, name="stop-when-orphaned", daemon=True)
    thread.start()
    return thread


def wait_for_child(proc: subprocess.Popen) -> tuple[str, str]:
    """The child's (stdout, stderr) once it ends; :class:`Interrupted` as soon as a stop is requested."""
    while True:
        try:
            return proc.communicate(timeout=0.25)
        except subprocess.TimeoutExpired:       # retrying communicate() loses no output
            check_stop("the parallel pre-training")


def stop_child(proc: subprocess.Popen, grace: float = 60.0) -> None:
    """Ask the child to stop as a Ctrl-C does (SIGINT, repeated in case it arrived before the child
    installed its handler), wait for it, and kill it only if it has not ended within ``grace`` s."""
    deadline = time.monotonic() + grace
    while proc.poll() is None and time.monotonic() < deadline:
        proc.send_signal(signal.SIGINT)
        try:
            proc.communicate(timeout=1.0)
        except subprocess.TimeoutExpired:
            continue
    if proc.poll() is None:
        proc.kill()
        proc.communicate()

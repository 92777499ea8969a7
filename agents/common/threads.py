"""Torch's intra-op thread count while an algorithm trains (``n_threads`` of IMVEDQN and MADDPG).

An IMVEDQN update runs about 60 element-wise ops on tensors above ATen's grain of 32,768 elements
(the Q-network's activations are (batch, candidates, width) = (120, 10, 64), 76,800 floats), each
a few microseconds of work; SB3's DQN on the same env runs none. At more than one thread each is an
OpenMP parallel region whose start and barrier cost more than the op, and torch's default is one
thread per core, where libgomp's threads busy-wait between regions: on a machine with any other
load a barrier waits for a thread that is not running. The command line has always trained at one
thread; both algorithms now do the same by default, for the length of ``learn()`` only, and give
the caller's count back when it returns. MADDPG's ops are larger (batch 1256); on an idle machine
with free cores more threads may pay there (``n_threads=None`` or a count), which this package has
not measured. Measurements: docs/performance.md ("Torch threads").
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import torch as th

from swarm_gym.validation import check_int


def check_threads(n_threads: int | None) -> int | None:
    """``n_threads`` as an int >= 1, or None (leave torch's setting alone); ValueError otherwise."""
    return None if n_threads is None else check_int("n_threads", n_threads)


@contextmanager
def torch_threads(n_threads: int | None) -> Iterator[None]:
    """Run the block with ``torch.set_num_threads(n_threads)`` and restore the caller's count after
    it (also on an exception); None changes nothing."""
    before = th.get_num_threads()
    if n_threads is None or n_threads == before:
        yield
        return
    th.set_num_threads(n_threads)
    try:
        yield
    finally:
        th.set_num_threads(before)

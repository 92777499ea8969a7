"""Keep freed memory in the process, so that a training step's large tensors reuse warm pages.

PyTorch's CPU tensors come from the C library's ``malloc``. glibc serves blocks above its mmap
threshold with fresh ``mmap`` pages and trims the top of its heap back to the OS, so a MADDPG
update, which allocates and frees dozens of megabyte-sized (I, H, B) activations, faults its pages
in again on every update. Raising the thresholds and the heap's top pad stops that; the price is
that the process's resident memory stays at its peak (as with the jemalloc and tcmalloc allocators
that PyTorch's CPU performance guide recommends). Measurements: docs/performance.md.
"""

from __future__ import annotations

import ctypes
import ctypes.util

#: mallopt parameter numbers (glibc malloc.h)
M_TRIM_THRESHOLD, M_TOP_PAD, M_MMAP_THRESHOLD = -1, -2, -3
#: blocks up to this size come from the heap (glibc's documented maximum on 64-bit systems);
#: at 35 agents a float32 (I, 64, 1256) activation is 11 MiB
MMAP_THRESHOLD = 32 << 20
#: free memory at the heap's top is never handed back below this (the largest mallopt accepts)
TRIM_THRESHOLD = 2**31 - 1
#: the heap grows by this much beyond each request (address space; pages are touched only when used),
#: so that a new update's activations do not grow it, and fault, piece by piece
TOP_PAD = 64 << 20

_applied: bool | None = None


def retain_freed_memory() -> bool:
    """Raise glibc's mmap and trim thresholds and its top pad (``mallopt``) once per process; see the
    module docstring.

    :return: True where it applied (glibc), False elsewhere (another C library, or mallopt refused),
        where it changes nothing.
    """
    global _applied
    if _applied is None:
        _applied = _set_thresholds()
    return _applied


def _set_thresholds() -> bool:
    name = ctypes.util.find_library("c")
    if name is None:
        return False
    try:
        libc = ctypes.CDLL(name)
    except OSError:
        return False
    if not (hasattr(libc, "gnu_get_libc_version") and hasattr(libc, "mallopt")):  # glibc only
        return False
    mallopt = libc.mallopt
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    settings = ((M_MMAP_THRESHOLD, MMAP_THRESHOLD), (M_TRIM_THRESHOLD, TRIM_THRESHOLD), (M_TOP_PAD, TOP_PAD))
    results = [bool(mallopt(param, value)) for param, value in settings]  # every setting, even after a refusal
    return all(results)

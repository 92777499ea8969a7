"""Shared code of the benchmark scripts: thread settings, median timing, tables, atomic results.

Absolute times on a shared machine are noisy, so every script reports ratios against a peer or
reference measured in the same run and states the thread settings it ran with.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from swarm_gym.validation import check_int

RESULTS_DIR = Path(__file__).resolve().parent.parent / "results" / "bench"


def set_threads(n: int = 1) -> None:
    """Pin torch (and the BLAS pools through the environment, for child processes) to ``n`` threads."""
    check_int("threads", n)
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ.setdefault(var, str(n))
    try:
        import torch
    except ImportError:
        return
    torch.set_num_threads(n)


def thread_settings() -> dict[str, str]:
    """The thread settings in force: torch.get_num_threads(), numba's thread count and layer, OMP."""
    out: dict[str, str] = {"cpu_count": str(os.cpu_count())}
    try:
        import torch
        out["torch"] = torch.__version__
        out["torch.get_num_threads()"] = str(torch.get_num_threads())
    except ImportError:
        out["torch"] = "not installed"
    try:
        import numba
        out["numba"] = numba.__version__
        out["numba.get_num_threads()"] = str(numba.get_num_threads())
    except ImportError:
        out["numba"] = "not installed"
    out["OMP_NUM_THREADS"] = os.environ.get("OMP_NUM_THREADS", "unset")
    return out


def _module_name(script: str) -> str:
    """``-m bench.NAME`` for a benchmark run as a module, else the script's file name."""
    path = Path(script)
    return f"-m bench.{path.stem}" if path.parent.name == "bench" else path.name


def environment_lines(title: str, argv: Sequence[str] | None = None) -> list[str]:
    """Markdown header lines: what ran, when, on which interpreter, with which thread settings."""
    argv = sys.argv if argv is None else argv
    lines = [f"# {title}", "",
             f"- command: `python {' '.join([_module_name(argv[0]), *argv[1:]])}`",
             f"- date: {time.strftime('%Y-%m-%d %H:%M:%S %Z')}",
             f"- python {platform.python_version()}, numpy {np.__version__}, {platform.machine()}"]
    lines += [f"- {k}: {v}" for k, v in thread_settings().items()]
    try:
        load = os.getloadavg()
        lines.append(f"- load average at start: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    except OSError:
        pass
    return lines


@dataclass
class Timing:
    """Median and spread of a per-call time, in seconds."""

    median: float
    low: float
    high: float
    calls: int

    @property
    def rate(self) -> float:
        """Calls per second at the median."""
        return 1.0 / self.median if self.median > 0 else float("inf")


def time_per_call(fn: Callable[[], object], *, min_time: float = 0.5, repeats: int = 5,
                  warmup: int = 1, max_calls: int = 1_000_000, self_timed: bool = False) -> Timing:
    """Median seconds per call of ``fn`` over ``repeats`` batches of calls.

    Each batch runs ``fn`` until ``min_time`` seconds have passed. With ``self_timed`` ``fn``
    returns the seconds that count (when it also does untimed work such as a policy or a reset);
    otherwise the wall time of the call counts.

    :param fn: the call to time.
    :param min_time: seconds per batch.
    :param repeats: batches; the median batch is reported, with the fastest and slowest.
    :param warmup: untimed calls first (JIT compilation, caches).
    :param max_calls: most calls in one batch.
    :param self_timed: ``fn`` returns its own timed seconds.
    """
    if min_time <= 0 or repeats < 1:
        raise ValueError(f"min_time must be > 0 and repeats >= 1, got {min_time}, {repeats}")
    for _ in range(warmup):
        fn()
    per_call, total_calls = [], 0
    for _ in range(repeats):
        counted, calls, start = 0.0, 0, time.perf_counter()
        while calls < max_calls:
            t0 = time.perf_counter()
            r = fn()
            counted += float(r) if self_timed else time.perf_counter() - t0
            calls += 1
            if time.perf_counter() - start >= min_time:
                break
        per_call.append(counted / calls)
        total_calls += calls
    arr = np.asarray(per_call)
    return Timing(float(np.median(arr)), float(arr.min()), float(arr.max()), total_calls)


def time_interleaved(cases: dict[object, tuple[Callable[[], object], bool]], *, min_time: float = 0.5,
                     repeats: int = 5, warmup: int = 1,
                     progress: Callable[[object, int], None] | None = None) -> dict[object, Timing]:
    """:func:`time_per_call` for several cases, round-robin: round r times one batch of every case,
    so a change of machine load during the run falls on all cases alike.

    :param cases: key -> (fn, self_timed).
    :param progress: called with (key, round) after each batch.
    """
    if min_time <= 0 or repeats < 1:
        raise ValueError(f"min_time must be > 0 and repeats >= 1, got {min_time}, {repeats}")
    per_call: dict[object, list[float]] = {k: [] for k in cases}
    calls: dict[object, int] = dict.fromkeys(cases, 0)
    for fn, _ in cases.values():
        for _ in range(warmup):
            fn()
    for r in range(repeats):
        for key, (fn, self_timed) in cases.items():
            t = time_per_call(fn, min_time=min_time, repeats=1, warmup=0, self_timed=self_timed)
            per_call[key].append(t.median)
            calls[key] += t.calls
            if progress is not None:
                progress(key, r)
    out = {}
    for key, vals in per_call.items():
        arr = np.asarray(vals)
        out[key] = Timing(float(np.median(arr)), float(arr.min()), float(arr.max()), calls[key])
    return out


def fmt_rate(x: float | None) -> str:
    """A rate with thousands separators, or '-' when missing."""
    if x is None or not np.isfinite(x):
        return "-"
    return f"{x:,.0f}" if x >= 100 else f"{x:,.1f}"


def fmt_ratio(x: float | None) -> str:
    if x is None or not np.isfinite(x):
        return "-"
    return f"{x:,.0f}x" if x >= 100 else f"{x:,.1f}x"


def markdown_table(headers: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    """A GitHub markdown table; every row must have one cell per header."""
    for r in rows:
        if len(r) != len(headers):
            raise ValueError(f"table row has {len(r)} cells, headers have {len(headers)}: {r!r}")
    cells = [[str(h) for h in headers]] + [[str(c) for c in r] for r in rows]
    widths = [max(len(row[k]) for row in cells) for k in range(len(headers))]
    line = lambda row: "| " + " | ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)) + " |"  # noqa: E731
    sep = "| " + " | ".join("-" * w for w in widths) + " |"
    return "\n".join([line(cells[0]), sep] + [line(r) for r in cells[1:]])


def write_atomic(path: str | os.PathLike[str], text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file and ``os.replace``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def write_result(name: str, text: str, out: str | os.PathLike[str] | None = None) -> Path:
    """Write a benchmark's markdown to ``out`` (default ``results/bench/<name>.md``), atomically."""
    return write_atomic(RESULTS_DIR / f"{name}.md" if out is None else out, text)


def learning_parser(doc: str, out: bool = True) -> argparse.ArgumentParser:
    """The arguments that the learning measurements share (``bench.learning``, ``ablations``,
    ``seed_swap``, ``upper_clone``): ``--seeds``, ``--scenario``, ``--instances``, ``--root`` (the run
    folders) and, with ``out``, ``--out`` (the reports)."""
    p = argparse.ArgumentParser(description=doc.splitlines()[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--scenario", default="V10")
    p.add_argument("--instances", type=int, default=200, help="fixed evaluation instances")
    p.add_argument("--root", default="runs/learning", help="folder of the runs")
    if out:
        p.add_argument("--out", default="results/learning", help="folder of the reports")
    return p

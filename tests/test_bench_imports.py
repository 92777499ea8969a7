"""Every benchmark module imports: a module the suite never runs must not rot silently."""

from __future__ import annotations

import importlib
from pathlib import Path

import pytest

BENCH = sorted(p.stem for p in (Path(__file__).resolve().parents[1] / "bench").glob("*.py") if p.stem != "__init__")
#: the peers that only the ``bench`` extra installs (the benchmarks compare against them)
PEERS = {"mpe2", "vmas", "pettingzoo"}


@pytest.mark.parametrize("name", BENCH)
def test_bench_module_imports(name: str) -> None:
    try:
        importlib.import_module(f"bench.{name}")
    except ModuleNotFoundError as exc:
        if (exc.name or "").split(".")[0] not in PEERS:
            raise

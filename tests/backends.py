"""The engine backends the suite runs: numba is a dependency of the package, so its backend is
always tested and a numba that fails to import fails the tests (no silent shrink of the matrix).
``SWARM_GYM_TEST_BACKENDS=numpy`` asks for the numpy reference path alone, on purpose."""

from __future__ import annotations

import os

from swarm_gym.engine import resolve_backend

TEST_BACKENDS_ENV = "SWARM_GYM_TEST_BACKENDS"


def engine_backends() -> list[str]:
    """``["numpy", "numba"]``, or ``["numpy"]`` when the environment variable asks for it."""
    if os.environ.get(TEST_BACKENDS_ENV) == "numpy":
        return ["numpy"]
    resolve_backend("numba")              # raises ValueError with numba's import error
    return ["numpy", "numba"]


def numba_expected() -> bool:
    return engine_backends() != ["numpy"]

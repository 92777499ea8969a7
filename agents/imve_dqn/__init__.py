"""Deprecated alias of :mod:`agents.upper`, kept for one release (models saved before the move
pickled classes under ``agents.imve_dqn.*``; they still load)."""

import sys

from agents.upper import *  # noqa: F403
from agents.upper import __all__, buffers, imve_dqn, policies  # noqa: F401

for _name in ("buffers", "imve_dqn", "policies"):
    sys.modules[f"{__name__}.{_name}"] = sys.modules[f"agents.upper.{_name}"]

"""Deprecated alias of :mod:`agents.lower`, kept for one release (models saved before the move
pickled classes under ``agents.maddpg.*``; they still load)."""

import sys

from agents.lower import *  # noqa: F403
from agents.lower import __all__, buffers, maddpg, policies, pretrain  # noqa: F401

for _name in ("buffers", "maddpg", "policies", "pretrain"):
    sys.modules[f"{__name__}.{_name}"] = sys.modules[f"agents.lower.{_name}"]

"""Lean inference: the trained networks' forward passes in numpy (and numba) for fast decisions."""

from agents.inference.forward import lean_lower, lean_upper, lean_vhat

__all__ = ["lean_lower", "lean_upper", "lean_vhat"]

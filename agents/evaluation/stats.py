"""The statistics of the evaluation tables: 95% Wilson intervals of win rates, mean +- s.e."""

from __future__ import annotations

import math

import numpy as np

from swarm_gym.stats import Z95, wilson_interval

__all__ = ["Z95", "mean_sem", "wilson_interval"]

def mean_sem(x: np.ndarray) -> tuple[float, float]:
    """Mean and standard error of the mean (0 for a single value)."""
    a = np.asarray(x, dtype=np.float64).reshape(-1)
    if a.size == 0:
        raise ValueError("mean_sem of an empty array")
    if not np.all(np.isfinite(a)):
        raise ValueError("mean_sem: values contain NaN or inf")
    sem = float(a.std(ddof=1) / math.sqrt(a.size)) if a.size > 1 and np.ptp(a) > 0 else 0.0
    return float(a.mean()), sem


def paired_difference(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Mean and standard error of ``a - b`` over paired instances (both (n,), n >= 2)."""
    d = np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)
    if d.ndim != 1 or d.size < 2:
        raise ValueError(f"paired arrays must have shape (n,) with n >= 2, got {d.shape}")
    return float(d.mean()), float(d.std(ddof=1) / np.sqrt(d.size))

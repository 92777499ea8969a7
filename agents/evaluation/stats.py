"""The statistics of the evaluation tables: 95% Wilson intervals of win rates, mean +- s.e."""

from __future__ import annotations

import math

import numpy as np

from swarm_gym.stats import Z95, wilson_interval

__all__ = ["Z95", "mean_sem", "paired_difference", "paired_win_difference", "wilson_interval"]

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


def paired_win_difference(ours: np.ndarray, theirs: np.ndarray) -> tuple[float, float, float]:
    """W.R. of ``ours`` minus W.R. of ``theirs`` in points, paired by (training seed, instance), with
    its normal 95% interval: ``(mean, lo, hi)``.

    :param ours: (S, n) 1 where the policy trained with seed s won instance k (0 otherwise).
    :param theirs: (S, n) likewise, seed by seed, or (n,) for a policy that does not train (a
        scripted one plays each instance once; it is paired with every seed's game of it).
    """
    a = np.asarray(ours, dtype=np.float64)
    b = np.asarray(theirs, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] < 1 or b.shape not in (a.shape, a.shape[1:]):
        raise ValueError(f"paired wins: ours must be (S, n) and theirs (S, n) or (n,), got {a.shape} and {b.shape}")
    if a.size < 2:
        raise ValueError(f"paired wins need at least 2 games, got {a.size}")
    mean, sem = paired_difference(100.0 * a.reshape(-1), 100.0 * np.broadcast_to(b, a.shape).reshape(-1))
    return mean, mean - Z95 * sem, mean + Z95 * sem

"""The statistics of the evaluation tables: 95% Wilson intervals of win rates, mean +- s.e."""

from __future__ import annotations

import math

import numpy as np

from swarm_gym.validation import check_int

#: the 97.5% quantile of the standard normal distribution (two-sided 95% intervals)
Z95 = 1.959963984540054


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion, as fractions in [0, 1].

    ``(p + z^2 / 2n -+ z sqrt(p (1 - p) / n + z^2 / 4n^2)) / (1 + z^2 / n)`` with ``p = successes / n``.
    """
    check_int("n", n)
    if check_int("successes", successes, minimum=0) > n:
        raise ValueError(f"successes must be an integer in [0, n={n}], got {successes!r}")
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    lo = 0.0 if successes == 0 else max(0.0, centre - half)
    hi = 1.0 if successes == n else min(1.0, centre + half)
    return lo, hi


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

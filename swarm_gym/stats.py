"""Binomial intervals shared by the calibration (swarm_gym) and the evaluation tables (agents)."""

from __future__ import annotations

import math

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

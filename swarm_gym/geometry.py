"""The engine's pure functions (paper Sec. III-A): distances, the speed limit of eq. 0, the start
bands of a reset and the capture matching of rules 1-3.

They take and return arrays and keep no state, so :class:`~swarm_gym.engine.SwarmEngine`, the
observations and the scripted policies share them, and tests check each on its own.
"""

from __future__ import annotations

import numpy as np


def pairwise_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Euclidean distances between (B, N, 2) and (B, M, 2) points: (B, N, M), as
    ``sqrt(dx * dx + dy * dy)``."""
    dx = a[..., 0][:, :, None] - b[..., 0][:, None, :]
    dy = a[..., 1][:, :, None] - b[..., 1][:, None, :]
    dx *= dx
    dy *= dy
    dx += dy
    return np.sqrt(dx, out=dx)


def clip_speed(vel: np.ndarray, vmax: np.ndarray) -> np.ndarray:
    """Scale each velocity down to at most v_max (eq. 0); vel (..., N, 2), vmax (N,)."""
    vx, vy = vel[..., 0], vel[..., 1]
    speed = np.sqrt(vx * vx + vy * vy)
    factor = np.where(speed > vmax, vmax / np.maximum(speed, 1e-12), 1.0)
    return vel * factor[..., None]


def augment_matching(eligible: np.ndarray, captor: np.ndarray, target: np.ndarray) -> int:
    """Grow one world's capture matching to maximum cardinality (Kuhn's augmenting paths).

    Starting from the greedy matching, each unmatched evader in index order searches, breadth
    first with pursuers in index order, for an alternating path that ends at a free pursuer, and
    flips it: every pair matched before stays captured (possibly by another pursuer) and one more
    is added. No augmenting path from an evader now means none later (Berge), so one pass gives a
    maximum matching. Plain loops over arrays so that the compiled step runs the same function.

    :param eligible: (I, J) bool, pairs within capture range with both agents active.
    :param captor: (J,) int, matched pursuer per evader (-1: none); updated in place.
    :param target: (I,) int, matched evader per pursuer (-1: none); updated in place.
    :return: the number of pairs added.
    """
    n_i, n_j = eligible.shape
    reached_from = np.empty(n_i, dtype=np.int64)
    queue = np.empty(n_j, dtype=np.int64)
    added = 0
    for root in range(n_j):
        if captor[root] >= 0:
            continue
        for i in range(n_i):
            reached_from[i] = -1
        head, tail, free = 0, 1, -1
        queue[0] = root
        while head < tail and free < 0:
            j = queue[head]
            head += 1
            for i in range(n_i):
                if eligible[i, j] and reached_from[i] < 0:
                    reached_from[i] = j
                    if target[i] < 0:
                        free = i
                        break
                    queue[tail] = target[i]
                    tail += 1
        i = free
        while i >= 0:                               # flip the path back to the root
            j = reached_from[i]
            before = captor[j]
            captor[j] = i
            target[i] = j
            i = before
        if free >= 0:
            added += 1
    return added


def resolve_captures(dist: np.ndarray, eligible: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rules 1-3 as a maximum matching: as many evaders as possible are captured this step, each
    by one pursuer, and a pursuer captures at most one evader (rule 3).

    The nearest pairs are matched first, in rounds (each evader claims its nearest free pursuer,
    each pursuer keeps its nearest claimant; usually one round, never a loop over agents). Where
    that leaves a feasible capture out (an evader in range only of a pursuer that took another
    evader, which a third pursuer could have taken), :func:`augment_matching` completes the
    matching; it runs only in the worlds that need it.

    :param dist: (B, I, J) pursuer-evader distances.
    :param eligible: (B, I, J) bool, pairs within capture range with both agents active.
    :return: (captured (B, J) bool, captor (B, J) int, -1 where not captured).
    """
    n_b, n_i, n_j = dist.shape
    captured = np.zeros((n_b, n_j), dtype=bool)
    captor = np.full((n_b, n_j), -1, dtype=np.int64)
    if not eligible.any():
        return captured, captor
    left = eligible.copy()
    while left.any():
        dd = np.where(left, dist, np.inf)
        best_p = np.argmin(dd, axis=1)                                   # (B, J)
        has_p = np.isfinite(np.min(dd, axis=1))                          # (B, J)
        claims = (best_p[:, None, :] == np.arange(n_i)[None, :, None]) & has_p[:, None, :]
        dd2 = np.where(claims, dist, np.inf)                             # (B, I, J)
        best_e = np.argmin(dd2, axis=2)                                  # (B, I)
        wins = np.isfinite(np.min(dd2, axis=2))                          # (B, I)
        taken = np.zeros((n_b, n_j), dtype=bool)
        bb, ii = np.nonzero(wins)
        jj = best_e[bb, ii]
        taken[bb, jj] = True
        captor[bb, jj] = ii
        captured |= taken
        busy = np.zeros((n_b, n_i), dtype=bool)
        busy[bb, ii] = True
        left &= ~busy[:, :, None] & ~taken[:, None, :]
    # an uncaptured evader still in range (of a busy pursuer): try to augment that world
    for b in np.nonzero((eligible & ~captured[:, None, :]).any(axis=(1, 2)))[0]:
        target = np.full(n_i, -1, dtype=np.int64)
        jj = np.nonzero(captor[b] >= 0)[0]
        target[captor[b, jj]] = jj
        if augment_matching(eligible[b], captor[b], target):
            captured[b] = captor[b] >= 0
    return captured, captor


def spaced_band(rng: np.random.Generator, n: int, x_range: tuple[float, float], y_range: tuple[float, float],
                spacing: float, max_rounds: int = 1000) -> np.ndarray:
    """``n`` uniform points in a rectangle, no two closer than ``spacing`` (start positions).

    All points are drawn, then the later point of every too-close pair is drawn again, until none
    is left (a few rounds at the presets' densities; ScenarioConfig caps the density at 40%).

    :return: (n, 2) float64 positions.
    """
    def draw(m: int) -> np.ndarray:
        return np.stack([rng.uniform(*x_range, size=m), rng.uniform(*y_range, size=m)], axis=-1)

    pts = draw(n)
    if spacing <= 0 or n < 2:
        return pts
    for _ in range(max_rounds):
        d = pairwise_distance(pts[None], pts[None])[0]
        redo = np.triu(d < spacing, 1).any(axis=0)          # the later point of each close pair
        if not redo.any():
            return pts
        pts[redo] = draw(int(redo.sum()))
    raise RuntimeError(f"could not place {n} agents {spacing} m apart in {x_range} x {y_range}")

"""Exact and reference solvers of the static target-allocation problem (eq. 43).

Maximise ``E(x) = sum_j vmax_j * (1 - prod_{i: x_ij = 1} (1 - q_ij))`` over allocations in which
every pursuer takes exactly one (active) evader. Three solvers:

- :func:`solve_exact` — exact dynamic programme over evaders and subsets of pursuers. The
  objective is separable per evader, so with ``F_j(S)`` the best value of evaders ``1..j`` using
  the pursuer set ``S``: ``F_j(S) = max_{T subset S} F_{j-1}(S \\ T) + v_j(T)``. Every (S, T)
  pair with ``T subset S`` is enumerated once (3^I pairs) and the max over T is a vectorized
  ``np.maximum.reduceat``; cost O(J 3^I), about 0.6 M operations at V10 (10^10 allocations).
- :func:`solve_bruteforce` — plain enumeration of all J^I allocations, vectorized; tiny
  instances only, used to check :func:`solve_exact`.
- :func:`solve_greedy` / :func:`solve_random` — the references reported beside the learned
  allocation: sequential greedy on the marginal gain of eq. 43 (pursuers in index order, the
  order of SwarmAlloc-v0), and a uniformly random valid evader per pursuer.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

MAX_EXACT_PURSUERS = 14


def _check(q: np.ndarray, vmax: np.ndarray, mask: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    q = np.asarray(q, dtype=np.float64)
    vmax = np.asarray(vmax, dtype=np.float64)
    if q.ndim != 2:
        raise ValueError(f"q must have shape (I, J), got {q.shape}")
    n_i, n_j = q.shape
    if vmax.shape != (n_j,):
        raise ValueError(f"evader_vmax must have shape ({n_j},), got {vmax.shape}")
    if not (np.all(np.isfinite(q)) and np.all((q >= 0) & (q <= 1))):
        raise ValueError("q must hold finite probabilities in [0, 1]")
    if not np.all(np.isfinite(vmax)):
        raise ValueError("evader_vmax must be finite")
    m = np.ones(n_j, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    if m.shape != (n_j,):
        raise ValueError(f"mask must have shape ({n_j},), got {m.shape}")
    if not m.any():
        raise ValueError("mask must leave at least one evader to allocate")
    return q, vmax, m


def allocation_value(q: np.ndarray, evader_vmax: np.ndarray, assignment: np.ndarray) -> np.ndarray:
    """Eq. 43 for assignment vectors: ``assignment (..., I)`` int evader per pursuer -> ``(...)``.

    :param q: (I, J) capture probabilities (eq. 41).
    :param evader_vmax: (J,) evaders' maximum speeds.
    :param assignment: (..., I) evader index of each pursuer (-1: none).
    """
    q = np.asarray(q, dtype=np.float64)
    a = np.asarray(assignment)
    n_j = q.shape[1]
    onehot = (a[..., None] == np.arange(n_j)) & (a[..., None] >= 0)          # (..., I, J)
    miss = np.prod(np.where(onehot, 1.0 - q, 1.0), axis=-2)                   # (..., J)
    return np.sum((1.0 - miss) * np.asarray(evader_vmax, dtype=np.float64), axis=-1)


@lru_cache(maxsize=16)
def _subset_pairs(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All (S, T) with T a subset of S over n bits, sorted by S: (S, T, start index of each S)."""
    s_list, t_list = [], []
    for s in range(1 << n):
        # all submasks of s (including 0 and s), vectorized over the bits of s
        bits = [b for b in range(n) if s >> b & 1]
        k = len(bits)
        codes = np.arange(1 << k)
        sub = np.zeros(1 << k, dtype=np.int64)
        for pos, b in enumerate(bits):
            sub |= ((codes >> pos) & 1) << b
        s_list.append(np.full(1 << k, s, dtype=np.int64))
        t_list.append(sub)
    s_arr = np.concatenate(s_list)
    t_arr = np.concatenate(t_list)
    starts = np.flatnonzero(np.r_[True, s_arr[1:] != s_arr[:-1]])
    return s_arr, t_arr, starts


def solve_exact(q: np.ndarray, evader_vmax: np.ndarray, mask: np.ndarray | None = None) -> tuple[float, np.ndarray]:
    """Exact optimum of eq. 43 by dynamic programming over pursuer subsets (see the module docstring).

    :param q: (I, J) capture probabilities q_ij (eq. 41).
    :param evader_vmax: (J,) maximum speeds ||v||_max,j (the evaders' values).
    :param mask: optional (J,) bool of allocatable (active) evaders.
    :return: (optimal effectiveness, assignment (I,) int evader per pursuer).
    """
    q, vmax, m = _check(q, evader_vmax, mask)
    n_i, n_j = q.shape
    if n_i > MAX_EXACT_PURSUERS:
        raise ValueError(f"q has {n_i} pursuers; solve_exact handles at most {MAX_EXACT_PURSUERS}")
    n_sub = 1 << n_i
    bits = (np.arange(n_sub)[:, None] >> np.arange(n_i)[None, :]) & 1                     # (2^I, I)
    miss = np.prod(np.where(bits[:, :, None].astype(bool), 1.0 - q[None], 1.0), axis=1)   # (2^I, J)
    value = (1.0 - miss) * vmax[None]                                                     # v_j(T)
    s_arr, t_arr, starts = _subset_pairs(n_i)
    evaders = np.flatnonzero(m)
    f = np.full(n_sub, -np.inf)
    f[0] = 0.0
    choice = np.zeros((len(evaders), n_sub), dtype=np.int64)
    for k, j in enumerate(evaders):                    # a loop over evaders, vectorized over subsets
        cand = f[s_arr ^ t_arr] + value[t_arr, j]
        best = np.maximum.reduceat(cand, starts)
        # the first T reaching the max in each S's segment
        is_best = cand == np.repeat(best, np.diff(np.r_[starts, len(cand)]))
        first = np.minimum.reduceat(np.where(is_best, np.arange(len(cand)), len(cand)), starts)
        choice[k] = t_arr[first]
        f = best
    full = n_sub - 1
    assignment = np.full(n_i, -1, dtype=np.int64)
    s = full
    for k in range(len(evaders) - 1, -1, -1):
        t = choice[k, s]
        assignment[(t >> np.arange(n_i)) & 1 == 1] = evaders[k]
        s ^= t
    return float(f[full]), assignment


def solve_bruteforce(q: np.ndarray, evader_vmax: np.ndarray, mask: np.ndarray | None = None,
                     max_allocations: int = 2_000_000) -> tuple[float, np.ndarray]:
    """Exact optimum of eq. 43 by enumerating every allocation (vectorized); tiny instances only.

    :param max_allocations: refuse instances with more allocations than this.
    :return: (optimal effectiveness, assignment (I,)).
    """
    q, vmax, m = _check(q, evader_vmax, mask)
    n_i = q.shape[0]
    evaders = np.flatnonzero(m)
    total = len(evaders) ** n_i
    if total > max_allocations:
        raise ValueError(f"{total} allocations exceed max_allocations={max_allocations}")
    codes = np.arange(total)
    digits = (codes[:, None] // len(evaders) ** np.arange(n_i)[None]) % len(evaders)
    assignments = evaders[digits]
    values = allocation_value(q, vmax, assignments)
    best = int(np.argmax(values))
    return float(values[best]), assignments[best]


def solve_greedy(q: np.ndarray, evader_vmax: np.ndarray, mask: np.ndarray | None = None) -> tuple[float, np.ndarray]:
    """Sequential greedy on eq. 43: pursuers in index order, each to the evader of largest marginal
    gain ``(1 - q-bar_j) q_ij vmax_j`` (eq. 44). Ties go to the lowest index."""
    q, vmax, m = _check(q, evader_vmax, mask)
    miss = np.ones(q.shape[1])
    assignment = np.full(q.shape[0], -1, dtype=np.int64)
    for i in range(q.shape[0]):                         # sequential by definition
        gain = np.where(m, miss * q[i] * vmax, -np.inf)
        j = int(np.argmax(gain))
        assignment[i] = j
        miss[j] *= 1.0 - q[i, j]
    return float(np.sum((1.0 - miss) * vmax)), assignment


def solve_random(q: np.ndarray, evader_vmax: np.ndarray, mask: np.ndarray | None = None,
                 rng: np.random.Generator | None = None) -> tuple[float, np.ndarray]:
    """A uniformly random valid evader for every pursuer."""
    q, vmax, m = _check(q, evader_vmax, mask)
    rng = np.random.default_rng() if rng is None else rng
    assignment = rng.choice(np.flatnonzero(m), size=q.shape[0])
    return float(allocation_value(q, vmax, assignment)), assignment

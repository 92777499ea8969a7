"""The curves of the reproduction's figures, each a mean over seeds with a shaded band
(:func:`agents.reproduce.report.write_curves` draws them):

- :func:`seed_range`: the mean over seeds and the band from the lowest seed to the highest, on
  the seeds' common x (Fig. 4, the returns of Figs. 7 and 9): the band spans every seed;
- :func:`win_band`: the win rate of a trailing window of episodes, the games of every seed pooled,
  with its 95% Wilson interval (:func:`swarm_gym.stats.wilson_interval`), which stays in [0, 1]
  (Figs. 5, 7 and 9);
- :func:`binned_range`: each seed's mean y in bins of x, then the mean and range over seeds (Fig. 8:
  H at the re-allocations of an episode's steps, or of cross-training's decisions); a bin where a
  seed has no value is left out, so that every point spans every seed.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from swarm_gym.stats import wilson_interval

#: what each band shows, for the figures' Markdown
RANGE = "lowest to highest seed"
WILSON = "95% Wilson interval of the seeds' games pooled"

Curve = tuple[Sequence[float], Sequence[float]]


@dataclass(frozen=True)
class Band:
    """One curve of a figure: ``mean`` with the band ``[lo, hi]`` at every ``x``, over ``n`` seeds."""

    x: np.ndarray
    mean: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    n: int
    kind: str

    @classmethod
    def empty(cls, kind: str = RANGE) -> Band:
        z = np.zeros(0)
        return cls(z, z, z, z, 0, kind)


def _arrays(curves: Sequence[Curve]) -> list[tuple[np.ndarray, np.ndarray]]:
    return [(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)) for x, y in curves if len(x)]


def seed_range(curves: Sequence[Curve], n: int = 50) -> Band:
    """Mean, lowest and highest of the seeds' curves (x, y): at their x where all share the same
    (at most ``n``) points, else on ``n`` points over their common x range (interpolated)."""
    cs = _arrays(curves)
    if not cs:
        return Band.empty()
    if len(cs[0][0]) <= n and all(np.array_equal(c[0], cs[0][0]) for c in cs):
        grid, ys = cs[0][0], np.stack([c[1] for c in cs])
    else:
        lo, hi = max(c[0].min() for c in cs), min(c[0].max() for c in cs)
        grid = np.linspace(lo, hi, n) if hi > lo else np.array([lo])
        ys = np.stack([np.interp(grid, x, y) for x, y in cs])
    return Band(grid, ys.mean(axis=0), ys.min(axis=0), ys.max(axis=0), len(cs), RANGE)


def win_band(curves: Sequence[Curve], window: int) -> Band:
    """Win rate over the last ``window`` episodes (fewer at the start) at every episode all seeds
    reached, pooling the seeds' games, with the 95% Wilson interval of that pooled count.

    :param curves: per seed, (episode, won) with won 0 or 1 for each episode.
    :raises ValueError: a win that is neither 0 nor 1.
    """
    cs = _arrays(curves)
    if not cs:
        return Band.empty(WILSON)
    if window < 1:
        raise ValueError(f"window must be >= 1, got {window}")
    for _, won in cs:
        if not np.all((won == 0) | (won == 1)):
            raise ValueError("win_band: every episode's win must be 0 or 1")
    episodes = np.array(sorted(set.intersection(*(set(x.tolist()) for x, _ in cs))))
    wins, games = np.zeros(len(episodes), dtype=np.int64), np.zeros(len(episodes), dtype=np.int64)
    for x, won in cs:
        order = np.argsort(x, kind="stable")
        x, cum = x[order], np.concatenate([[0], np.cumsum(won[order])]).astype(np.int64)
        first, last = np.searchsorted(x, episodes - window, "right"), np.searchsorted(x, episodes, "right")
        wins += cum[last] - cum[first]
        games += last - first
    lo, hi = np.array([wilson_interval(int(k), int(m)) for k, m in zip(wins, games, strict=True)]).reshape(-1, 2).T
    return Band(episodes.astype(np.float64), wins / games, lo, hi, len(cs), WILSON)


def binned_range(curves: Sequence[Curve], bins: int = 50) -> Band:
    """Per seed the mean y of its points in each of ``bins`` equal bins of the seeds' common x
    range, then mean and range over seeds at the bins' centres (bins that a seed left empty dropped)."""
    cs = _arrays(curves)
    if not cs:
        return Band.empty()
    lo, hi = max(c[0].min() for c in cs), min(c[0].max() for c in cs)
    if hi <= lo:                                    # one common point at most
        at = [y[x == lo] for x, y in cs]
        if hi < lo or not all(v.size for v in at):
            return Band.empty()
        return seed_range([([lo], [v.mean()]) for v in at])
    edges = np.linspace(lo, hi, bins + 1)
    means = np.full((len(cs), bins), np.nan)
    for s, (x, y) in enumerate(cs):
        keep = (x >= lo) & (x <= hi)
        b = np.clip(np.searchsorted(edges, x[keep], "right") - 1, 0, bins - 1)
        total, count = np.bincount(b, y[keep], bins), np.bincount(b, minlength=bins)
        means[s, count > 0] = total[count > 0] / count[count > 0]
    full = ~np.isnan(means).any(axis=0)
    m = means[:, full]
    return Band((edges[:-1] + edges[1:])[full] / 2, m.mean(axis=0), m.min(axis=0), m.max(axis=0), len(cs), RANGE)

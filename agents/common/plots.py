"""Training plots: the learning curves of Fig. 4, the cross-training curve and H over time (Fig. 8).

Every writer is atomic (temp file + ``os.replace``) and draws with matplotlib's Agg backend.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from swarm_gym.io import atomic_write, atomic_write_text


def write_csv(path: str | Path, header: Sequence[str], rows: Iterable[Sequence[Any]]) -> Path:
    """Write a CSV file with a header row, atomically."""
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(header)
    w.writerows(rows)
    return atomic_write_text(path, buf.getvalue())


def trailing_mean_std(values: np.ndarray, window: int) -> tuple[np.ndarray, np.ndarray]:
    """Mean and std of the last ``window`` values at every index (fewer at the start)."""
    v = np.asarray(values, dtype=np.float64)
    mean = np.array([v[max(0, k - window + 1): k + 1].mean() for k in range(v.size)])
    std = np.array([v[max(0, k - window + 1): k + 1].std() for k in range(v.size)])
    return mean, std


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: str | Path, dpi: int = 120) -> Path:
    plt = _pyplot()
    try:
        return atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=dpi))
    finally:
        plt.close(fig)


def save_learning_curve(path: str | Path, values: Sequence[float], window: int, ylabel: str, title: str) -> Path:
    """A pre-training learning curve (Fig. 4): the value of every episode, faded, and the trailing
    mean +- std of the last ``window`` episodes; PNG."""
    plt = _pyplot()
    v = np.asarray(values, dtype=np.float64)
    fig, ax = plt.subplots(figsize=(6, 3.5))
    if v.size:
        w = max(1, min(window, v.size))
        mean, std = trailing_mean_std(v, w)
        ep = np.arange(1, v.size + 1)
        ax.plot(ep, v, alpha=0.3, color="tab:blue", label="episode")
        ax.plot(ep, mean, color="tab:blue", label=f"mean of last {w}")
        ax.fill_between(ep, mean - std, mean + std, color="tab:blue", alpha=0.2)
        ax.legend()
    ax.set_xlabel("episode")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    fig.tight_layout()
    return _save(fig, path)


def save_h_over_time(path: str | Path, h_history: Sequence[Sequence[float]], fixed_h: int, scenario: str) -> Path:
    """The interaction step H of every option against the upper layer's step (the paper's Fig. 8);
    a flat line at ``fixed_h`` when H never changed."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 3.2))
    if len(h_history):
        hist = np.asarray(h_history, dtype=np.float64)
        ax.plot(hist[:, 0], hist[:, 1], ".", ms=3, alpha=0.5, label="H per option")
        k = max(1, len(hist) // 20)
        csum = np.concatenate([[0.0], np.cumsum(hist[:, 1])])
        lo = np.maximum(np.arange(len(hist)) - k + 1, 0)
        trailing = (csum[1:] - csum[lo]) / (np.arange(len(hist)) - lo + 1)      # no edge artefacts
        ax.plot(hist[:, 0], trailing, label=f"trailing mean of {k}")
    else:
        ax.axhline(fixed_h, label=f"fixed H = {fixed_h}")
    ax.legend()
    ax.set_xlabel("upper-layer step")
    ax.set_ylabel("interaction step H")
    ax.set_title(f"H during cross-training ({scenario})")
    fig.tight_layout()
    return _save(fig, path)


def save_cross_curve(path: str | Path, curve: Sequence[Sequence[float]], scenario: str) -> Path:
    """Cross-training: the return (eq. 22 summed) of every episode and the running win rate."""
    plt = _pyplot()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9, 3.2))
    if len(curve):
        c = np.asarray([row[:4] for row in curve], dtype=np.float64)
        a1.plot(c[:, 0], c[:, 2], "o-", ms=3)
        wins = np.cumsum(c[:, 3]) / np.arange(1, len(c) + 1)
        a2.plot(c[:, 0], 100 * wins, "o-", ms=3)
    a1.set_xlabel("cross-training episode")
    a1.set_ylabel("episode return (eq. 22 summed)")
    a2.set_xlabel("cross-training episode")
    a2.set_ylabel("running win rate (%)")
    fig.suptitle(f"Cross-training on {scenario}")
    fig.tight_layout()
    return _save(fig, path)


def save_win_return_curve(path: str | Path, steps: Sequence[float], seconds: Sequence[float],
                          win_rate: Sequence[float], returns: Sequence[float], title: str) -> Path:
    """A training curve of episode win rate and return (one point per rollout, NaN where no episode
    ended) against environment steps (left) and wall seconds (right); PNG."""
    plt = _pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(9, 5.5), sharey="row")
    x_axes = ((np.asarray(steps, dtype=np.float64), "world steps"),
              (np.asarray(seconds, dtype=np.float64), "wall seconds"))
    for row, (values, label) in enumerate(((100 * np.asarray(win_rate, dtype=np.float64), "episode win rate (%)"),
                                           (np.asarray(returns, dtype=np.float64), "episode return"))):
        ok = np.isfinite(values)
        for col, (x, xlabel) in enumerate(x_axes):
            ax = axes[row, col]
            if ok.any():
                mean, _ = trailing_mean_std(values[ok], max(1, ok.sum() // 20))
                ax.plot(x[ok], values[ok], alpha=0.3, color="tab:blue")
                ax.plot(x[ok], mean, color="tab:blue")
            ax.set_xlabel(xlabel)
            if col == 0:
                ax.set_ylabel(label)
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)

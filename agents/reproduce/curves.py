"""The learning-curve figures: pre-training (Fig. 4), cross-training against the baselines (Fig. 5),
adaptive against fixed H (Fig. 7), H over time (Fig. 8) and the ITM ablations (Fig. 9). Every
curve is the mean over seeds with a shaded band (:mod:`agents.reproduce.bands`): a win rate's is
the 95% Wilson interval of the seeds' games in its trailing window, which stays in [0, 1];
the others' run from the lowest seed to the highest.

``--quick`` trains on V10 only; the full run on V10 / V15 / V20.
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import numpy as np

from agents.common.plots import trailing_mean_std
from agents.reproduce.bands import Band, binned_range, seed_range, win_band
from agents.reproduce.common import ITM_PLAYERS, Context
from agents.reproduce.report import write_curves, write_table
from agents.reproduce.tasks import LEARNERS


def _sizes(ctx: Context) -> list[str]:
    return ctx.pick(["V10"] if ctx.budget.quick else ["V10", "V15", "V20"])


def _read(path: Path) -> list[dict[str, str]]:
    if not path.exists():
        return []
    with path.open() as f:
        return list(csv.DictReader(f))


def _column(rows: list[dict[str, str]], x: str, y: str, window: int = 1) -> tuple[np.ndarray, np.ndarray]:
    xs = np.array([float(r[x]) for r in rows])
    ys = np.array([float(r[y]) for r in rows])
    if window > 1 and ys.size:
        ys = trailing_mean_std(ys, window)[0]
    return xs, ys


#: the trailing episodes of a cross-training curve (Figs. 5, 7, 9)
CROSS_WINDOW = 10


def _cross_curves(trained: dict[tuple[str, str, int], dict[str, Any]], sc: str, ab: str, y: str = "win",
                  window: int = CROSS_WINDOW) -> Band:
    """The cross-training curve of ``ab`` on ``sc`` over seeds: the win rate of the last ``window``
    episodes with its Wilson band (``y="win"``), else the trailing mean of ``y`` with the seeds' range."""
    curves = [_column(_read(Path(r["run"]) / "cross_curve.csv"), "episode", y, 1 if y == "win" else window)
              for (s, a, _), r in trained.items() if s == sc and a == ab]
    return win_band(curves, window) if y == "win" else seed_range(curves)


#: the pre-training curve of each layer: (file, x, y, trailing window, x label, y label), the first
#: file a run has (phase 1 writes ``learning_curve.csv`` on eq. 4, ``imitation.csv`` by imitation)
PRETRAINING = {
    "upper": (("learning_curve.csv", "episode", "return", 10, "pre-training episode", "allocation return (eq. 4)"),
              ("imitation.csv", "iteration", "win_rate", 1, "imitation (DAgger) iteration",
               "W.R. of the iteration's games")),
    "lower": (("learning_curve.csv", "episode", "episode_return", 1, "pre-training episode",
               "path reward (eq. 13, sum)"),),
}


def fig4(ctx: Context) -> list[Path]:
    """Pre-training curves of both layers (the paper's Fig. 4a, 4b), the range over seeds shaded.
    An upper layer pre-trained by imitation (:mod:`agents.itm.imitation`) has no eq. 4 returns:
    its panel shows the W.R. of each DAgger iteration's games instead, and says so."""
    sizes = _sizes(ctx)
    trained = ctx.train(sizes)
    paths = []
    for layer, sources in PRETRAINING.items():
        series, labels = {}, set()
        for sc in sizes:
            curves = []
            for (s, _, _), r in trained.items():
                for file, x, y, window, xlabel, ylabel in sources:
                    if s == sc and (rows := _read(Path(r["run"]) / f"{layer}_pretrain" / file)):
                        curves.append(_column(rows, x, y, window))
                        labels.add((xlabel, ylabel))
                        break
            series[sc] = seed_range(curves)
        if len(labels) > 1:
            raise ValueError(f"fig4: the {layer} pre-trainings of these runs differ in kind ({sorted(labels)})")
        xlabel, ylabel = labels.pop() if labels else sources[0][4:]
        paths += write_curves(ctx.out, f"fig4_{layer}", series, xlabel, ylabel, f"Fig. 4: {layer}-layer pre-training")
    return [*paths, ctx.finish()]


def fig5(ctx: Context) -> list[Path]:
    """Cross-training win rate (last 10 episodes, the seeds' games pooled, 95% Wilson band) of
    UQ-HRL and HRL/IMVE against the W.R. of the baselines on the same size (dashed levels)."""
    paths = []
    for sc in _sizes(ctx):
        trained = ctx.train([sc], ablations=("none", "noIMVE"), learners=tuple(LEARNERS))
        evals = ctx.evaluate(ctx.learned_evals({k: v for k, v in trained.items() if k[1] in LEARNERS}, [sc])
                             + ctx.scripted_evals([sc], ("expert_system", "game_theory", "heuristic")))
        levels: dict[str, list[float]] = {}
        for e in evals:
            levels.setdefault(e["summary"]["policy"], []).append(e["summary"]["wr"] / 100.0)
        series = {ITM_PLAYERS[ab]: _cross_curves(trained, sc, ab) for ab in ("none", "noIMVE")}
        paths += write_curves(ctx.out, f"fig5_{sc}", series, "cross-training episode", "win rate",
                              f"Fig. 5: cross-training on {sc} against the baselines' W.R.",
                              {k + " W.R.": float(np.mean(v)) for k, v in levels.items()})
    return [*paths, ctx.finish()]


def _ablation_figure(ctx: Context, name: str, ablations: tuple[str, ...], title: str) -> list[Path]:
    paths = []
    rows = []
    for sc in _sizes(ctx):
        trained = ctx.train([sc], ablations=ablations)
        for y, label in (("win", "win rate"), ("return", "episode return (eq. 22)")):
            series = {ITM_PLAYERS[ab]: _cross_curves(trained, sc, ab, y) for ab in ablations}
            paths += write_curves(ctx.out, f"{name}_{sc}_{y}", series, "cross-training episode", label,
                                  f"{title} on {sc}")
        rows += [e["summary"] for e in ctx.evaluate(ctx.learned_evals(trained, [sc]))]
    paths += write_table(ctx.out, f"{name}_eval", rows, _sizes(ctx), f"{title}: the trained models evaluated")
    return [*paths, ctx.finish()]


def fig7(ctx: Context) -> list[Path]:
    """Adaptive H (eq. 21) against fixed H = 13 / 16 / 19."""
    return _ablation_figure(ctx, "fig7", ("none", "H13", "H16", "H19"), "Fig. 7: adaptive and fixed H")


def fig9(ctx: Context) -> list[Path]:
    """The ITM ablations: without the upper, the lower or both pre-trainings."""
    return _ablation_figure(ctx, "fig9", ("none", "ITM/UL", "ITM/LL", "ITM/UL&LL"), "Fig. 9: ITM ablations")


def fig8(ctx: Context) -> list[Path]:
    """H against the step of the episode, as the paper's Fig. 8 plots it (every re-allocation of the
    trained UQ-HRL on the evaluation's instance set, each seed's mean H in bins of steps), and H
    across cross-training (``h_history.csv`` of each run, in bins of upper decisions); the range
    over seeds shaded."""
    paths = []
    for sc in _sizes(ctx):
        trained = ctx.train([sc])
        within = []
        for e in ctx.evaluate(ctx.learned_evals(trained, [sc], record_h=True)):
            trace = np.array(e.get("h_trace") or [], dtype=np.float64).reshape(-1, 3)    # (world, step, H)
            within.append((trace[:, 1], trace[:, 2]))
        paths += write_curves(ctx.out, f"fig8_{sc}_episode", {sc: binned_range(within)}, "step of the episode",
                              "H (mean over re-allocations)", f"Fig. 8: H against the step of the episode on {sc}")
        across = [_column(_read(Path(r["run"]) / "h_history.csv"), "upper_timestep", "H") for r in trained.values()]
        paths += write_curves(ctx.out, f"fig8_{sc}_training", {sc: binned_range(across)},
                              "upper decision (cross-training)", "H (mean over decisions)",
                              f"Fig. 8: H during cross-training on {sc}")
    return [*paths, ctx.finish()]

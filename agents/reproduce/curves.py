"""The learning-curve figures: pre-training (Fig. 4), cross-training against the baselines (Fig. 5),
adaptive against fixed H (Fig. 7), H over time (Fig. 8) and the ITM ablations (Fig. 9). Every
curve is the mean over seeds with a shaded +- one standard deviation.

``--quick`` trains on V10 only; the full run on V10 / V15 / V20.
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import numpy as np

from agents.common.plots import trailing_mean_std
from agents.reproduce.common import ITM_PLAYERS, Context
from agents.reproduce.report import write_curves, write_table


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


def _cross_curves(trained: dict[tuple[str, str, int], dict[str, Any]], sc: str, ab: str, y: str = "win",
                  window: int = 10) -> list[tuple[np.ndarray, np.ndarray]]:
    return [_column(_read(Path(r["run"]) / "cross_curve.csv"), "episode", y, window)
            for (s, a, _), r in trained.items() if s == sc and a == ab]


def fig4(ctx: Context) -> list[Path]:
    """Pre-training curves of both layers (the paper's Fig. 4a, 4b)."""
    sizes = _sizes(ctx)
    trained = ctx.train(sizes)
    paths = []
    for layer, col, ylabel in (("upper", "return", "allocation return (eq. 4)"),
                               ("lower", "episode_return", "path reward (eq. 13, sum)")):
        series = {}
        for sc in sizes:
            curves = []
            for (s, _, _), r in trained.items():
                rows = _read(Path(r["run"]) / f"{layer}_pretrain" / "learning_curve.csv")
                if s == sc and rows:
                    curves.append(_column(rows, "episode", col if col in rows[0] else list(rows[0])[1],
                                          window=10 if layer == "upper" else 1))
            series[sc] = curves
        paths += write_curves(ctx.out, f"fig4_{layer}", series, "pre-training episode", ylabel,
                              f"Fig. 4: {layer}-layer pre-training")
    return [*paths, ctx.finish()]


def fig5(ctx: Context) -> list[Path]:
    """Cross-training win rate (trailing mean of 10 episodes) of UQ-HRL and HRL/IMVE against the
    W.R. of the baselines on the same size (dashed levels)."""
    paths = []
    for sc in _sizes(ctx):
        trained = ctx.train([sc], ablations=("none", "noIMVE"), e2e=True)
        evals = ctx.evaluate(ctx.learned_evals({k: v for k, v in trained.items() if k[1] == "e2e"}, [sc])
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
    """H across cross-training (``h_history.csv`` of each run) and against the step within an
    evaluation episode (every re-allocation of the trained UQ-HRL on the instance set)."""
    paths = []
    for sc in _sizes(ctx):
        trained = ctx.train([sc])
        across = [_column(_read(Path(r["run"]) / "h_history.csv"), "upper_timestep", "H") for r in trained.values()]
        paths += write_curves(ctx.out, f"fig8_{sc}_training", {sc: across}, "upper decision (cross-training)", "H",
                              f"Fig. 8: H during cross-training on {sc}")
        within = []
        for e in ctx.evaluate(ctx.learned_evals(trained, [sc], record_h=True)):
            trace = np.array(e.get("h_trace") or [], dtype=np.float64).reshape(-1, 3)
            steps = np.unique(trace[:, 1]) if trace.size else np.zeros(0)
            within.append((steps, np.array([trace[trace[:, 1] == t, 2].mean() for t in steps])))
        paths += write_curves(ctx.out, f"fig8_{sc}_episode", {sc: within}, "step within the episode",
                              "H (mean over instances)", f"Fig. 8: H within an episode on {sc}")
    return [*paths, ctx.finish()]

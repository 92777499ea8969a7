"""Fig. 6 (an episode of the trained UQ-HRL, in snapshots) and Fig. 10 (train size x test size,
4 and 8 obstacles, as W.R. heat maps)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from agents.common import plots
from agents.evaluation.figures import episode_steps, trajectory_figure
from agents.reproduce.common import Context
from agents.reproduce.eval_jobs import trained_hrl
from agents.reproduce.report import aggregate, write_table
from swarm_gym import render
from swarm_gym.constants import EVAL_SEED
from swarm_gym.io import atomic_write_text


def fig6(ctx: Context) -> list[Path]:
    """Four snapshots of one V10 episode (instance 0 of the evaluation set) of UQ-HRL trained with
    the first seed."""
    trained = ctx.train(["V10"], ablations=("none",))
    run = trained[("V10", "none", ctx.seeds[0])]["run"]
    policy = trained_hrl(run)
    history = [render.snapshot(engine, 0, alloc)
               for engine, alloc in episode_steps(policy, ctx.budget.scenario("V10"), EVAL_SEED)]
    png = trajectory_figure(history, ctx.out / "fig6.png", panels=4,
                            title=f"Fig. 6: UQ-HRL (seed {ctx.seeds[0]}) on V10, instance seed {EVAL_SEED}")
    last = history[-1]
    where = Path(run).relative_to(ctx.jobs_root) if Path(run).is_relative_to(ctx.jobs_root) else Path(run).name
    text = (f"# Fig. 6\n\nUQ-HRL trained with seed {ctx.seeds[0]} (job folder `{where}`), V10 instance seed "
            f"{EVAL_SEED}: outcome "
            f"{int(last['outcome']):+d} at step {int(last['t'])}, captured {int(np.sum(last['e_captured']))}, "
            f"arrived {int(np.sum(last['e_arrived']))}, collisions {int(last['collisions'])}.\n")
    csv_path = plots.write_csv(ctx.out / "fig6.csv", ["t", "outcome", "captured", "arrived", "collisions"],
                               [[int(h["t"]), int(h["outcome"]), int(np.sum(h["e_captured"])),
                                 int(np.sum(h["e_arrived"])), int(h["collisions"])] for h in history])
    md = atomic_write_text(ctx.out / "fig6.md", text)
    return [png, csv_path, md, ctx.finish()]


def fig10(ctx: Context) -> list[Path]:
    """UQ-HRL trained on each training size, tested on every test size with 4 and 8 obstacles."""
    train = ctx.pick(["V10"] if ctx.budget.quick else ["V10", "V15", "V20"])
    tests = ["V10", "V15"] if ctx.budget.quick else ["V10", "V15", "V20", "V25", "V30", "V35"]
    trained = ctx.train(train)
    paths: list[Path] = []
    plt = plots._pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 0.9 * len(train) + 2), squeeze=False)
    for k, suffix in enumerate(("", "-O8")):
        cols = [t + suffix for t in tests]
        grid = np.full((len(train), len(cols)), np.nan)
        rows = []
        for i, sc in enumerate(train):
            sub = {key: v for key, v in trained.items() if key[0] == sc}
            res = [e["summary"] for e in ctx.evaluate(ctx.learned_evals(sub, cols))]
            for r in res:
                r = dict(r, policy=f"uq_hrl trained on {sc}")
                rows.append(r)
            for r in aggregate(rows):
                if r["policy"] == f"uq_hrl trained on {sc}":
                    grid[i, cols.index(r["scenario"])] = r["wr"]
        paths += write_table(ctx.out, f"fig10_{'O8' if suffix else 'O4'}", rows, cols,
                             f"Fig. 10: train size x test size, {8 if suffix else 4} obstacles")
        ax = axes[0, k]
        im = ax.imshow(grid, vmin=0, vmax=100, cmap="viridis", aspect="auto")
        ax.set_xticks(range(len(cols)), cols, rotation=30, ha="right")
        ax.set_yticks(range(len(train)), train)
        ax.set_xlabel("test")
        ax.set_ylabel("train")
        ax.set_title(f"W.R. (%), {8 if suffix else 4} obstacles")
        for (a, b), v in np.ndenumerate(grid):
            ax.text(b, a, "-" if np.isnan(v) else f"{v:.0f}", ha="center", va="center", color="w")
        fig.colorbar(im, ax=ax)
    paths.append(plots._save(fig, ctx.out / "fig10.png"))
    return [*paths, ctx.finish()]

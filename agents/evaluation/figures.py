"""The paper's figures of an episode: the trajectory figure of Fig. 6 and episode GIFs.

- :func:`trajectory_figure` draws an episode in the style of Fig. 6: panels over successive time
  windows with pursuers (blue), evaders (red), moving obstacles (grey) and their paths, the target,
  capture radii, allocation lines, numbered agents and captured / arrived markers.
- :func:`write_gif` writes frames (from :func:`swarm_gym.render.render_frame`) as an animated GIF
  (Pillow), atomically; :func:`write_mp4` as an H.264 MP4 (the ffmpeg of ``imageio-ffmpeg``).

Histories are lists of :func:`swarm_gym.render.snapshot` dicts; :func:`episode_steps` plays the
episode they are taken from.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib import patheffects
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Rectangle

from swarm_gym.io import atomic_write
from swarm_gym.render import (
    ARENA_BG,
    EVADER,
    EVADER_LIGHT,
    OBSTACLE,
    PURSUER,
    PURSUER_LIGHT,
    TARGET,
    one_world,
    outcome_word,
    polylines,
)
from swarm_gym.scenario import ScenarioConfig


def episode_steps(policy: Any, config: ScenarioConfig, seed: int) -> Iterator[tuple[Any, np.ndarray]]:
    """Play one episode of ``policy`` (``reset(engine)``, ``step(engine) -> (velocities,
    allocation)``) on instance ``seed`` in a one-world engine; yield ``(engine, allocation)`` after
    the reset and after every step, the allocation being the one the pursuers followed."""
    from swarm_gym.engine import ONGOING, SwarmEngine

    engine = SwarmEngine(config, n_worlds=1)
    engine.seed([seed])
    engine.reset()
    policy.reset(engine)
    vel, alloc = policy.step(engine)
    yield engine, alloc
    while engine.outcome[0] == ONGOING:
        engine.step(vel)
        yield engine, alloc
        if engine.outcome[0] == ONGOING:
            vel, alloc = policy.step(engine)


def _window_bounds(n: int, panels: int | Sequence[int]) -> list[tuple[int, int]]:
    """Index windows [a, b] of the history for each panel."""
    if isinstance(panels, int | np.integer) and not isinstance(panels, bool):
        if panels < 1:
            raise ValueError(f"panels must be >= 1, got {panels}")
        k = int(min(panels, max(1, n - 1)))
        edges = np.linspace(0, n - 1, k + 1).round().astype(int)
    else:
        edges = np.asarray(sorted(set(int(x) for x in panels)), dtype=int)
        if edges.size < 2 or edges[0] < 0 or edges[-1] > n - 1:
            raise ValueError(f"panel edges must be >= 2 indices in [0, {n - 1}], got {panels!r}")
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:], strict=True)]


def _draw_panel(ax: Any, hist: list[dict[str, Any]], a: int, b: int, label_agents: bool = True) -> None:
    last = hist[b]
    hx, hy = np.asarray(last["half_extent"], dtype=np.float64)
    ax.add_patch(Rectangle((-hx, -hy), 2 * hx, 2 * hy, facecolor=ARENA_BG, edgecolor="black", lw=1.0, zorder=0))
    tgt = np.asarray(last["target"], dtype=np.float64)
    ax.add_patch(Circle(tuple(tgt), last["target_radius"], facecolor=TARGET, alpha=0.18, edgecolor=TARGET, lw=1.2,
                        zorder=1))
    ax.plot(*tgt, marker="*", color=TARGET, ms=12, zorder=2)
    ax.annotate("target", tgt, xytext=(0, -14), textcoords="offset points", ha="center", fontsize=8, color=TARGET)
    track = {k: np.stack([np.asarray(h[k]) for h in hist[: b + 1]]) for k in ("p_pos", "e_pos", "o_pos")}
    # earlier path faded, this window's path bold
    for key, light, dark, ls in (("p_pos", PURSUER_LIGHT, PURSUER, "-"), ("e_pos", EVADER_LIGHT, EVADER, "-"),
                                 ("o_pos", "#d0d0d0", OBSTACLE, "--")):
        tr = track[key]
        if tr.shape[1] == 0:
            continue
        if a > 0:
            ax.add_collection(LineCollection(polylines(tr[: a + 1]), colors=light, linewidths=0.8, linestyles=ls,
                                             zorder=2))
        ax.add_collection(LineCollection(polylines(tr[a: b + 1]), colors=dark, linewidths=1.2 if ls == "-" else 0.9,
                                         linestyles=ls, alpha=0.85, zorder=3))
    p, e, o = np.asarray(last["p_pos"]), np.asarray(last["e_pos"]), np.asarray(last["o_pos"])
    pa, ea = np.asarray(last["p_active"], dtype=bool), np.asarray(last["e_active"], dtype=bool)
    capt, arr = np.asarray(last["e_captured"], dtype=bool), np.asarray(last["e_arrived"], dtype=bool)
    for c in o:
        ax.add_patch(Circle(tuple(c), last["obstacle_radius"], facecolor=OBSTACLE, edgecolor="#4d4d4d", lw=0.8,
                            zorder=4))
    rho = np.asarray(last["capture_radius"], dtype=np.float64)
    for i in np.nonzero(pa)[0]:
        ax.add_patch(Circle(tuple(p[i]), rho[i], facecolor=PURSUER, alpha=0.10, edgecolor=PURSUER, lw=0.7, zorder=4))
    alloc = np.asarray(last["allocation"])
    has = (alloc >= 0) & pa
    has &= ea[np.maximum(alloc, 0)]
    if has.any():
        segs = np.stack([p[has], e[np.maximum(alloc, 0)][has]], axis=1)
        ax.add_collection(LineCollection(segs, colors=PURSUER, linewidths=0.8, linestyles=":", alpha=0.9, zorder=4))
    ax.scatter(p[pa, 0], p[pa, 1], s=30, c=PURSUER, marker="o", edgecolors="white", linewidths=0.5, zorder=6)
    ax.scatter(p[~pa, 0], p[~pa, 1], s=30, facecolors="none", edgecolors=PURSUER, marker="o", linewidths=1.0,
               zorder=6)
    ax.scatter(e[ea, 0], e[ea, 1], s=36, c=EVADER, marker="^", edgecolors="white", linewidths=0.5, zorder=6)
    ax.scatter(e[capt, 0], e[capt, 1], s=44, c="black", marker="x", linewidths=1.5, zorder=7)
    ax.scatter(e[arr, 0], e[arr, 1], s=36, facecolors="none", edgecolors=EVADER, marker="s", linewidths=1.2, zorder=7)
    if label_agents:
        fs = 6.5 if max(len(pa), len(ea)) > 15 else 8
        halo = [patheffects.withStroke(linewidth=2.2, foreground="white")]
        for i in range(len(p)):
            ax.annotate(str(i), p[i], xytext=(3, 3), textcoords="offset points", fontsize=fs, color=PURSUER,
                        alpha=1.0 if pa[i] else 0.6, zorder=8, path_effects=halo, fontweight="bold")
        for j in range(len(e)):
            ax.annotate(str(j), e[j], xytext=(3, -9), textcoords="offset points", fontsize=fs, color=EVADER,
                        alpha=1.0 if ea[j] else 0.6, zorder=8, path_effects=halo, fontweight="bold")
    t0, t1 = int(hist[a]["t"]), int(last["t"])
    ax.set_title(f"steps {t0}-{t1}:  captured {int(capt.sum())}, arrived {int(arr.sum())}", fontsize=10)
    pad = 0.6
    ax.set_xlim(-hx - pad, hx + pad)
    ax.set_ylim(-hy - pad, hy + pad)
    ax.set_aspect("equal", adjustable="box")
    ax.tick_params(labelsize=7)


def _legend_handles() -> list[Line2D]:
    return [
        Line2D([], [], color=PURSUER, marker="o", ls="-", lw=1.2, ms=6, label="pursuer (number, path)"),
        Line2D([], [], color=PURSUER, marker="o", ls="none", ms=11, alpha=0.3, label="capture radius"),
        Line2D([], [], color=PURSUER, ls=":", lw=1.0, label="allocation"),
        Line2D([], [], color=EVADER, marker="^", ls="-", lw=1.2, ms=6, label="evader (number, path)"),
        Line2D([], [], color="black", marker="x", ls="none", ms=7, mew=1.5, label="captured evader"),
        Line2D([], [], color=EVADER, marker="s", ls="none", ms=6, mfc="none", label="arrived evader"),
        Line2D([], [], color=PURSUER, marker="o", ls="none", ms=6, mfc="none", label="frozen pursuer"),
        Line2D([], [], color=OBSTACLE, marker="o", ls="--", lw=0.9, ms=8, label="moving obstacle (path)"),
        Line2D([], [], color=TARGET, marker="*", ls="none", ms=11, label="evaders' target"),
    ]


def trajectory_figure(history: Sequence[Mapping[str, Any]], path: str | os.PathLike,
                      allocations: Sequence[np.ndarray | None] | None = None, config: ScenarioConfig | None = None,
                      panels: int | Sequence[int] = 4, title: str | None = None, world: int = 0,
                      dpi: int = 130) -> Path:
    """Draw an episode in the style of the paper's Fig. 6 and save it as PNG (atomically).

    Each panel covers one time window: paths before the window faded, within it bold; agents,
    capture radii and allocation lines at the window's end.

    :param history: snapshots of one world, from :func:`snapshot` (or ``engine.state_dict()``
        entries, with ``world`` and ``config``).
    :param path: output file (.png).
    :param allocations: optional allocation per entry, overriding the entries' ``"allocation"``.
    :param config: scenario, needed when the entries lack the geometry keys.
    :param panels: number of equal windows, or a list of history indices as window edges.
    :param title: figure title; by default the scenario and the outcome.
    :return: the path written.
    """
    if len(history) < 1:
        raise ValueError("history must hold at least one snapshot")
    if allocations is not None and len(allocations) != len(history):
        raise ValueError(f"allocations must have one entry per snapshot ({len(history)}), got {len(allocations)}")
    hist = []
    for k, h in enumerate(history):
        h = dict(h)
        if allocations is not None:
            h["allocation"] = allocations[k]
        hist.append(one_world(h, world, config))
    if len(hist) == 1:
        hist = hist * 2
    windows = _window_bounds(len(hist), panels)
    hx, hy = np.asarray(hist[-1]["half_extent"], dtype=np.float64)
    n_cols = 1 if len(windows) == 1 else 2
    n_rows = -(-len(windows) // n_cols)
    panel_w = 7.0
    panel_h = panel_w * (hy / hx) + 0.45
    fig = Figure(figsize=(panel_w * n_cols, panel_h * n_rows + 0.75), dpi=dpi, facecolor="white", layout="compressed")
    FigureCanvasAgg(fig)
    axes = fig.subplots(n_rows, n_cols, squeeze=False)
    for ax, (a, b) in zip(axes.flat, windows, strict=False):
        _draw_panel(ax, hist, a, b)
    for ax in list(axes.flat)[len(windows):]:
        ax.set_axis_off()
    last = hist[-1]
    if title is None:
        name = last.get("scenario", "")
        n_j = len(last["e_active"])
        title = (f"{name}: {outcome_word(last['outcome'])} at step {int(last['t'])} - captured "
                 f"{int(np.sum(last['e_captured']))}/{n_j}, arrived {int(np.sum(last['e_arrived']))}/{n_j}, "
                 f"collisions {int(last['collisions'])}")
    fig.suptitle(title, fontsize=12)
    fig.legend(handles=_legend_handles(), loc="outside lower center", ncol=5, fontsize=8.5, frameon=False)
    return atomic_write(path, lambda tmp: fig.savefig(tmp, format="png"))


# --------------------------------------------------------------------------------------------
def check_frames(frames: Sequence[np.ndarray], fps: float) -> None:
    """:raises ValueError: no frames, a frame that is not (H, W, 3) uint8 of the first's shape, or a bad fps."""
    if len(frames) == 0:
        raise ValueError("frames must not be empty")
    if not (isinstance(fps, int | float) and np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a positive number, got {fps!r}")
    first = np.asarray(frames[0])
    for k, f in enumerate(frames):
        f = np.asarray(f)
        if f.ndim != 3 or f.shape[2] != 3 or f.dtype != np.uint8 or f.shape != first.shape:
            raise ValueError(f"frames[{k}] must be (H, W, 3) uint8 of shape {first.shape}, got {f.shape} {f.dtype}")


def write_mp4(frames: Sequence[np.ndarray], path: str | os.PathLike, fps: float = 10.0) -> Path:
    """Write RGB frames (H, W, 3) uint8 as an H.264 MP4 (yuv420p, playable everywhere), atomically.

    Odd frame sizes are padded by one black row / column (yuv420p needs even sizes). Needs the
    ``imageio-ffmpeg`` package (its wheel ships an ffmpeg binary).
    """
    check_frames(frames, fps)
    try:
        import imageio_ffmpeg
    except ImportError as exc:
        raise ValueError("MP4 needs imageio-ffmpeg (pip install imageio-ffmpeg); .gif works without it") from exc
    h, w = np.asarray(frames[0]).shape[:2]
    pad = ((0, h % 2), (0, w % 2), (0, 0))

    def write(tmp: str) -> None:
        writer = imageio_ffmpeg.write_frames(tmp, (w + w % 2, h + h % 2), fps=float(fps), codec="libx264",
                                             pix_fmt_in="rgb24", pix_fmt_out="yuv420p", macro_block_size=1,
                                             ffmpeg_log_level="error", output_params=["-movflags", "+faststart"])
        writer.send(None)
        try:
            for f in frames:
                writer.send(np.ascontiguousarray(np.pad(np.asarray(f), pad)))
        finally:
            writer.close()

    return atomic_write(path, write)


def write_gif(frames: Sequence[np.ndarray], path: str | os.PathLike, fps: float = 10.0) -> Path:
    """Write RGB frames (H, W, 3) uint8 as a looping animated GIF, atomically (temp file + os.replace).

    :param fps: frames per second (GIF delays are whole hundredths of a second, so 1000 / fps is rounded
        to 10 ms).
    """
    check_frames(frames, fps)
    from PIL import Image

    images = [Image.fromarray(np.asarray(f)) for f in frames]
    # one palette for the whole animation, from a mosaic of up to 8 frames spread over it (fast and
    # flicker-free; frames of a rendered episode share a few dozen colours)
    picks = np.unique(np.linspace(0, len(frames) - 1, min(8, len(frames))).round().astype(int))
    mosaic = Image.fromarray(np.concatenate([np.asarray(frames[k]) for k in picks], axis=0))
    palette = mosaic.quantize(colors=255, method=Image.Quantize.FASTOCTREE)
    images = [im.quantize(palette=palette, dither=Image.Dither.NONE) for im in images]
    return atomic_write(path, lambda tmp: images[0].save(
        tmp, format="GIF", save_all=True, append_images=images[1:], duration=10 * max(1, round(100 / fps)),
        loop=0, optimize=False))

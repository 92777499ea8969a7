"""Rendering: RGB frames, the trajectory figure of the paper's Fig. 6, and episode GIFs.

- :func:`render_frame` draws one world of a :class:`~swarm_gym.engine.SwarmEngine` into an
  ``(H, W, 3)`` uint8 array with matplotlib's Agg canvas (``render_mode="rgb_array"``). The
  figure and its artists are built once per (scenario layout, size) and only updated afterwards.
- :class:`HumanViewer` shows frames in an interactive matplotlib window (``render_mode="human"``).
- :func:`trajectory_figure` draws an episode in the style of Fig. 6: panels over successive time
  windows with pursuers (blue), evaders (red), moving obstacles (grey) and their paths, the target,
  capture radii, allocation lines, numbered agents and captured / arrived markers.
- :func:`write_gif` writes frames as an animated GIF (Pillow), atomically.

Histories are lists of :func:`snapshot` dicts (one world's state arrays, as in
``SwarmEngine.state_dict()``, plus the scenario's geometry and the current allocation).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib import patheffects
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import EllipseCollection, LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Rectangle

from swarm_gym.engine import EVADERS_WIN, PURSUERS_WIN, SwarmEngine
from swarm_gym.io import atomic_write
from swarm_gym.scenario import ScenarioConfig

PURSUER = "#1f5fbf"
PURSUER_LIGHT = "#9dbbe8"
EVADER = "#d62728"
EVADER_LIGHT = "#f0a3a3"
OBSTACLE = "#7f7f7f"
TARGET = "#2ca02c"
ARENA_BG = "#fbfbf7"
STATE_KEYS = ("p_pos", "p_vel", "e_pos", "e_vel", "o_pos", "o_vel", "p_active", "e_active",
              "e_captured", "e_arrived", "captured_by", "t", "outcome", "collisions")
_GEOMETRY_KEYS = ("capture_radius", "half_extent", "target", "target_radius", "agent_radius", "obstacle_radius")


# --------------------------------------------------------------------------------------------
# snapshots
def geometry(config: ScenarioConfig) -> dict[str, Any]:
    """The scenario constants a drawing needs."""
    return {
        "capture_radius": config.capture_radii,
        "half_extent": np.array(config.half_extent, dtype=np.float64),
        "target": np.array(config.target, dtype=np.float64),
        "target_radius": float(config.target_radius),
        "agent_radius": float(config.agent_radius),
        "obstacle_radius": float(config.obstacle_radius),
        "scenario": config.name,
    }


def _allocation_vector(allocation: np.ndarray | None, n_pursuers: int, world: int) -> np.ndarray:
    """An allocation as (I,) int (-1: none) from (I,) / (B, I) ints or (I, J) / (B, I, J) bools."""
    if allocation is None:
        return np.full(n_pursuers, -1, dtype=np.int64)
    a = np.asarray(allocation)
    if a.dtype == bool:
        if a.ndim == 3:
            a = a[world]
        if a.ndim != 2 or a.shape[0] != n_pursuers:
            raise ValueError(f"boolean allocation must have shape (I, J) or (B, I, J) with I={n_pursuers}, "
                             f"got {np.shape(allocation)}")
        return np.where(a.any(axis=1), np.argmax(a, axis=1), -1).astype(np.int64)
    if a.ndim == 2:
        a = a[world]
    if a.shape != (n_pursuers,) or not np.issubdtype(a.dtype, np.integer):
        raise ValueError(f"allocation must be an int array of shape (I,) or (B, I) with I={n_pursuers}, "
                         f"got shape {np.shape(allocation)} dtype {a.dtype}")
    return a.astype(np.int64)


def snapshot(engine: SwarmEngine, world: int = 0, allocation: np.ndarray | None = None) -> dict[str, Any]:
    """One world's state (copies of ``engine.state_dict()`` entries at ``world``), the scenario's
    geometry and the allocation (I,) int (-1: none)."""
    if not 0 <= world < engine.n_worlds:
        raise ValueError(f"world must lie in [0, {engine.n_worlds}), got {world}")
    snap: dict[str, Any] = {k: np.array(getattr(engine, k)[world]) for k in STATE_KEYS}
    snap.update(geometry(engine.config))
    snap["allocation"] = _allocation_vector(allocation, engine.n_pursuers, world)
    return snap


def _one_world(snap: Mapping[str, Any], world: int, config: ScenarioConfig | None) -> dict[str, Any]:
    """A history entry as one world's snapshot (accepts batched state_dict() entries)."""
    missing = [k for k in ("p_pos", "e_pos", "p_active", "e_active") if k not in snap]
    if missing:
        raise ValueError(f"history entries need keys {missing}")
    out = dict(snap)
    if np.ndim(snap["p_pos"]) == 3:
        for k in STATE_KEYS:
            if k in snap:
                out[k] = np.asarray(snap[k])[world]
        if "allocation" in snap and snap["allocation"] is not None:
            out["allocation"] = _allocation_vector(snap["allocation"], out["p_pos"].shape[0], world)
    n_i, n_j = out["p_pos"].shape[0], out["e_pos"].shape[0]
    if config is not None:
        for k, v in geometry(config).items():
            out.setdefault(k, v)
    absent = [k for k in _GEOMETRY_KEYS if k not in out]
    if absent:
        raise ValueError(f"history entries lack {absent}: pass config= or record with render.snapshot()")
    out.setdefault("o_pos", np.zeros((0, 2)))
    out.setdefault("e_captured", np.zeros(n_j, dtype=bool))
    out.setdefault("e_arrived", np.zeros(n_j, dtype=bool))
    out.setdefault("t", 0)
    out.setdefault("outcome", 0)
    out.setdefault("collisions", 0)
    out["allocation"] = _allocation_vector(out.get("allocation"), n_i, 0)
    return out


def trails_from_history(history: Sequence[Mapping[str, Any]], last: int | None = None) -> dict[str, np.ndarray]:
    """Trails for :func:`render_frame` from a list of one-world snapshots: ``{"p_pos": (T, I, 2),
    "e_pos": (T, J, 2), "o_pos": (T, K, 2)}`` of the last ``last`` entries (all by default)."""
    hist = history if last is None else history[-last:]
    if not hist:
        return {}
    return {k: np.stack([np.asarray(h[k]) for h in hist]) for k in ("p_pos", "e_pos", "o_pos") if k in hist[0]}


def _polylines(track: np.ndarray) -> list[np.ndarray]:
    """(T, N, 2) positions to N polylines (T, 2)."""
    return [track[:, n] for n in range(track.shape[1])] if track.ndim == 3 and track.shape[0] > 1 else []


def _pixel_size(size: Sequence[int]) -> tuple[int, int]:
    if (len(size) != 2 or any(isinstance(s, bool) or not isinstance(s, int | np.integer) for s in size)
            or min(size) < 16):
        raise ValueError(f"size must be (width, height) integers >= 16, got {size!r}")
    return int(size[0]), int(size[1])


# --------------------------------------------------------------------------------------------
# frames
class FrameRenderer:
    """A reusable Agg figure for one scenario layout; :meth:`draw` updates its artists only.

    :param geom: :func:`geometry` of the scenario.
    :param n_pursuers: I.
    :param n_evaders: J.
    :param n_obstacles: K.
    :param size: (width, height) in pixels.
    """

    def __init__(self, geom: Mapping[str, Any], n_pursuers: int, n_evaders: int, n_obstacles: int,
                 size: tuple[int, int] = (640, 360), dpi: int = 100) -> None:
        w, h = _pixel_size(size)
        self.size = (w, h)
        self.fig = Figure(figsize=(w / dpi, h / dpi), dpi=dpi, facecolor="white")
        self.canvas = FigureCanvasAgg(self.fig)
        ax = self.fig.add_axes((0.01, 0.01, 0.98, 0.98))
        self.ax = ax
        hx, hy = np.asarray(geom["half_extent"], dtype=np.float64)
        pad = 0.5
        ax.set_xlim(-hx - pad, hx + pad)
        ax.set_ylim(-hy - pad, hy + pad)
        ax.set_aspect("equal", adjustable="box")
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_facecolor("white")
        ax.add_patch(Rectangle((-hx, -hy), 2 * hx, 2 * hy, facecolor=ARENA_BG, edgecolor="black", lw=1.0, zorder=0))
        tgt = np.asarray(geom["target"], dtype=np.float64)
        ax.add_patch(Circle(tuple(tgt), geom["target_radius"], facecolor=TARGET, alpha=0.18, edgecolor=TARGET,
                            lw=1.2, zorder=1))
        ax.plot(*tgt, marker="*", color=TARGET, ms=9, zorder=2)
        fs = 6 if max(n_pursuers, n_evaders) > 15 else 7
        tr = ax.transData
        self.trail_p = LineCollection([], colors=PURSUER_LIGHT, linewidths=0.9, zorder=2)
        self.trail_e = LineCollection([], colors=EVADER_LIGHT, linewidths=0.9, zorder=2)
        self.trail_o = LineCollection([], colors="#c8c8c8", linewidths=0.8, linestyles="--", zorder=2)
        for lc in (self.trail_p, self.trail_e, self.trail_o):
            ax.add_collection(lc)
        d_o = 2 * geom["obstacle_radius"]
        self.obstacles = EllipseCollection(np.full(n_obstacles, d_o), np.full(n_obstacles, d_o), np.zeros(n_obstacles),
                                           units="xy", offsets=np.zeros((n_obstacles, 2)), offset_transform=tr,
                                           facecolors=OBSTACLE, edgecolors="#4d4d4d", linewidths=0.8, zorder=3)
        ax.add_collection(self.obstacles)
        self.rho = np.asarray(geom["capture_radius"], dtype=np.float64)
        self.radii = EllipseCollection(2 * self.rho, 2 * self.rho, np.zeros(n_pursuers), units="xy",
                                       offsets=np.zeros((n_pursuers, 2)), offset_transform=tr, facecolors="none",
                                       edgecolors=PURSUER, linewidths=0.6, alpha=0.55, zorder=3)
        ax.add_collection(self.radii)
        self.alloc_lines = LineCollection([], colors=PURSUER, linewidths=0.7, linestyles=":", alpha=0.8, zorder=3)
        ax.add_collection(self.alloc_lines)
        empty = np.zeros((0, 2))
        self.p_live = ax.scatter(empty[:, 0], empty[:, 1], s=22, c=PURSUER, marker="o", edgecolors="white",
                                 linewidths=0.4, zorder=5)
        self.p_done = ax.scatter(empty[:, 0], empty[:, 1], s=18, facecolors="none", edgecolors=PURSUER,
                                 marker="o", linewidths=0.9, zorder=5)
        self.e_live = ax.scatter(empty[:, 0], empty[:, 1], s=26, c=EVADER, marker="^", edgecolors="white",
                                 linewidths=0.4, zorder=5)
        self.e_capt = ax.scatter(empty[:, 0], empty[:, 1], s=28, c="black", marker="x", linewidths=1.2, zorder=6)
        self.e_arr = ax.scatter(empty[:, 0], empty[:, 1], s=26, facecolors="none", edgecolors=EVADER, marker="s",
                                linewidths=1.0, zorder=6)
        # agent numbers are drawn onto the finished frame with Pillow: matplotlib text is most of a frame's cost
        self.font_px = max(8, round(fs * dpi / 72 * 1.25))
        self.font = _label_font(self.font_px)
        self.status_font = _label_font(max(9, round(8 * dpi / 72 * 1.2)))

    def draw(self, snap: Mapping[str, Any], trails: Mapping[str, np.ndarray] | None = None) -> np.ndarray:
        """Update the artists from a one-world snapshot and return the frame (H, W, 3) uint8."""
        p, e = np.asarray(snap["p_pos"]), np.asarray(snap["e_pos"])
        pa, ea = np.asarray(snap["p_active"], dtype=bool), np.asarray(snap["e_active"], dtype=bool)
        capt = np.asarray(snap["e_captured"], dtype=bool)
        arr = np.asarray(snap["e_arrived"], dtype=bool)
        o = np.asarray(snap.get("o_pos", np.zeros((0, 2))))
        alloc = np.asarray(snap["allocation"])
        self.p_live.set_offsets(p[pa])
        self.p_done.set_offsets(p[~pa])
        self.e_live.set_offsets(e[ea])
        self.e_capt.set_offsets(e[capt])
        self.e_arr.set_offsets(e[arr])
        if o.shape[0]:
            self.obstacles.set_offsets(o)
        self.radii.set_offsets(p)
        d = np.where(pa, 2 * self.rho, 0.0)
        self.radii.set_widths(d)
        self.radii.set_heights(d)
        has = (alloc >= 0) & pa
        if has.any():
            tgt = e[np.maximum(alloc, 0)]
            has &= ea[np.maximum(alloc, 0)]
            self.alloc_lines.set_segments(np.stack([p[has], tgt[has]], axis=1))
        else:
            self.alloc_lines.set_segments([])
        trails = trails or {}
        self.trail_p.set_segments(_polylines(np.asarray(trails["p_pos"])) if "p_pos" in trails else [])
        self.trail_e.set_segments(_polylines(np.asarray(trails["e_pos"])) if "e_pos" in trails else [])
        self.trail_o.set_segments(_polylines(np.asarray(trails["o_pos"])) if "o_pos" in trails else [])
        self.canvas.draw()
        frame = np.ascontiguousarray(np.asarray(self.canvas.buffer_rgba())[..., :3])
        return self._label(frame, p, e, pa, ea, _status_line(snap))

    def _label(self, frame: np.ndarray, p: np.ndarray, e: np.ndarray, pa: np.ndarray, ea: np.ndarray,
               status: str) -> np.ndarray:
        """Number the agents (pursuers above right, evaders below right) and write the status line."""
        from PIL import Image, ImageDraw

        h = frame.shape[0]
        img = Image.fromarray(frame)
        draw = ImageDraw.Draw(img)
        to_px = self.ax.transData.transform
        teams = ((p, pa, PURSUER, PURSUER_LIGHT, -1.15), (e, ea, EVADER, EVADER_LIGHT, 0.1))
        for pos, active, color, faded, dy in teams:
            if len(pos) == 0:
                continue
            for n, (x, y) in enumerate(to_px(pos)):
                fill = color if active[n] else faded
                draw.text((x + 4, h - y + dy * self.font_px), str(n), fill=fill, font=self.font)
        x0, y0 = self.ax.transAxes.transform((0.0, 1.0))
        corner = (max(4.0, x0 + 8), max(3.0, h - y0 + 8))
        if draw.textlength(status, font=self.status_font) > frame.shape[1] - 2 * x0 - 16:
            corner = (4.0, 3.0)                      # a narrow (density-scaled) arena: the frame's corner
        box = draw.textbbox(corner, status, font=self.status_font)
        draw.rectangle((box[0] - 2, box[1] - 2, box[2] + 2, box[3] + 2), fill=(255, 255, 255))
        draw.text(corner, status, fill=(0, 0, 0), font=self.status_font)
        return np.asarray(img)


def _label_font(px: int) -> Any:
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=px)
    except (TypeError, ImportError, OSError):            # Pillow without FreeType: its bitmap font
        return ImageFont.load_default()


def _outcome_word(outcome: int) -> str:
    return {PURSUERS_WIN: "pursuers win", EVADERS_WIN: "evaders win"}.get(int(outcome), "ongoing")


def _status_line(snap: Mapping[str, Any]) -> str:
    n_c = int(np.sum(snap["e_captured"]))
    n_a = int(np.sum(snap["e_arrived"]))
    n_j = len(snap["e_active"])
    return (f"t = {int(snap['t'])}   captured {n_c}/{n_j}   arrived {n_a}/{n_j}   "
            f"collisions {int(snap['collisions'])}   {_outcome_word(snap['outcome'])}")


_RENDERERS: dict[tuple, FrameRenderer] = {}
_MAX_RENDERERS = 8


def _renderer_for(snap: Mapping[str, Any], size: tuple[int, int]) -> FrameRenderer:
    key = (len(snap["p_active"]), len(snap["e_active"]), np.shape(snap["o_pos"])[0],
           tuple(np.round(np.asarray(snap["half_extent"], dtype=float), 6)),
           tuple(np.round(np.asarray(snap["target"], dtype=float), 6)), float(snap["target_radius"]),
           tuple(np.round(np.asarray(snap["capture_radius"], dtype=float), 6)), float(snap["obstacle_radius"]),
           tuple(size))
    r = _RENDERERS.get(key)
    if r is None:
        if len(_RENDERERS) >= _MAX_RENDERERS:
            _RENDERERS.pop(next(iter(_RENDERERS)))
        r = FrameRenderer(snap, key[0], key[1], key[2], size)
        _RENDERERS[key] = r
    return r


def render_frame(engine: SwarmEngine, world: int = 0, allocation: np.ndarray | None = None,
                 trails: Mapping[str, np.ndarray] | None = None, size: tuple[int, int] = (640, 360)) -> np.ndarray:
    """One world of the engine as an RGB image (``render_mode="rgb_array"``).

    :param world: which of the B worlds.
    :param allocation: (I,) or (B, I) int evader per pursuer (-1: none), or an (I, J) / (B, I, J)
        bool allocation matrix; drawn as dotted lines.
    :param trails: optional ``{"p_pos": (T, I, 2), "e_pos": (T, J, 2), "o_pos": (T, K, 2)}`` recent
        positions of this world (see :func:`trails_from_history`).
    :param size: (width, height) in pixels.
    :return: (height, width, 3) uint8.
    """
    size = _pixel_size(size)
    snap = snapshot(engine, world, allocation)
    return _renderer_for(snap, size).draw(snap, trails)


def render_snapshot(snap: Mapping[str, Any], trails: Mapping[str, np.ndarray] | None = None,
                    size: tuple[int, int] = (640, 360), config: ScenarioConfig | None = None) -> np.ndarray:
    """:func:`render_frame` for a recorded snapshot (one world)."""
    size = _pixel_size(size)
    one = _one_world(snap, 0, config)
    return _renderer_for(one, size).draw(one, trails)


class HumanViewer:
    """An interactive matplotlib window showing frames (``render_mode="human"``).

    Uses pyplot (and whatever interactive backend is configured); only created on demand.
    """

    def __init__(self, title: str = "swarm-hrl") -> None:
        import matplotlib.pyplot as plt

        self._plt = plt
        self.title = title
        self.fig = None
        self.image = None

    def show(self, frame: np.ndarray, pause: float = 0.001) -> None:
        """Display an (H, W, 3) uint8 frame, creating the window on the first call."""
        frame = np.asarray(frame)
        if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
            raise ValueError(f"frame must be (H, W, 3) uint8, got {frame.shape} {frame.dtype}")
        plt = self._plt
        if self.fig is None or not plt.fignum_exists(self.fig.number):
            h, w = frame.shape[:2]
            self.fig = plt.figure(self.title, figsize=(w / 100, h / 100), dpi=100)
            ax = self.fig.add_axes((0, 0, 1, 1))
            ax.set_axis_off()
            self.image = ax.imshow(frame)
            plt.show(block=False)
        else:
            self.image.set_data(frame)
        self.fig.canvas.draw_idle()
        self.fig.canvas.flush_events()
        if plt.get_backend().lower() != "agg":
            plt.pause(pause)

    def close(self) -> None:
        if self.fig is not None:
            self._plt.close(self.fig)
            self.fig = None
            self.image = None


_HUMAN: HumanViewer | None = None


def render_human(engine: SwarmEngine, world: int = 0, allocation: np.ndarray | None = None,
                 trails: Mapping[str, np.ndarray] | None = None, size: tuple[int, int] = (960, 540)) -> None:
    """``render_mode="human"``: show :func:`render_frame` in the module's interactive window."""
    global _HUMAN
    if _HUMAN is None:
        _HUMAN = HumanViewer()
    _HUMAN.show(render_frame(engine, world, allocation, trails, size))


def close_human() -> None:
    """Close the window of :func:`render_human` (no-op when none is open)."""
    global _HUMAN
    if _HUMAN is not None:
        _HUMAN.close()
        _HUMAN = None


# --------------------------------------------------------------------------------------------
# the trajectory figure (Fig. 6)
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
            ax.add_collection(LineCollection(_polylines(tr[: a + 1]), colors=light, linewidths=0.8, linestyles=ls,
                                             zorder=2))
        ax.add_collection(LineCollection(_polylines(tr[a: b + 1]), colors=dark, linewidths=1.2 if ls == "-" else 0.9,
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
        hist.append(_one_world(h, world, config))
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
        title = (f"{name}: {_outcome_word(last['outcome'])} at step {int(last['t'])} - captured "
                 f"{int(np.sum(last['e_captured']))}/{n_j}, arrived {int(np.sum(last['e_arrived']))}/{n_j}, "
                 f"collisions {int(last['collisions'])}")
    fig.suptitle(title, fontsize=12)
    fig.legend(handles=_legend_handles(), loc="outside lower center", ncol=5, fontsize=8.5, frameon=False)
    return atomic_write(path, lambda tmp: fig.savefig(tmp, format="png"))


# --------------------------------------------------------------------------------------------
def write_gif(frames: Sequence[np.ndarray], path: str | os.PathLike, fps: float = 10.0) -> Path:
    """Write RGB frames (H, W, 3) uint8 as a looping animated GIF, atomically (temp file + os.replace).

    :param fps: frames per second (GIF delays are whole hundredths of a second, so 1000 / fps is rounded
        to 10 ms).
    """
    if len(frames) == 0:
        raise ValueError("frames must not be empty")
    if not (isinstance(fps, int | float) and np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a positive number, got {fps!r}")
    first = np.asarray(frames[0])
    for k, f in enumerate(frames):
        f = np.asarray(f)
        if f.ndim != 3 or f.shape[2] != 3 or f.dtype != np.uint8 or f.shape != first.shape:
            raise ValueError(f"frames[{k}] must be (H, W, 3) uint8 of shape {first.shape}, got {f.shape} {f.dtype}")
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

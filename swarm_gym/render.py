"""Rendering for Gymnasium's ``render_mode``: RGB frames and an interactive window.

- :func:`render_frame` draws one world of a :class:`~swarm_gym.engine.SwarmEngine` into an
  ``(H, W, 3)`` uint8 array with matplotlib's Agg canvas (``render_mode="rgb_array"``). The
  figure and its artists are built once per (scenario layout, size) and only updated afterwards.
- :class:`HumanViewer` shows frames in an interactive matplotlib window (``render_mode="human"``).

The paper's trajectory figure (Fig. 6) and episode GIFs, drawn from the same snapshots, are in
``agents.evaluation.figures``.

Histories are lists of :func:`snapshot` dicts (one world's state arrays, as in
``SwarmEngine.state_dict()``, plus the scenario's geometry and the current allocation).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import EllipseCollection, LineCollection
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Rectangle

from swarm_gym.engine import EVADERS_WIN, PURSUERS_WIN, SwarmEngine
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


def one_world(snap: Mapping[str, Any], world: int, config: ScenarioConfig | None) -> dict[str, Any]:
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


def polylines(track: np.ndarray) -> list[np.ndarray]:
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
        self.trail_p.set_segments(polylines(np.asarray(trails["p_pos"])) if "p_pos" in trails else [])
        self.trail_e.set_segments(polylines(np.asarray(trails["e_pos"])) if "e_pos" in trails else [])
        self.trail_o.set_segments(polylines(np.asarray(trails["o_pos"])) if "o_pos" in trails else [])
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


def outcome_word(outcome: int) -> str:
    return {PURSUERS_WIN: "pursuers win", EVADERS_WIN: "evaders win"}.get(int(outcome), "ongoing")


def _status_line(snap: Mapping[str, Any]) -> str:
    n_c = int(np.sum(snap["e_captured"]))
    n_a = int(np.sum(snap["e_arrived"]))
    n_j = len(snap["e_active"])
    return (f"t = {int(snap['t'])}   captured {n_c}/{n_j}   arrived {n_a}/{n_j}   "
            f"collisions {int(snap['collisions'])}   {outcome_word(snap['outcome'])}")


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
    one = one_world(snap, 0, config)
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

"""Rendering: frames, the Fig. 6-style trajectory figure, GIFs and the human viewer."""

from __future__ import annotations

import matplotlib
import numpy as np
import pytest
from PIL import Image

from agents.evaluation import figures
from swarm_gym import render
from swarm_gym.engine import SwarmEngine
from swarm_gym.policies import GreedyPursuit, greedy_allocation
from swarm_gym.scenario import preset


def _rgb(hex_color: str) -> np.ndarray:
    return (np.array(matplotlib.colors.to_rgb(hex_color)) * 255).round().astype(int)


def _has_colour(frame: np.ndarray, hex_color: str, tol: int = 12) -> int:
    return int(np.sum(np.all(np.abs(frame.astype(int) - _rgb(hex_color)) <= tol, axis=-1)))


@pytest.fixture(scope="module")
def episode():
    """A short greedy-pursuit V10 episode: engine at the end, history of snapshots."""
    eng = SwarmEngine(preset("V10"), n_worlds=2, seed=1)
    eng.reset()
    pol = GreedyPursuit()
    hist = [render.snapshot(eng, 0, pol.allocate(eng))]
    for _ in range(120):
        eng.step(pol(eng))
        hist.append(render.snapshot(eng, 0, pol.allocation))
    return eng, pol, hist


def test_render_frame_shape_dtype_and_content(episode):
    eng, pol, hist = episode
    frame = render.render_frame(eng, world=0, allocation=pol.allocation)
    assert frame.shape == (360, 640, 3) and frame.dtype == np.uint8
    assert frame.flags["C_CONTIGUOUS"]
    assert _has_colour(frame, render.PURSUER) > 20
    assert _has_colour(frame, render.EVADER) > 20
    assert _has_colour(frame, render.OBSTACLE) > 20
    small = render.render_frame(eng, world=1, size=(320, 200))
    assert small.shape == (200, 320, 3)
    # a fresh array each call, and it shows the state: another world draws differently
    again = render.render_frame(eng, world=0, allocation=pol.allocation)
    np.testing.assert_array_equal(frame, again)
    assert again is not frame
    other = render.render_frame(eng, world=1, allocation=pol.allocation)
    assert np.any(other != frame)


def test_render_frame_trails_and_allocation_forms(episode):
    eng, pol, hist = episode
    trails = render.trails_from_history(hist, 30)
    assert trails["p_pos"].shape == (30, 10, 2)
    with_trails = render.render_frame(eng, 0, pol.allocation, trails=trails)
    without = render.render_frame(eng, 0, pol.allocation)
    assert _has_colour(with_trails, render.PURSUER_LIGHT, 6) > _has_colour(without, render.PURSUER_LIGHT, 6)
    alloc = pol.allocation[0]
    matrix = np.zeros((10, 10), dtype=bool)
    matrix[np.arange(10)[alloc >= 0], alloc[alloc >= 0]] = True
    np.testing.assert_array_equal(render.render_frame(eng, 0, alloc), render.render_frame(eng, 0, matrix))
    with pytest.raises(ValueError, match="allocation"):
        render.render_frame(eng, 0, np.zeros(3, dtype=int))
    with pytest.raises(ValueError, match="world"):
        render.render_frame(eng, world=2)
    with pytest.raises(ValueError, match="size"):
        render.render_frame(eng, size=(0, 10))


def test_render_frame_reuses_its_figure():
    """The figure is built once per world shape and size and reused for every later frame (how fast
    that is: bench/timings.py, not an assertion here); the frames still change with the state."""
    eng = SwarmEngine(preset("V35"), n_worlds=1, seed=0)
    eng.reset()
    alloc = greedy_allocation(eng)
    first = render.render_frame(eng, 0, alloc)
    renderer = render._renderer_for(render.snapshot(eng, 0, alloc), (640, 360))
    eng.step(np.zeros((1, eng.n_pursuers, 2)) + 1.0)
    second = render.render_frame(eng, 0, alloc)
    assert render._renderer_for(render.snapshot(eng, 0, alloc), (640, 360)) is renderer
    assert first.shape == second.shape and not np.array_equal(first, second)


def test_write_gif_round_trip(tmp_path, episode):
    eng, pol, hist = episode
    frames = [render.render_snapshot(h, size=(320, 180)) for h in hist[::20]]
    path = figures.write_gif(frames, tmp_path / "sub" / "ep.gif", fps=10)
    assert path.exists()
    assert [p.name for p in path.parent.iterdir()] == ["ep.gif"]        # no temporary file left behind
    with Image.open(path) as im:
        assert im.format == "GIF" and im.size == (320, 180)
        assert im.n_frames == len(frames)
        assert im.info["duration"] == 100
        im.seek(len(frames) - 1)
        last = np.asarray(im.convert("RGB"))
    # the palette keeps the scene: the last frame decodes close to what was rendered
    assert np.mean(np.abs(last.astype(int) - frames[-1].astype(int))) < 3.0
    with pytest.raises(ValueError, match="empty"):
        figures.write_gif([], tmp_path / "x.gif")
    with pytest.raises(ValueError, match="frames\\[1\\]"):
        figures.write_gif([frames[0], frames[0][:10]], tmp_path / "x.gif")
    with pytest.raises(ValueError, match="fps"):
        figures.write_gif(frames, tmp_path / "x.gif", fps=0)
    assert not (tmp_path / "x.gif").exists()


def test_trajectory_figure_png(tmp_path, episode):
    eng, pol, hist = episode
    path = figures.trajectory_figure(hist, tmp_path / "traj.png", panels=4)
    assert [p.name for p in tmp_path.iterdir()] == ["traj.png"]
    with Image.open(path) as im:
        assert im.format == "PNG"
        w, h = im.size
        img = np.asarray(im.convert("RGB"))
    assert w > 1000 and 0.4 < h / w < 1.0
    assert _has_colour(img, render.PURSUER) > 200 and _has_colour(img, render.EVADER) > 200
    single = figures.trajectory_figure(hist, tmp_path / "one.png", panels=1, title="one panel")
    with Image.open(single) as im:
        assert im.size[0] < w


def test_trajectory_figure_from_state_dicts(tmp_path):
    """engine.state_dict() entries (batched) with a config and separate allocations work too."""
    cfg = preset("V15", n_obstacles=8)
    eng = SwarmEngine(cfg, n_worlds=3, seed=2)
    eng.reset()
    pol = GreedyPursuit()
    states, allocs = [], []
    for _ in range(30):
        allocs.append(pol.allocate(eng).copy())
        states.append(eng.state_dict())
        eng.step(pol(eng))
    path = figures.trajectory_figure(states, tmp_path / "w2.png", allocations=allocs, config=cfg, world=2,
                                    panels=[0, 10, 29])
    assert path.stat().st_size > 10_000
    with pytest.raises(ValueError, match="config"):
        figures.trajectory_figure(states, tmp_path / "bad.png")
    with pytest.raises(ValueError, match="allocations"):
        figures.trajectory_figure(states, tmp_path / "bad.png", allocations=allocs[:3], config=cfg)
    with pytest.raises(ValueError, match="at least one"):
        figures.trajectory_figure([], tmp_path / "bad.png")
    with pytest.raises(ValueError, match="panels"):
        figures.trajectory_figure(states, tmp_path / "bad.png", config=cfg, panels=0)


def test_human_viewer_headless(episode):
    """The human viewer drives a pyplot figure; under the Agg backend it shows nothing but works."""
    import matplotlib.pyplot as plt

    eng, pol, _ = episode
    backend = plt.get_backend()
    plt.switch_backend("Agg")
    try:
        render.render_human(eng, 0, pol.allocation)
        render.render_human(eng, 1, pol.allocation)
        assert render._HUMAN is not None and render._HUMAN.image is not None
        assert render._HUMAN.image.get_array().shape == (540, 960, 3)
        render.close_human()
        assert render._HUMAN is None
        render.close_human()
        with pytest.raises(ValueError, match="frame"):
            render.HumanViewer().show(np.zeros((4, 4), dtype=np.uint8))
    finally:
        plt.close("all")
        plt.switch_backend(backend)


def test_env_rgb_array_render():
    """The envs' render_mode="rgb_array" goes through render_frame."""
    import gymnasium as gym

    import swarm_gym  # noqa: F401

    env = gym.make("SwarmPath-v0", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (360, 640, 3) and frame.dtype == np.uint8
    env.close()

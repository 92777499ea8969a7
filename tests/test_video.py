"""MP4 beside GIF: the episode writer's frames survive H.264 encoding; swarm-hrl render writes both."""

from __future__ import annotations

import numpy as np
import pytest

from agents import cli
from agents.evaluation.figures import write_mp4

imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")


def decoded(path):
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    w, h = meta["size"]
    return meta, [np.frombuffer(b, np.uint8).reshape(h, w, 3) for b in reader]


def test_mp4_holds_every_frame_at_its_size(tmp_path):
    rng = np.random.default_rng(0)
    frames = [np.repeat(np.repeat(rng.integers(0, 256, (9, 16, 3), dtype=np.uint8), 40, 0), 40, 1)
              for _ in range(15)]                               # 360 x 640 blocks: little H.264 loss
    path = write_mp4(frames, tmp_path / "x.mp4", fps=10)
    meta, out = decoded(path)
    assert meta["codec"] == "h264" and meta["fps"] == 10.0 and meta["size"] == (640, 360)
    assert len(out) == 15
    err = [np.abs(a.astype(int) - b.astype(int)).mean() for a, b in zip(frames, out, strict=True)]
    assert max(err) < 12, err                                  # the same pictures, up to compression
    assert not list(tmp_path.glob(".x.*"))                    # no temporary file left


def test_mp4_pads_odd_sizes_and_rejects_bad_frames(tmp_path):
    meta, out = decoded(write_mp4([np.zeros((5, 7, 3), np.uint8)] * 3, tmp_path / "odd.mp4", fps=5))
    assert meta["size"] == (8, 6) and len(out) == 3
    with pytest.raises(ValueError, match=r"frames\[1\] must be \(H, W, 3\) uint8"):
        write_mp4([np.zeros((4, 4, 3), np.uint8), np.zeros((4, 4), np.uint8)], tmp_path / "bad.mp4")
    with pytest.raises(ValueError, match="fps must be a positive number"):
        write_mp4([np.zeros((4, 4, 3), np.uint8)], tmp_path / "bad.mp4", fps=0)


@pytest.mark.parametrize("name", ["episode.mp4", "episode.gif"])
def test_render_without_a_run_films_greedy_pursuit(tmp_path, capsys, name):
    out = tmp_path / name
    assert cli.main(["render", "--scenario", "V10", "--seed", "10002", "--out", str(out), "--no-progress",
                     "--frame-every", "4"]) == 0
    assert f"wrote {out}" in capsys.readouterr().out
    assert out.stat().st_size > 10_000 and out.with_suffix(".png").is_file()
    if name.endswith(".mp4"):
        meta, frames = decoded(out)
        assert meta["size"] == (640, 360) and len(frames) > 20

"""TensorBoard: a tiny ITM run logs every tag of the TensorBoard table of docs/usage.md, in its folder."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from agents.itm.run import train_itm
from tests.test_tb_helpers import tensorboard_scalars

ROOT = Path(__file__).resolve().parents[1]
TINY = dict(lower_warm_start_steps=20, lower_warm_start_updates=20,
            e_pu=30, e_pl=1, e_c=2, lower_envs=2, checkpoint_every=1, n_instances=10, cross_train_upper=True,
            lower_batch_size=32, n_worlds=1, overrides=dict(max_steps=40),
            upper_kwargs=dict(learning_starts=20, batch_size=16, buffer_size=5000, imve_starts=2,
                              ensemble_gradient_steps=0, policy_kwargs=dict(net_arch=[16])),
            ensemble=dict(n_members=3, hidden_sizes=(16, 16)),
            imitation_iterations=1, imitation_games=2, imitation_updates=20, cross_guard_instances=0)


def documented_tags() -> dict[str, set[str]]:
    """folder -> tags, from the table of the "TensorBoard" section of docs/usage.md."""
    text = (ROOT / "docs" / "usage.md").read_text()
    section = text.split("## TensorBoard", 1)[1].split("\n## ", 1)[0]
    out: dict[str, set[str]] = {}
    for folder, tag in re.findall(r"^\| `([a-z_]+)` \| `([A-Za-z_/]+)` \|", section, flags=re.M):
        out.setdefault(folder, set()).add(tag)
    return out


def test_the_docs_document_every_phase():
    assert set(documented_tags()) == {"upper_pretrain", "lower_pretrain", "cross", "lower_cross"}


@pytest.fixture(scope="module")
def tiny_tb(tmp_path_factory):
    root = tmp_path_factory.mktemp("tb")
    run = train_itm("V10", "quick", seed=0, out=root / "itm", tensorboard_log=root / "board", **TINY)
    return run, root / "board"


@pytest.mark.parametrize("folder", ["upper_pretrain", "lower_pretrain", "cross", "lower_cross"])
def test_every_documented_tag_is_logged(tiny_tb, folder):
    run, board = tiny_tb
    logged = tensorboard_scalars(board / folder)
    missing = documented_tags()[folder] - set(logged)
    assert not missing, f"{folder}: documented but not logged: {sorted(missing)}"
    assert not (run.out / "tb").exists()                  # --tensorboard-log moved all of it


def test_lower_cross_training_logs_one_point_per_episode(tiny_tb):
    run, board = tiny_tb
    logged = tensorboard_scalars(board / "lower_cross")
    assert [v for _, v in logged["lower/updates"]][-1] == run.lower_trainer.updates > 0
    assert len(logged["lower/steps"]) == run.state.cross_episodes == 2


def test_render_a_trained_run_as_mp4(tiny_tb, tmp_path, capsys):
    """swarm-hrl render RUN_DIR on the same tiny run: an H.264 MP4 of the episode and its PNG."""
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")
    from agents import cli

    run, _ = tiny_tb
    out = tmp_path / "ep.mp4"
    assert cli.main(["render", str(run.out), "--seed", "10001", "--out", str(out), "--no-progress"]) == 0
    assert "UQ-HRL on V10, instance seed 10001" in capsys.readouterr().out
    reader = imageio_ffmpeg.read_frames(str(out))
    meta = next(reader)
    assert meta["codec"] == "h264" and meta["size"] == (640, 360) and meta["fps"] == 12.0
    assert sum(1 for _ in reader) > 20
    assert out.with_suffix(".png").is_file()

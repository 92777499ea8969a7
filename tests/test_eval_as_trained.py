"""``swarm-hrl eval`` plays a trained model as its run played it.

A design rule (fair play): a trained method is evaluated as it was trained, with H from its
ensemble (eq. 21) rather than a fixed H, and re-allocating when a target leaves play if its
cross-training's options ended so (``ITMConfig.end_on_loss``). The run's ``upper.zip`` and its
bundle (``swarm-hrl export``) go through one code path (:mod:`agents.evaluation.trained`), the
one the reproduction and the demo use, and play the same games.
"""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from agents import cli
from agents.deploy.export import export_run
from agents.evaluation.evaluate import evaluate
from agents.evaluation.trained import build_policies, hierarchical_from_paths, play_settings, trained_policy
from agents.reproduce.eval_jobs import HRecorder, trained_hrl
from swarm_gym.constants import H_FIXED

N = 6


def _games(policy):
    """Outcomes, lengths and the (world, step, H) of every allocation on N fixed V10 instances."""
    rec = HRecorder(policy)
    res = evaluate(rec, "V10", n_instances=N)
    return res, rec.trace


def _run_copy(itm_run: Path, tmp_path: Path, **fields) -> Path:
    """The run's final layers and config.json in a new folder, with config fields replaced."""
    run = tmp_path / "run"
    run.mkdir()
    for name in ("upper.zip", "lower.zip"):
        shutil.copy(itm_run / name, run / name)
    config = {**json.loads((itm_run / "config.json").read_text()), **fields}
    (run / "config.json").write_text(json.dumps(config))
    return run


def test_bundle_plays_as_the_runs_zip_with_the_ensembles_h(itm_run, itm_bundle):
    trained = json.loads((itm_run / "config.json").read_text())
    assert trained["fixed_h"] is None and trained["end_on_loss"] is True          # the tiny run's settings
    zipped = build_policies(["uq_hrl"], str(itm_run / "upper.zip"), str(itm_run / "lower.zip"))["uq_hrl"]
    bundled = build_policies(["uq_hrl"], str(itm_bundle), str(itm_bundle))["uq_hrl"]
    for policy in (zipped, bundled):
        assert policy.h_fn is not None, "H must come from the ensemble (eq. 21)"
        assert policy.refresh_on_loss, "the run re-allocated on a lost target in cross-training"
    (a, trace_a), (b, trace_b) = _games(zipped), _games(bundled)
    for key in ("outcome", "steps", "captures", "arrivals", "collisions"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key), err_msg=key)
    assert a.win_rate == b.win_rate
    assert trace_a == trace_b and len(trace_a) > N
    # the reproduction's and the demo's policy of the same run plays the same games
    c, trace_c = _games(trained_hrl(itm_run))
    np.testing.assert_array_equal(a.outcome, c.outcome)
    assert trace_c == trace_a


def _table(path: Path) -> dict[str, str]:
    with path.open() as f:
        return next(r for r in csv.DictReader(f) if r["policy"] == "uq_hrl")


def test_eval_cli_gives_the_same_table_for_the_bundle_and_the_zip(itm_run, itm_bundle, tmp_path, capsys):
    common = ["eval", "--policies", "uq_hrl", "--n-instances", str(N)]
    assert cli.main([*common, "--upper", str(itm_bundle), "--lower", str(itm_bundle),
                     "--out", str(tmp_path / "b")]) == 0
    out_bundle = capsys.readouterr().out
    assert cli.main([*common, "--upper", str(itm_run / "upper.zip"), "--lower", str(itm_run / "lower.zip"),
                     "--out", str(tmp_path / "z")]) == 0
    out_zip = capsys.readouterr().out
    for out in (out_bundle, out_zip):
        assert "uq_hrl: H from the ensemble (eq. 21), re-allocating when a target leaves play" in out
    b, z = _table(tmp_path / "b.csv"), _table(tmp_path / "z.csv")
    for key in ("wr", "steps_mean", "captures_mean", "arrivals_mean", "collisions_mean", "re_mean"):
        assert b[key] == z[key], key


def test_a_fixed_h_run_plays_its_fixed_h_and_arguments_override(itm_run, tmp_path):
    run = _run_copy(itm_run, tmp_path, fixed_h=13, end_on_loss=False)
    policy = hierarchical_from_paths(run / "upper.zip", run / "lower.zip")
    assert policy.h_fn is None and policy.interaction_step == 13 and not policy.refresh_on_loss
    assert play_settings(run / "upper.zip").source == str(run / "config.json")
    forced = hierarchical_from_paths(run / "upper.zip", run / "lower.zip", interaction_step=17, refresh_on_loss=True)
    assert forced.h_fn is None and forced.interaction_step == 17 and forced.refresh_on_loss
    bundle = trained_policy(export_run(run, tmp_path / "bundle", onnx=False))    # its bundle says the same
    assert bundle.h_fn is None and bundle.interaction_step == 13 and not bundle.refresh_on_loss


def test_a_model_outside_a_run_plays_the_defaults(itm_run):
    pre = itm_run / "upper_pretrain" / "model.zip"          # phase 1's network: no ensemble, no run beside it
    settings = play_settings(pre)
    assert settings.source is None and settings.fixed_h is None and not settings.refresh_on_loss
    policy = hierarchical_from_paths(pre, None)
    assert policy.h_fn is None and policy.interaction_step == H_FIXED and not policy.refresh_on_loss


@pytest.mark.parametrize("field, value, message", [
    ("end_on_loss", "yes", "end_on_loss must be true or false, got 'yes'"),
    ("fixed_h", 0, "fixed_h must be a positive integer, got 0"),
])
def test_a_bad_run_config_is_a_one_line_error_naming_the_field(itm_run, tmp_path, field, value, message):
    run = _run_copy(itm_run, tmp_path, **{field: value})
    with pytest.raises(ValueError, match=message) as exc:
        hierarchical_from_paths(run / "upper.zip", run / "lower.zip")
    assert str(run / "config.json") in str(exc.value) and "\n" not in str(exc.value)


def test_render_films_a_bundle(itm_bundle, tmp_path, capsys):
    out = tmp_path / "episode.gif"
    assert cli.main(["render", str(itm_bundle), "--out", str(out), "--frame-every", "30", "--no-progress"]) == 0
    assert "UQ-HRL on V10" in capsys.readouterr().out and out.is_file() and out.with_suffix(".png").is_file()

"""agents/itm/branch.py: runs that differ only in cross-training share one pre-training, and a run
branched from it is the run trained from scratch."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch as th

from agents.itm.branch import branch, pretrain_only, shares_pretraining
from agents.itm.config import make_config
from agents.itm.run import ITMRun
from agents.upper.imve_dqn import IMVEDQN
from swarm_gym.observe import ALLOC_FEATURES
from tests.test_itm import TINY

th.set_num_threads(1)


def weights(path: Path) -> list[np.ndarray]:
    model = IMVEDQN.load(path, device="cpu")
    return [p.detach().numpy().copy() for p in model.policy.parameters()]


def test_a_branched_run_is_the_run_trained_from_scratch(tmp_path: Path) -> None:
    config = make_config("quick", "noIMVE", scenario="V10", **{**TINY, "cross_guard_instances": 4})
    ITMRun(config, tmp_path / "scratch", seed=3).run()
    pre = pretrain_only(make_config("quick", "none", scenario="V10", **TINY), tmp_path / "pre", seed=3)
    run_dir = branch(pre, tmp_path / "branched", config)
    assert json.loads((run_dir / "config.json").read_text()) == config.to_json()
    assert not (run_dir / "cross").exists()
    ITMRun(config, run_dir, seed=3).run(resume=True)
    for name in ("upper.zip", "upper_pretrain/model.zip"):
        for a, b in zip(weights(tmp_path / "scratch" / name), weights(run_dir / name), strict=True):
            np.testing.assert_array_equal(a, b)
    assert (json.loads((run_dir / "state.json").read_text())["cross_episodes"]
            == json.loads((tmp_path / "scratch" / "state.json").read_text())["cross_episodes"] == config.e_c)


def test_branch_refuses_another_pretraining_and_an_unfinished_one(tmp_path: Path, itm_run: Path) -> None:
    import shutil

    pre = tmp_path / "pre"                                  # the suite's tiny run, finished
    shutil.copytree(itm_run, pre)
    other = make_config("quick", "none", scenario="V10", **{**TINY, "e_pu": 5})
    with pytest.raises(ValueError, match="e_pu"):
        branch(pre, tmp_path / "b1", other)
    with pytest.raises(ValueError, match="has not finished pre-training"):
        branch(tmp_path / "nothing", tmp_path / "b2", other)
    assert not (tmp_path / "b1").exists() and not (tmp_path / "b2").exists()
    # ITM/UL keeps the pre-trained lower layer and leaves the upper one behind
    ul = make_config("quick", "ITM/UL", scenario="V10", **TINY)
    (pre / "wins_V10_4.json").write_text("[1, 1, 1, 1]")     # a cached evaluation of the pre-trained pair
    (pre / "cross_guard.json").write_text('{"kept": "cross"}')   # the full run's guard decision
    out = branch(pre, tmp_path / "ul", ul)
    assert (out / "lower_pretrain").is_dir() and not (out / "upper_pretrain").exists()
    assert not (out / "wins_V10_4.json").exists()          # the branch's own evaluation is cached under that name
    assert not (out / "cross_guard.json").exists()         # and its own guard decides its own upper layer
    # a folder that skipped the upper pre-training cannot give one: ITM/UL branches from it, the full method does not
    no_upper = pretrain_only(ul, tmp_path / "no_upper", seed=0)
    assert (no_upper / "lower_pretrain").is_dir() and not (no_upper / "upper_pretrain").exists()
    with pytest.raises(ValueError, match="pretrain_upper"):
        branch(no_upper, tmp_path / "b3", make_config("quick", "none", scenario="V10", **TINY))
    assert (branch(no_upper, tmp_path / "ul2", ul) / "lower_pretrain").is_dir()


def test_which_ablations_share_the_full_methods_pretraining() -> None:
    ref = make_config("paper", scenario="V15")
    share = {ab: shares_pretraining(make_config("paper", ab, scenario="V15"), ref)
             for ab in ("noIMVE", "H13", "ITM/UL", "ITM/LL", "ITM/UL&LL")}
    assert share == {"noIMVE": True, "H13": True, "ITM/UL": True, "ITM/LL": True, "ITM/UL&LL": False}
    assert not shares_pretraining(make_config("paper", scenario="V10"), ref)        # another scenario
    assert not shares_pretraining(make_config("paper", scenario="V15", e_pl=3), ref)


def test_a_variant_of_phase_1_keeps_the_lower_layer_alone(tmp_path: Path, itm_run: Path) -> None:
    from agents.deploy.model_files import file_sha256
    from agents.itm.branch import keeps
    from agents.itm.config import ITMConfig

    reference = ITMConfig(**json.loads((itm_run / "config.json").read_text()))
    paper = ITMConfig(**{**reference.to_json(), "features": "paper"})
    assert keeps(paper, reference) == "lower"
    assert keeps(ITMConfig(**{**reference.to_json(), "use_imve": False}), reference) == "both"
    with pytest.raises(ValueError, match="e_pl"):
        keeps(ITMConfig(**{**reference.to_json(), "e_pl": 3}), reference)
    with pytest.raises(ValueError, match="features"):             # both layers: phase 1 differs
        branch(itm_run, tmp_path / "b", paper)
    out = branch(itm_run, tmp_path / "paper", paper, keep="lower")
    assert not (out / "upper_pretrain").exists() and json.loads((out / "state.json").read_text())["phase"] == "upper"
    lower = file_sha256(itm_run / "lower_pretrain" / "model.zip")
    ITMRun(paper, out, seed=0).run(resume=True, until_episodes=0)     # phase 1 alone
    state = json.loads((out / "state.json").read_text())
    assert state["phase"] == "cross" and state["cross_episodes"] == 0
    assert not (out / "cross").exists()                                # nor did cross-training start
    assert file_sha256(out / "lower_pretrain" / "model.zip") == lower    # phase 2 did not run again
    kept = json.loads((itm_run / "state.json").read_text())["wall_seconds"]["lower"]
    assert state["wall_seconds"]["lower"] == kept and state["wall_seconds"]["upper"] > 0
    model = IMVEDQN.load(out / "upper_pretrain" / "model.zip", device="cpu")
    assert model.observation_space["candidates"].shape[-1] == len(ALLOC_FEATURES) < reference_width(itm_run)
    with pytest.raises(ValueError, match="e_pl"):
        branch(itm_run, tmp_path / "other", ITMConfig(**{**paper.to_json(), "e_pl": 3}), keep="lower")


def reference_width(run: Path) -> int:
    return IMVEDQN.load(run / "upper_pretrain" / "model.zip", device="cpu").observation_space["candidates"].shape[-1]

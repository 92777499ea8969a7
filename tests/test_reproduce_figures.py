"""The data behind the reproduction's curve figures (agents/reproduce/bands.py, curves.py): Fig. 4's
band spans the seeds, Fig. 5's win-rate band is a Wilson interval inside [0, 1], Fig. 8 plots H
against the step of the episode and against cross-training; Table III has its calibrated and its
same-physics column groups. The figures and the table are drawn from job folders written here
(results of before input keys, which a reproduction reuses), so that nothing trains."""

from __future__ import annotations

import csv
import json
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from agents.common import plots
from agents.reproduce import reproduce, status
from agents.reproduce.bands import binned_range, seed_range, win_band
from swarm_gym.stats import wilson_interval

SEEDS = (0, 1, 2)


def test_the_win_band_is_the_wilson_interval_of_the_pooled_games() -> None:
    always, never = ([1, 2, 3, 4], [1, 1, 1, 1]), ([1, 2, 3, 4], [0, 0, 0, 0])
    band = win_band([always, always, never], window=2)
    np.testing.assert_array_equal(band.x, [1, 2, 3, 4])
    np.testing.assert_allclose(band.mean, 2 / 3)                 # mean +- std here would reach 1.14
    assert (band.lo[0], band.hi[0]) == wilson_interval(2, 3)     # episode 1: 2 wins in 3 games
    assert (band.lo[-1], band.hi[-1]) == wilson_interval(4, 6)   # then 2 episodes of 3 seeds
    top = win_band([always] * 3, 10)
    assert np.all(top.hi == 1.0) and np.all(top.lo < 1.0) and np.all(top.lo > 0.0)
    short = win_band([always, ([1, 2], [0, 1])], 10)               # only the episodes every seed played
    np.testing.assert_array_equal(short.x, [1, 2])
    with pytest.raises(ValueError, match="0 or 1"):
        win_band([([1, 2], [0.5, 1.0])], 10)


def test_the_seed_range_and_the_bins_span_every_seed() -> None:
    band = seed_range([([0, 1, 2], [0, 5, 1]), ([0, 1, 2], [2, 3, 4]), ([0, 1, 2], [1, 1, 1])])
    np.testing.assert_array_equal(band.x, [0, 1, 2])             # shared x: no interpolation
    np.testing.assert_allclose(band.lo, [0, 1, 1])
    np.testing.assert_allclose(band.hi, [2, 5, 4])
    np.testing.assert_allclose(band.mean, [1, 3, 2])
    # H at the steps of an episode: seed 0 plays 13 up to step 19 and 15 after, seed 1 14 throughout,
    # seed 2 16 from step 10 on but never in steps 18-24. The common range is steps 10-39; its four
    # bins are 10-17, 18-24 (seed 2 has none: left out), 25-31 and 32-39
    steps = np.arange(0, 40)
    late = steps[(steps >= 10) & ((steps < 18) | (steps > 24))]
    binned = binned_range([(steps, np.where(steps < 20, 13.0, 15.0)), (steps, np.full(40, 14.0)),
                           (late, np.full(late.size, 16.0))], bins=4)
    np.testing.assert_allclose(binned.x, [13.625, 28.125, 35.375])
    np.testing.assert_allclose(binned.lo, [13, 14, 14])
    np.testing.assert_allclose(binned.hi, [16, 16, 16])
    np.testing.assert_allclose(binned.mean, [43 / 3, 15, 15])


def _csv(path: Path, header: list[str], rows: list[list[Any]]) -> None:
    plots.write_csv(path, header, rows)


def synthetic(name: str, folder: Path) -> dict[str, Any]:
    """The result of job ``name`` (and the files of its run), different for every seed."""
    found = re.search(r"seed(\d)", name)
    seed = int(found.group(1)) if found else 0                     # a scripted policy's: none
    if "/itm-" in name:
        run = folder / "run"
        _csv(run / "upper_pretrain" / "imitation.csv", ["iteration", "beta", "decisions", "win_rate", "agreement",
                                                        "loss"],
             [[k, 0.5 ** k, 100 * k, 0.2 * k + 0.1 * seed, 0.9, 0.1] for k in range(4)])
        _csv(run / "lower_pretrain" / "learning_curve.csv", ["episode", "timesteps", "episode_return", "collisions",
                                                             "captures"],
             [[e, 40 * e, -100.0 + 10 * seed + e, 0, 1] for e in range(1, 6)])
        _csv(run / "cross_curve.csv", ["episode", "upper_timestep", "return", "win", "captures", "arrivals"],
             [[e, 8 * e, -50.0 + e, float(e <= 10 or (seed == 0 and e % 2 == 0)), 3, 0] for e in range(1, 31)])
        _csv(run / "h_history.csv", ["upper_timestep", "H", "V_hat"],
             [[t, 13 + t % 3 + seed, 1.0] for t in range(1, 201)])
        return {"run": str(run)}
    if "/eval/" in name:
        policy = name.split("/")[4]                                 # quick/eval/SET/SCENARIO/POLICY/...
        trace = [[w, t, 13 + seed + (t > 20)] for w in range(4) for t in range(0, 40, 4)] if name.endswith("-h") else []
        return {"summary": {"policy": policy, "scenario": "V10", "wr": 25.0 * (1 + seed % 2), "n": 4},
                "outcome": [1, -1, 1, -1], "h_trace": trace}
    if "/e2e/" in name or "/e2e_ppo/" in name:                    # the learned baselines
        return {"model": str(folder / "model.zip"), "warm_start": None}
    return {"run": str(folder / "run")}                            # a pre-training


def fill(experiment: str, out: Path, make: Callable[[str, Path], dict[str, Any]]) -> None:
    """Write, stage by stage, the result of every job that ``--status`` lists as to run."""
    for _ in range(10):
        lines = status(experiment, quick=True, seeds=SEEDS, out=out)
        todo = [line[11:].split()[0] for line in lines[1:-1] if line[2:10].strip() == "to run"]
        if not todo:
            assert lines[-1].startswith("every job is done"), lines
            return
        for name in todo:
            (out / "jobs" / name).mkdir(parents=True)
            (out / "jobs" / name / "result.json").write_text(json.dumps(make(name, out / "jobs" / name)))
    raise AssertionError("the stages never ended")


def rows(path: Path, label: str) -> list[dict[str, float]]:
    return [{k: float(v) for k, v in r.items() if k != "label"} for r in csv.DictReader(path.open())
            if r["label"] == label]


def test_figs_4_5_and_8_from_job_folders(tmp_path: Path) -> None:
    for experiment in ("fig4", "fig5", "fig8"):
        fill(experiment, tmp_path, synthetic)
        reproduce(experiment, quick=True, seeds=SEEDS, out=tmp_path)
        manifest = json.loads((tmp_path / experiment / "manifest.json").read_text())
        assert all(j["skipped"] for j in manifest["jobs"].values())     # reused: nothing trained
    # Fig. 4: the upper layer's imitation, per iteration the mean of the seeds and their range
    upper = rows(tmp_path / "fig4" / "fig4_upper.csv", "V10")
    assert [r["x"] for r in upper] == [0, 1, 2, 3]
    np.testing.assert_allclose([r["lo"] for r in upper], [0.0, 0.2, 0.4, 0.6])     # seed 0
    np.testing.assert_allclose([r["hi"] for r in upper], [0.2, 0.4, 0.6, 0.8])     # seed 2
    np.testing.assert_allclose([r["mean"] for r in upper], [0.1, 0.3, 0.5, 0.7])
    assert "imitation (DAgger) iteration" in (tmp_path / "fig4" / "fig4_upper.md").read_text()
    lower = rows(tmp_path / "fig4" / "fig4_lower.csv", "V10")
    assert [(r["lo"], r["hi"], r["n_seeds"]) for r in lower][0] == (-99.0, -79.0, 3.0)
    # Fig. 5: the win rate of the last 10 episodes over the seeds' games, inside [0, 1]
    for label in ("uq_hrl", "hrl_imve"):
        curve = rows(tmp_path / "fig5" / "fig5_V10.csv", label)
        assert [r["x"] for r in curve] == list(range(1, 31))
        assert all(0.0 <= r["lo"] <= r["mean"] <= r["hi"] <= 1.0 for r in curve)
        assert curve[9]["mean"] == 1.0 and curve[9]["hi"] == 1.0 and curve[9]["lo"] == wilson_interval(30, 30)[0]
        wins = sum(1 for e in range(21, 31) if e % 2 == 0)           # seed 0's, the others lose after 10
        assert (curve[-1]["lo"], curve[-1]["hi"]) == wilson_interval(wins, 30)
    levels = {r["label"] for r in csv.DictReader((tmp_path / "fig5" / "fig5_V10.csv").open()) if r["x"] == "nan"}
    assert levels == {"e2e_drl W.R.", "e2e_ppo W.R.", "expert_system W.R.", "game_theory W.R.", "heuristic W.R."}
    # Fig. 8: H against the step of the episode (steps 0-36 of the traces) and against cross-training
    within = rows(tmp_path / "fig8" / "fig8_V10_episode.csv", "V10")
    assert within and all(0 <= r["x"] <= 36 for r in within)
    assert {(r["lo"], r["hi"]) for r in within if r["x"] < 20} == {(13.0, 15.0)}
    assert {(r["lo"], r["hi"]) for r in within if r["x"] > 24} == {(14.0, 16.0)}
    assert "step of the episode" in (tmp_path / "fig8" / "fig8_V10_episode.md").read_text()
    across = rows(tmp_path / "fig8" / "fig8_V10_training.csv", "V10")
    assert len(across) == 50 and all(1 <= r["x"] <= 200 for r in across)
    assert all(r["lo"] <= r["mean"] <= r["hi"] and r["hi"] - r["lo"] > 1.5 for r in across)   # seeds 0 and 2


def test_table3_has_a_calibrated_and_a_same_physics_column_group(tmp_path: Path) -> None:
    from agents.reproduce.eval_jobs import scenario_config
    from swarm_gym.scenario import preset

    # NAME@PHYSICS: NAME's swarm and obstacles, PHYSICS's capture-radius scale and T_l
    same, own = scenario_config("V35-O8@V20"), preset("V35-O8")
    assert (same.n_pursuers, same.n_evaders, same.n_obstacles, same.name) == (35, 35, 8, "V35-O8@V20")
    assert (same.capture_radius_scale, same.max_steps) == (preset("V20").capture_radius_scale, preset("V20").max_steps)
    assert (own.capture_radius_scale, own.max_steps) != (same.capture_radius_scale, same.max_steps)
    assert scenario_config("V35") == preset("V35") and scenario_config("V15@V10", 40).max_steps == 40
    with pytest.raises(ValueError, match="unknown scenario 'V21'"):
        scenario_config("V30@V21")

    def table(name: str, folder: Path) -> dict[str, Any]:           # an evaluation's summary names its scenario
        if "/eval/" not in name:
            return synthetic(name, folder)
        _, _, _, scenario, policy, _ = name.split("/")
        return {"summary": {"policy": policy, "scenario": scenario, "n": 4, "wr": 50.0, "re_mean": -1.0,
                            "re_step_mean": -0.1, "ti_mean": 0.01}, "outcome": [1, -1, 1, -1]}

    fill("table3", tmp_path, table)
    reproduce("table3", quick=True, seeds=SEEDS, out=tmp_path)
    evals = {k for k in json.loads((tmp_path / "table3" / "manifest.json").read_text())["jobs"] if "/eval/" in k}
    for group in ("fixed", "heldout"):
        assert {k.split("/")[3] for k in evals if k.split("/")[2] == group} == {"V15", "V15-O8", "V15@V10",
                                                                                "V15-O8@V10"}
    for stem in ("table3", "table3_heldout"):
        md = (tmp_path / "table3" / f"{stem}.md").read_text()
        assert "- Calibrated (V15, V15-O8): a larger swarm under its own fitted physics" in md
        assert "- Same physics (V15@V10, V15-O8@V10): a larger swarm only, with V10's" in md
        assert [line for line in md.splitlines() if line.startswith("## ")] == [
            "## V15", "## V15-O8", "## V15@V10", "## V15-O8@V10"]
        rows = list(csv.DictReader((tmp_path / "table3" / f"{stem}.csv").open()))
        assert {(r["policy"], r["scenario"]) for r in rows if r["policy"] == "uq_hrl"} == {
            ("uq_hrl", sc) for sc in ("V15", "V15-O8", "V15@V10", "V15-O8@V10")}

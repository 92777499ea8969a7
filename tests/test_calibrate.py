"""Calibration of the world (design.md's bands)."""

from __future__ import annotations

import csv
import io

import numpy as np
import pytest

from swarm_gym import calibrate
from swarm_gym.calibrate import (
    CALIBRATION_SEED,
    band_violations,
    calibration_table,
    run_instances,
    scenario_config,
    wilson_interval,
)
from swarm_gym.engine import SwarmEngine
from swarm_gym.fitted import fitted_presets, read_fitted, write_fitted
from swarm_gym.policies import nearest_chase, stand_still
from swarm_gym.scenario import preset


def test_wilson_interval_by_hand():
    # p = 1/2, n = 100, z = 1.96: centre 0.5, half-width 1.96 sqrt(0.0025 + 0.000096) / 1.038416 = 0.09617
    lo, hi = wilson_interval(50, 100)
    assert lo == pytest.approx(0.40383, abs=1e-4) and hi == pytest.approx(0.59617, abs=1e-4)
    # 0 of 100: upper bound z^2 / (n + z^2) = 3.8415 / 103.8415
    lo, hi = wilson_interval(0, 100)
    assert lo == 0.0 and hi == pytest.approx(0.036994, abs=1e-5)
    lo, hi = wilson_interval(10, 10)
    assert hi == 1.0 and lo == pytest.approx(10 / (10 + 3.8415), abs=1e-4)
    with pytest.raises(ValueError, match="successes"):
        wilson_interval(11, 10)
    with pytest.raises(ValueError, match="n must"):
        wilson_interval(0, 0)


def test_instances_are_fixed_by_seed():
    """Instance k is the world of default_rng(seed + k), whatever the number of instances."""
    cfg = scenario_config("V10")
    a = run_instances(cfg, nearest_chase, 6)
    b = run_instances(cfg, nearest_chase, 3)
    for key in ("outcome", "captures", "arrivals", "collisions", "steps"):
        np.testing.assert_array_equal(a[key][:3], b[key])
    one = SwarmEngine(cfg, n_worlds=1)
    one.seed([CALIBRATION_SEED + 4])
    one.reset()
    while one.outcome[0] == 0:
        one.step(nearest_chase(one))
    assert one.outcome[0] == a["outcome"][4] and one.t[0] == a["steps"][4]
    assert int(one.e_captured.sum()) == a["captures"][4]
    with pytest.raises(ValueError, match="n_instances"):
        run_instances(cfg, stand_still, 0)


#: two of Table II's sizes (every size, V35 included: the slow full table below)
SIZES = ("V10", "V20")


@pytest.mark.parametrize("n_obstacles", [4, pytest.param(8, marks=pytest.mark.slow)])
def test_calibration_bands(n_obstacles):
    """The bands on the first 60 of the 100 fixed instances, at V10 and V20: the strongest
    scripted policy wins 60-80% (4 obstacles) or 55-85% (8), stand-still at most 10%.

    The instance set is fixed, so the rates are deterministic; the fit (``--fit``) keeps the first
    60 in band as well as the 100, so this subset can only leave a band if the world changed.
    The full table is checked by the slow test below.
    """
    # the bands' policies (the references beside them are not held to a band)
    banded = [p for p in calibrate.scripted_policies() if p not in calibrate.reference_policies()]
    rows = calibration_table(SIZES, 60, n_obstacles=n_obstacles, policies=banded)
    assert not band_violations(rows), band_violations(rows)
    best = calibrate.strongest(rows)
    lo, hi = calibrate.BANDS[n_obstacles]
    assert set(best) == {s + ("" if n_obstacles == 4 else "-O8") for s in SIZES}
    assert all(lo <= r.win_rate <= hi and r.policy != "stand-still" for r in best.values())
    for r in rows:
        assert r.n_instances == 60 and r.ci_low <= r.win_rate <= r.ci_high
        assert 0 <= r.captured_fraction <= 1 and 0 <= r.arrived_fraction <= 1 and r.collisions >= 0
        assert r.captured_fraction + r.arrived_fraction <= 1


def test_band_violations_are_reported():
    """A hand-made table: the strongest policy above its band, the floor above 10%."""
    def row(policy, rate, k=4, scenario="V20"):
        return calibrate.CalibrationRow(scenario, policy, 100, int(rate * 100), rate, 0.0, 1.0, 0.0, 0.0, 0.0,
                                        0.0, False, k)
    assert not band_violations([row("stand-still", 0.05), row("nearest-chase", 0.5), row("greedy-lead", 0.7)])
    bad = band_violations([row("stand-still", 0.2), row("greedy-lead", 0.5), row("greedy-pursuit", 0.82)])
    assert len(bad) == 2 and "stand-still" in bad[0] and "greedy-pursuit" in bad[1] and "82%" in bad[1]
    assert not band_violations([row("greedy-lead", 0.84, k=8)])          # 8 obstacles: 55-85%
    # a reference above the band is shown, but the band is held against the others
    assert "threshold-intercept" in calibrate.reference_policies()
    ref = [row("stand-still", 0.05), row("greedy-lead", 0.7), row("threshold-intercept", 0.97)]
    assert not band_violations(ref) and calibrate.strongest(ref)["V20"].policy == "greedy-lead"


def test_paper_family_and_fitted_presets():
    """The calibrated presets use the fitted knob; the paper family keeps the paper's radii."""
    presets = fitted_presets().presets
    scales = {key: p.capture_radius_scale for key, p in presets.items()}
    max_steps = {key: p.max_steps for key, p in presets.items()}

    for (n, k), scale in scales.items():
        name = f"V{n}" + ("" if k == 4 else "-O8")
        assert preset(name).capture_radius_scale == scale
        assert preset(f"V{n}", n_obstacles=k).capture_radius_scale == scale     # an override finds it too
        paper = preset(name + "-paper")
        assert paper.capture_radius_scale == 1.0 and paper.name == name + "-paper"
        np.testing.assert_allclose(preset(name).capture_radii, paper.capture_radii * scale)
    assert len(scales) == 12
    lo, hi = calibrate.FIT_RANGE
    assert all(lo <= s <= hi for s in scales.values())
    for (n, k), steps in max_steps.items():         # the second knob: a longer time limit where needed
        assert preset(f"V{n}", n_obstacles=k).max_steps == steps >= 300
        assert preset(f"V{n}-paper", n_obstacles=k).max_steps == 300
    assert preset("V20", capture_radius_scale=0.9).capture_radius_scale == 0.9          # explicit wins


def test_fit_bisects_into_the_band(tmp_path):
    """The fit on a small instance set: a scale whose strongest-policy rate is in band on the set
    and on its first 60; the written table reads back the same values."""
    cfg = scenario_config("V20", 4, family="paper")
    fit = calibrate.fit_scale(cfg, n=60, policies=("stand-still", "greedy-lead"), iterations=8)
    assert 0.2 <= fit["scale"] < 1.0 and 0.60 <= fit["win_rate"] <= 0.80 and fit["policy"] == "greedy-lead"
    again = calibrate.strongest_rate(cfg.replace(capture_radius_scale=fit["scale"]), 60, CALIBRATION_SEED,
                                     ("greedy-lead",))
    assert again[0] == fit["win_rate"]
    path = write_fitted(calibrate.table_of_fits({(20, 4): fit}, 60, CALIBRATION_SEED), tmp_path / "fitted.json")
    table = read_fitted(path)
    assert set(table.presets) == {(20, 4)} and table.fit.n_instances == 60 and table.fit.subset == 60
    assert table.presets[(20, 4)].capture_radius_scale == fit["scale"] and table.presets[(20, 4)].max_steps == 300
    assert table.presets[(20, 4)].strongest.win_rate == fit["win_rate"] == again[0]


def test_the_bisection_is_a_pure_search_over_a_score():
    """bisect_scale and choose_scale on a made-up monotone score: no game is played."""
    band = calibrate.fit_band(4)
    assert band == calibrate.BANDS[4] == calibrate.fit_band(0)            # unbanded counts take 4's band
    calls = []

    def score(scale):                                                    # win rate 0.9 * scale
        calls.append(scale)
        return (round(0.9 * scale, 2), round(0.9 * scale, 2), "p")

    tried = calibrate.bisect_scale(score, band)
    assert list(tried) == calls and calls[:3] == [1.0, 0.6, 0.8]         # scale 1 first, then bisection
    best = calibrate.choose_scale(tried, band)
    assert calibrate.in_band(tried[best], band) and abs(tried[best][0] - calibrate.FIT_TARGET) <= 0.03
    assert calibrate.bisect_scale(lambda s: (0.7, 0.7, "p"), band) == {1.0: (0.7, 0.7, "p")}
    # the subset out of band disqualifies a scale; no scale in band: None
    assert calibrate.choose_scale({1.0: (0.7, 0.5, "p"), 0.6: (0.65, 0.62, "p")}, band) == 0.6
    assert calibrate.choose_scale(calibrate.bisect_scale(lambda s: (0.95, 0.95, "p"), band, iterations=4),
                                  band) is None


@pytest.mark.slow
@pytest.mark.parametrize("n_obstacles", [4, 8])
def test_full_calibration_table(n_obstacles):
    """The table of docs/calibration.md: 100 instances, V10..V35, calibrated family: every band holds."""
    rows = calibration_table(n_instances=100, n_obstacles=n_obstacles)
    assert not band_violations(rows), band_violations(rows)


def test_table_formats_and_files(tmp_path):
    rows = calibration_table(("V10",), 4, policies=("stand-still", "greedy-pursuit"))
    md = calibrate.to_markdown(rows)
    head = f"| V10 | {preset('V10').capture_radius_scale:g} | 300 | 4 |"
    assert md.count("\n") == 3 and head in md and "greedy-pursuit" in md
    parsed = list(csv.DictReader(io.StringIO(calibrate.to_csv(rows))))
    assert [p["policy"] for p in parsed] == ["stand-still", "greedy-pursuit"]
    assert float(parsed[1]["win_rate"]) == rows[1].win_rate
    calibrate.write_table(rows, tmp_path / "t.csv")
    calibrate.write_table(rows, tmp_path / "t.md")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.csv", "t.md"]
    assert (tmp_path / "t.md").read_text() == md
    with pytest.raises(ValueError, match="unknown policy"):
        calibration_table(("V10",), 2, policies=("random",))
    with pytest.raises(ValueError, match="unknown scenario"):
        calibration_table(("V11",), 2)


def test_calibrate_module_cli(tmp_path, capsys):
    out = tmp_path / "cal.md"
    rc = calibrate.main(["--scenarios", "V10", "V15", "--n-instances", "5", "--out", str(out),
                         "--out", str(tmp_path / "cal.csv"), "--density-scaled", "--obstacles", "8",
                         "--families", "calibrated"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "density-scaled" in text and "8 obstacles" in text and "| V15-O8 |" in text
    assert out.read_text().startswith("| scenario |")
    rows = list(csv.DictReader((tmp_path / "cal.csv").open()))
    n_policies = len(calibrate.scripted_policies())
    assert len(rows) == 2 * n_policies and {r["n_obstacles"] for r in rows} == {"8"}
    assert rows[0]["density_scaled"] == "True"
    # both families, both obstacle counts by default: four tables
    assert calibrate.main(["--scenarios", "V10", "--n-instances", "3", "--policies", "stand-still"]) == 0
    text = capsys.readouterr().out
    assert all(f"{fam} presets, {k} obstacles" in text for fam in ("calibrated", "paper") for k in (4, 8))
    with pytest.raises(ValueError, match="n-instances"):
        calibrate.main(["--n-instances", "0"])


# --------------------------------------------------------------------------------------------
def test_baselines_join_the_calibration_through_the_entry_point():
    """The paper's baselines (agents.baselines) register under swarm_gym's entry-point group, so
    the calibration's "strongest scripted policy" includes them without swarm_gym importing agents."""
    from agents.baselines import BASELINES, REFERENCES

    known = calibrate.scripted_policies()
    assert set(calibrate.POLICIES) | set(BASELINES) | set(REFERENCES) == set(known)
    assert calibrate.reference_policies() == set(REFERENCES)
    assert all(known[name] is factory for name, factory in BASELINES.items())
    with pytest.raises(ValueError, match="unknown policy"):
        calibrate.check_policies(["expert"])


def test_a_partial_refit_keeps_the_other_presets(tmp_path):
    """--fit --scenarios V10 replaces V10's rows and keeps every other preset's."""
    before = fitted_presets()
    path = tmp_path / "fitted.json"
    fits = calibrate.fit_presets([10], [4], n=20, progress=lambda line: None, path=path)
    after = read_fitted(path)
    assert set(after.presets) == set(before.presets)
    assert after.presets[(10, 4)].capture_radius_scale == fits[(10, 4)]["scale"]
    assert after.presets[(10, 4)].strongest.policy == fits[(10, 4)]["policy"]
    assert all(after.presets[key] == before.presets[key] for key in before.presets if key != (10, 4))
    assert fitted_presets() == before and after.fit.n_instances == 20         # the package's table is untouched



def test_a_scenario_with_a_suffix_is_refused_by_name_not_doubled():
    """``--scenarios V10-O8`` asked for the preset ``V10-O8-O8``: sizes only, the suffixes from the options."""
    from swarm_gym.calibrate import scenario_config

    assert scenario_config("V10", 8).name == "V10-O8"
    for bad in ("V10-O8", "V20-paper"):
        with pytest.raises(ValueError, match=f"give a size such as 'V.0', not '{bad}'"):
            scenario_config(bad, 8)

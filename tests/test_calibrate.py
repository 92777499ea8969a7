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
from swarm_gym.policies import nearest_chase, stand_still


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


def test_calibration_bands():
    """design.md's bands on the first 60 of the 100 fixed instances per scenario.

    Tolerance: none on the bands themselves, the instance set being fixed the rates are
    deterministic. The 60-instance subset is a fair stand-in for the 100 of the README's table:
    the 100-instance rates (stand-still <= 3%, nearest-chase 22% to 54% at V10-V20) sit more than
    two binomial standard errors of a 60-sample (<= 6.5 points) inside the bands, so the subset
    can only leave a band if the world changed. The full table is checked by the slow test below.
    """
    rows = calibration_table(("V10", "V15", "V20"), 60, policies=("stand-still", "nearest-chase"))
    bad = [v for v in band_violations(rows) if ">= 90%" not in v]
    assert not bad, bad
    rates = {(r.scenario, r.policy): r.win_rate for r in rows}
    assert all(rates[(s, "stand-still")] <= 0.10 for s in ("V10", "V15", "V20"))
    assert all(0.10 <= rates[(s, "nearest-chase")] <= 0.75 for s in ("V10", "V15", "V20"))
    for r in rows:
        assert r.n_instances == 60 and r.ci_low <= r.win_rate <= r.ci_high
        assert 0 <= r.captures <= 10 + 10 and r.arrivals >= 0 and r.collisions >= 0


def test_stand_still_band_large_sizes():
    rows = calibration_table(("V25", "V30", "V35"), 30, policies=("stand-still",))
    assert all(r.win_rate <= 0.10 for r in rows), [(r.scenario, r.win_rate) for r in rows]


@pytest.mark.slow
@pytest.mark.parametrize("density_scaled", [False, True])
def test_full_calibration_table(density_scaled):
    """The README's table: 100 instances, V10..V35; stand-still and nearest-chase bands hold."""
    rows = calibration_table(n_instances=100, density_scaled=density_scaled)
    bad = [v for v in band_violations(rows) if ">= 90%" not in v]
    assert not bad, bad


def test_table_formats_and_files(tmp_path):
    rows = calibration_table(("V10",), 4, policies=("stand-still", "greedy-pursuit"))
    md = calibrate.to_markdown(rows)
    assert md.count("\n") == 3 and "| V10 | 4 |" in md and "greedy-pursuit" in md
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
                         "--out", str(tmp_path / "cal.csv"), "--density-scaled", "--obstacles", "8"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "density-scaled" in text and "8 obstacles" in text and "| V15 | 5 |" in text
    assert out.read_text().startswith("| scenario |")
    rows = list(csv.DictReader((tmp_path / "cal.csv").open()))
    assert len(rows) == 6 and {r["n_obstacles"] for r in rows} == {"8"} and rows[0]["density_scaled"] == "True"
    with pytest.raises(ValueError, match="n-instances"):
        calibrate.main(["--n-instances", "0"])


# --------------------------------------------------------------------------------------------

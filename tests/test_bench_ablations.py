"""bench.ablations pairs each ablation with the full method by (seed, instance)."""

from __future__ import annotations

import json

import numpy as np

from bench.ablations import slug, write_report
from bench.itm_batched import paired


def test_report_pairs_by_seed_and_instance_and_skips_unfinished(tmp_path):
    rng = np.random.default_rng(0)
    full = rng.integers(0, 2, (2, 50))
    worse = full.copy()
    worse[:, :10] = 0                                  # loses the first ten instances of each seed
    for name, won in (("none", full), ("H13", worse)):
        for s in (0, 1):
            d = tmp_path / f"{slug(name)}_V10_s{s}"
            d.mkdir()
            (d / "wins_V10_50.json").write_text(json.dumps(won[s].tolist()))
    (tmp_path / f"{slug('H19')}_V10_s0").mkdir()       # one seed of H19 only: not reported
    (tmp_path / f"{slug('H19')}_V10_s0" / "wins_V10_50.json").write_text(json.dumps(full[0].tolist()))
    text = write_report(tmp_path, tmp_path / "out", "V10", 50, [0, 1], [], np.ones((2, 50))).read_text()
    rows = {line.split(" | ")[0].strip("| "): line for line in text.splitlines() if line.startswith("| ")}
    m, lo, hi = paired(100 * (worse - full).ravel())
    assert m < 0
    assert f"{m:+.1f} [{lo:+.1f}, {hi:+.1f}]" in rows["H = 13"]
    assert f"{100 * full.mean():.1f} |" in rows["full method (UQ-HRL)"]
    assert "H = 19" not in rows and "100.0" in rows["pre-trained layers, H = 16"]

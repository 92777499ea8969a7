"""bench.reproduce_cost: the list schedule of the reproduction's jobs and the jobs read from a manifest."""

from __future__ import annotations

import json

from bench.reproduce_cost import CostJob, by_kind, makespan, manifest_jobs


def test_makespan_follows_the_list_and_the_inputs() -> None:
    a, b = CostJob("a", "pre", "V10", 10.0), CostJob("b", "pre", "V10", 10.0)
    c = CostJob("c", "cross", "V10", 5.0, ("a",))
    assert makespan([a, b, c], 2) == 15.0
    assert makespan([a, b, c], 1) == 25.0
    # a job that waits for a running one leaves its worker idle until then, a ready one goes first
    d = CostJob("d", "cross", "V10", 1.0, ("c",))
    assert makespan([a, c, d, CostJob("e", "x", "V10", 2.0)], 2) == 16.0
    assert makespan([], 2) == 0.0


def test_manifest_jobs_by_kind(tmp_path) -> None:
    path = tmp_path / "manifest.json"
    path.write_text(json.dumps({"jobs": {
        "paper/V10/pretrain/seed0": {"seconds": 600.0}, "paper/V10/e2e-intercept/seed0": {"seconds": 1200.0},
        "paper/eval/V10/uq_hrl/V10-seed0": {"seconds": 60.0}, "paper/eval/V10/heuristic/scripted": {"seconds": 30.0},
        "method/eval/heldout/V30@V20/uq_hrl/V20-seed0": {"seconds": 0.0},           # the keys that name their set
        "method/eval/fixed/V30-O8/heuristic/scripted": {"seconds": 0.0}}}))
    jobs = manifest_jobs(path)
    assert [(j.kind, j.scenario) for j in jobs] == [("pretrain", "V10"), ("e2e", "V10"), ("eval-learned", "V10"),
                                                    ("eval-scripted", "V10"), ("eval-learned", "V30@V20"),
                                                    ("eval-scripted", "V30-O8")]
    rows = by_kind(jobs, ["V10"])
    assert rows[1] == ["e2e", "20", "20", "63%"] and rows[-1][:3] == ["all", "32", "32"]

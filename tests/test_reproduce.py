"""``swarm-hrl reproduce`` (agents/reproduce): the job runner (process pool, Ray local mode,
resumption), the tables and curves it writes, and every experiment's ``--quick`` end to end."""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path

import numpy as np
import pytest
import torch as th

from agents.cli.main import main
from agents.evaluation.evaluate import evaluate
from agents.evaluation.scripted import scripted_policy
from agents.reproduce import EXPERIMENTS, reproduce, status
from agents.reproduce.bands import seed_range
from agents.reproduce.jobs import Job, JobLockedError, execute, load_result, result_path, run_jobs
from agents.reproduce.report import aggregate, write_curves
from swarm_gym.scenario import preset

th.set_num_threads(1)


def scripted_eval(key: str, name: str = "greedy_pursuit", scenario: str = "V10") -> Job:
    """A real job of a few hundredths of a second: a scripted policy on 2 instances of 20 steps."""
    return Job(key, "agents.reproduce.eval_jobs:eval_job", dict(policy={"kind": "scripted", "name": name}, name=name,
                                                           scenario=scenario, n_instances=2, max_steps=20))


def test_jobs_run_once_and_an_interrupted_run_resumes(tmp_path: Path) -> None:
    good = [scripted_eval("a"), scripted_eval("b", "nearest_chase")]
    broken = Job("c", "agents.reproduce.eval_jobs:eval_job", dict(policy={"kind": "nope"}, name="x", scenario="V10",
                                                              n_instances=2))
    with pytest.raises(ValueError, match="kind"):           # the run stops at the third job
        run_jobs([*good, broken], tmp_path)
    assert load_result(tmp_path, "a") is not None and load_result(tmp_path, "b") is not None
    assert load_result(tmp_path, "c") is None
    stamp = {k: os.stat(result_path(tmp_path, k)).st_mtime_ns for k in ("a", "b")}
    res = run_jobs([*good, scripted_eval("c", "stand_still")], tmp_path)          # the rerun resumes
    assert {k: os.stat(result_path(tmp_path, k)).st_mtime_ns for k in ("a", "b")} == stamp   # not rerun
    assert res["c"]["summary"]["policy"] == "stand_still" and res["a"]["summary"]["policy"] == "greedy_pursuit"
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == ["job.json", "result.json"]     # no temporary files
    with pytest.raises(ValueError, match="unique"):
        run_jobs([good[0], good[0]], tmp_path)
    with pytest.raises(ValueError, match="key"):
        Job("../x", "m:f")


def slow_job(job_dir: str, seconds: float) -> dict[str, float]:
    """A job that takes ``seconds`` (run by the job runner in a worker process)."""
    import time

    time.sleep(seconds)
    return {"slept": seconds}


def reads_job(job_dir: str, key: str) -> dict[str, bool]:
    """A job that reports whether job ``key`` had finished when it started."""
    return {"saw": load_result(Path(job_dir).parents[0], key) is not None}


def test_a_job_starts_after_the_jobs_it_waits_for(tmp_path: Path) -> None:
    first = Job("first", "tests.test_reproduce:slow_job", {"seconds": 1.0})
    free = Job("free", "tests.test_reproduce:reads_job", {"key": "first"})
    waits = Job("waits", "tests.test_reproduce:reads_job", {"key": "first"}, after=("first",))
    lines: list[str] = []
    res = run_jobs([first, free, waits], tmp_path / "pool", workers=3, log=lines.append)
    assert res["waits"]["saw"] and not res["free"]["saw"]        # the free one ran beside the slow one
    # the progress lines: a count, then each job's start and end; "waits" starts once "first" is done
    assert lines[0] == "jobs: 3 in all, 0 done, 3 to run" and len(lines) == 7
    done_first = next(i for i, x in enumerate(lines) if x.startswith("jobs: [") and " first done in " in x)
    assert lines.index("jobs: started waits") > done_first
    assert sorted(x.split("] ")[0] for x in lines if x.startswith("jobs: [")) == [f"jobs: [{k}/3" for k in (1, 2, 3)]
    assert run_jobs([first, waits], tmp_path / "alone")["waits"]["saw"]
    with pytest.raises(ValueError, match="'waits' waits for 'first'"):
        run_jobs([waits, first], tmp_path / "order")
    # a finished dependency needs not be in the list
    assert run_jobs([Job("again", "tests.test_reproduce:reads_job", {"key": "first"}, after=("first",))],
                    tmp_path / "alone")["again"]["saw"]


def lock_job(job_dir: str) -> dict[str, int]:
    """A job that reports which process holds its folder's lock while it runs."""
    return {"holder": json.loads((Path(job_dir) / "lock").read_text())["pid"], "me": os.getpid()}


def _run_in_another_process(root: str) -> None:
    run_jobs([Job("x", "tests.test_reproduce:slow_job", {"seconds": 3.0})], root)


def test_two_runs_never_run_one_job_at_once(tmp_path: Path) -> None:
    import multiprocessing
    import time

    res = run_jobs([Job("held", "tests.test_reproduce:lock_job")], tmp_path)
    assert res["held"]["holder"] == res["held"]["me"] and not (tmp_path / "held" / "lock").exists()
    other = multiprocessing.get_context("spawn").Process(target=_run_in_another_process, args=(str(tmp_path),))
    other.start()
    try:
        for _ in range(600):                                # until the other run holds the job
            if (tmp_path / "x" / "lock").exists() or not other.is_alive():
                break
            time.sleep(0.05)
        with pytest.raises(JobLockedError, match=f"running in process {other.pid} on"):
            run_jobs([Job("x", "tests.test_reproduce:slow_job", {"seconds": 0.0})], tmp_path)
        with pytest.raises(JobLockedError, match=f"running in process {other.pid} on"):   # inside a job, too
            execute(Job("x", "tests.test_reproduce:slow_job", {"seconds": 0.0}), str(tmp_path))
    finally:
        other.join()
    assert other.exitcode == 0 and load_result(tmp_path, "x")["slept"] == 3.0        # the other run finished it
    assert not (tmp_path / "x" / "lock").exists()
    # a lock left by a process that died is taken over
    (tmp_path / "y").mkdir()
    (tmp_path / "y" / "lock").write_text(json.dumps({"host": __import__("socket").gethostname(), "pid": other.pid}))
    assert run_jobs([Job("y", "tests.test_reproduce:slow_job", {"seconds": 0.0})], tmp_path)["y"]["slept"] == 0.0
    assert sorted(p.name for p in (tmp_path / "y").iterdir()) == ["job.json", "result.json"]
    # ... and so is one whose pid now names another process (a pid reused in a later sitting or boot)
    (tmp_path / "z").mkdir()
    (tmp_path / "z" / "lock").write_text(json.dumps({"host": __import__("socket").gethostname(), "pid": os.getpid(),
                                                     "process": "another-boot:1"}))
    assert run_jobs([Job("z", "tests.test_reproduce:slow_job", {"seconds": 0.0})], tmp_path)["z"]["slept"] == 0.0


def test_a_second_reproduction_on_running_jobs_is_a_one_line_error(tmp_path: Path, capsys) -> None:
    held = tmp_path / "jobs" / "quick" / "V10" / "pretrain" / "seed0"      # held by this live process
    held.mkdir(parents=True)
    (held / "lock").write_text(json.dumps({"host": __import__("socket").gethostname(), "pid": os.getpid()}))
    with pytest.raises(SystemExit) as stop:
        main(["reproduce", "table2", "--quick", "--seeds", "0", "--out", str(tmp_path)])
    err = capsys.readouterr().err.strip()
    assert stop.value.code == 2 and "\n" not in err and f"running in process {os.getpid()}" in err
    assert sorted(p.name for p in held.iterdir()) == ["lock"]             # nothing started


def test_process_pool_gives_the_in_process_results(tmp_path: Path) -> None:
    jobs = [scripted_eval("p", "expert_system"), scripted_eval("q", "heuristic")]
    pooled = run_jobs(jobs, tmp_path / "pool", workers=2)
    alone = run_jobs(jobs, tmp_path / "alone", workers=1)
    for k in ("p", "q"):
        assert pooled[k]["returns"] == alone[k]["returns"] and pooled[k]["outcome"] == alone[k]["outcome"]


def test_tiny_jobs_on_a_local_ray_instance(tmp_path: Path) -> None:
    import ray  # the tests extra installs it

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        res = run_jobs([scripted_eval("r1"), scripted_eval("r2", "game_theory"),
                        Job("first", "tests.test_reproduce:slow_job", {"seconds": 1.0}),
                        Job("waits", "tests.test_reproduce:reads_job", {"key": "first"}, after=("first",))],
                       tmp_path, ray_address="local")
    finally:
        ray.shutdown()
    assert res["r2"]["summary"]["policy"] == "game_theory" and len(res["r1"]["returns"]) == 2
    assert res["waits"]["saw"]                                    # Ray ran it after the job it waits for
    assert load_result(tmp_path, "r1") == res["r1"]              # written by the Ray worker, atomically


def test_aggregate_and_curves_take_mean_and_spread_over_seeds(tmp_path: Path) -> None:
    rows = [{"policy": "p", "scenario": "V10", "n": 4, "wr": w, "re_mean": -w, "re_step_mean": 0.0, "ti_mean": 1.0}
            for w in (50.0, 70.0, 90.0)]
    (agg,) = aggregate(rows)
    assert agg["wr"] == pytest.approx(70.0) and agg["wr_std"] == pytest.approx(20.0) and agg["n_seeds"] == 3
    band = seed_range([([0, 10], [0.0, 1.0]), ([0, 5, 20], [1.0, 1.0, 1.0])], n=3)
    np.testing.assert_allclose(band.x, [0, 5, 10])               # the common x range of both seeds
    np.testing.assert_allclose(band.mean, [0.5, 0.75, 1.0])
    np.testing.assert_allclose(band.lo, [0.0, 0.5, 1.0])         # from the lowest seed to the highest
    np.testing.assert_allclose(band.hi, [1.0, 1.0, 1.0])
    csv_path, png, md = write_curves(tmp_path, "c", {"a": seed_range([([0, 1], [0, 1]), ([0, 1], [0, 3])])},
                                     "x", "y", "t", {"level": 0.5})
    assert png.stat().st_size > 0 and "| a | 2 | 0 [0, 0] | 2 [1, 3] | 1 |" in md.read_text()
    assert "shaded lowest to highest seed" in md.read_text()
    lines = list(csv.DictReader(csv_path.open()))
    assert {r["label"] for r in lines} == {"a", "level"}
    assert [(r["lo"], r["hi"], r["n_seeds"]) for r in lines if r["label"] == "a"] == [("0.0", "0.0", "2"),
                                                                                    ("1.0", "3.0", "2")]


@pytest.mark.slow     # the jobs, their pool, Ray and the tables' aggregation are tested one by one above
def test_table2_quick_by_the_command_line(tmp_path: Path) -> None:
    """The default suite's end-to-end check; the slow set runs every experiment with three seeds."""
    before_run = status("table2", quick=True, seeds=[0], out=tmp_path)
    assert before_run[0].startswith("table2: ") and " to run" in before_run[0] and "done" not in before_run[0]
    assert not (tmp_path / "table2").exists()                       # --status writes nothing
    assert main(["reproduce", "table2", "--quick", "--seeds", "0", "--out", str(tmp_path)]) == 0
    out = tmp_path / "table2"
    assert sorted(p.name for p in out.iterdir()) == sorted(
        ["manifest.json", *(f"table2{s}{k}" for s in ("", "_heldout") for k in (".csv", ".md", ".png", "_paired.csv",
                                                                                 "_paired.md"))])
    for stem, n in (("table2", 4), ("table2_heldout", 6)):       # the fixed set and the held-out one
        rows = list(csv.DictReader((out / f"{stem}.csv").open()))
        assert {r["policy"] for r in rows} == {"uq_hrl", "uq_hrl_paper_rows", "hrl_imve", "e2e_drl", "e2e_ppo",
                                               "expert_system",
                                               "game_theory", "heuristic", "threshold_intercept", "greedy_pursuit",
                                               "greedy_lead", "nearest_chase"}
        assert all(r["scenario"] == "V10" and r["n_instances"] == str(n) for r in rows)
        # the paired differences: UQ-HRL against each of the others; paired over the same games, the mean
        # difference is the difference of the win rates
        wr = {r["policy"]: float(r["wr"]) for r in rows}
        paired = list(csv.DictReader((out / f"{stem}_paired.csv").open()))
        assert sorted(r["policy"] for r in paired) == sorted(set(wr) - {"uq_hrl"})
        for r in paired:
            assert abs(float(r["difference"]) - (wr["uq_hrl"] - wr[r["policy"]])) < 1e-9
            assert float(r["ci_lo"]) <= float(r["difference"]) <= float(r["ci_hi"]) and r["n_games"] == str(n)
        md = (out / f"{stem}.md").read_text()
        assert "-1177 / 0.87 / 94" in md                           # the paper's UQ-HRL beside ours
    assert "4 instances from seed 10000" in (out / "table2.md").read_text()
    assert "6 instances from seed 20000" in (out / "table2_heldout_paired.md").read_text()
    fixed = json.loads((tmp_path / "jobs" / "quick" / "eval" / "fixed" / "V10" / "heuristic" / "scripted" /
                        "result.json").read_text())
    held = json.loads((tmp_path / "jobs" / "quick" / "eval" / "heldout" / "V10" / "heuristic" / "scripted" /
                       "result.json").read_text())
    assert (fixed["seed"], len(fixed["outcome"]), held["seed"], len(held["outcome"])) == (10000, 4, 20000, 6)
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["seeds"] == [0] and manifest["budget"]["quick"] and manifest["versions"]["torch"]
    assert manifest["wall_seconds"] > 0 and not any(j["skipped"] for j in manifest["jobs"].values())
    assert {j["commit"] for j in manifest["jobs"].values()} == {manifest["commit"]}   # each job's own commit
    e2e = json.loads(next((tmp_path / "jobs").glob("quick/V10/e2e/seed0/result.json")).read_text())
    itm = json.loads(next((tmp_path / "jobs").glob("quick/V10/itm-none/seed0/result.json")).read_text())
    assert e2e["env_steps"] == itm["env_steps"]["total"]          # the same world-step budget
    # a rerun finds every job done with the same inputs, trains nothing, and writes the same table
    before = (out / "table2.csv").read_text()
    written = {p: p.stat().st_mtime_ns for p in (tmp_path / "jobs").rglob("*") if p.is_file()}
    reproduce("table2", quick=True, seeds=[0], out=tmp_path)
    again = json.loads((out / "manifest.json").read_text())
    assert all(j["skipped"] for j in again["jobs"].values())
    assert {p: p.stat().st_mtime_ns for p in (tmp_path / "jobs").rglob("*") if p.is_file()} == written
    assert (out / "table2.csv").read_text() == before
    # the whole cost survives a sitting that only skipped
    assert again["job_seconds_total"] == manifest["job_seconds_total"] > 0
    assert again["first_job_started_utc"] == manifest["first_job_started_utc"] is not None
    # --status: every job done; then one evaluation undone and one training job held by a live process
    lines = status("table2", quick=True, seeds=[0], out=tmp_path)
    assert lines[-1].startswith("every job is done") and all(x.split()[0] == "done" for x in lines[1:-1])
    jobs = tmp_path / "jobs" / "quick"
    (jobs / "eval" / "fixed" / "V10" / "heuristic" / "scripted" / "result.json").unlink()
    (jobs / "V10" / "e2e" / "seed0" / "result.json").rename(jobs / "V10" / "e2e" / "seed0" / "kept.json")
    (jobs / "V10" / "e2e" / "seed0" / "lock").write_text(json.dumps({"host": __import__("socket").gethostname(),
                                                                      "pid": os.getpid()}))
    lines = status("table2", quick=True, seeds=[0], out=tmp_path)
    state = {x.split()[1]: x.split()[0] for x in lines[1:-1]}
    assert state["quick/V10/e2e/seed0"] == "running" and state["quick/V10/itm-none/seed0"] == "done"
    assert "quick/eval/fixed/V10/heuristic/scripted" not in state  # its stage waits for the training stage
    assert lines[-1].startswith("the stages after")
    (jobs / "V10" / "e2e" / "seed0" / "lock").unlink()
    (jobs / "V10" / "e2e" / "seed0" / "kept.json").rename(jobs / "V10" / "e2e" / "seed0" / "result.json")
    lines = status("table2", quick=True, seeds=[0], out=tmp_path)
    assert [x.split()[:2] for x in lines[1:-1] if x.split()[0] != "done"] == [
        ["partial", "quick/eval/fixed/V10/heuristic/scripted"]]


def test_bad_arguments_are_one_line_errors(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="unknown experiment"):
        reproduce("table9", quick=True, out=tmp_path)
    with pytest.raises(ValueError, match="seeds"):
        reproduce("table2", quick=True, seeds=[1, 1], out=tmp_path)
    with pytest.raises(ValueError, match="workers"):
        reproduce("table2", quick=True, workers=0, out=tmp_path)
    with pytest.raises(ValueError, match="^sizes: table2 runs V10; got V15$"):
        reproduce("table2", quick=True, sizes=["V15"], out=tmp_path)


@pytest.fixture(scope="module")
def shared_results(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("reproduce")


@pytest.mark.slow
@pytest.mark.parametrize("experiment", list(EXPERIMENTS))
def test_every_experiment_quick_writes_its_files(experiment: str, shared_results: Path) -> None:
    paths = reproduce(experiment, quick=True, seeds=[0, 1, 2], workers=2, out=shared_results)
    out = shared_results / experiment
    assert all(p.exists() and p.parent == out for p in paths)
    kinds = {p.suffix for p in out.iterdir()}
    assert {".csv", ".md", ".png", ".json"} <= kinds, kinds
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["seeds"] == [0, 1, 2] and manifest["jobs"]
    for text_file in [*out.glob("*.md"), *out.glob("*.csv"), out / "manifest.json"]:   # results get committed:
        assert str(shared_results) not in text_file.read_text(), text_file.name         # no path of this machine
    for csv_path in out.glob("*.csv"):                            # every curve and table has its rows
        rows = list(csv.DictReader(csv_path.open()))
        assert rows, csv_path.name
        if "n_seeds" in rows[0] and "label" in rows[0]:
            assert all(r["n_seeds"] == "3" for r in rows if r["x"] != "nan"), csv_path.name


def test_a_warm_started_end_to_end_model_gets_its_own_evaluation(tmp_path: Path) -> None:
    from agents.reproduce.common import Context
    from agents.reproduce.tasks import Budget

    ctx = Context("table2", tmp_path, tmp_path / "jobs", Budget.make(False), [0])
    plain = ctx.learned_evals({("V10", "e2e", 0): {"model": "a/model.zip", "warm_start": None}}, ["V10"])
    warm = ctx.learned_evals({("V10", "e2e", 0): {"model": "b/model.zip", "warm_start": "intercept"}}, ["V10"])
    assert plain[0].key != warm[0].key and warm[0].key.endswith("V10-seed0-intercept")
    assert ctx.learner_job("V10", "e2e", 0).kwargs["warm_start"] == "intercept"    # the ITM lower layer's teacher
    quick = Context("table2", tmp_path, tmp_path, Budget.make(True), [0])
    assert quick.learner_job("V10", "e2e", 0).kwargs["warm_start"] is None


def test_a_full_reproduction_trains_the_method_as_it_was_measured() -> None:
    """The default preset is the paper's E_pu and E_pl with E_c = 30 (``--preset paper --set e_c=30``,
    how the method's results were trained), for ``reproduce`` and its command line alike."""
    from agents.cli.main import build_parser
    from agents.itm.config import make_config
    from agents.reproduce.tasks import Budget

    budget = Budget.make(False)
    assert budget.tag == "method" and build_parser().parse_args(["reproduce", "table2"]).preset == "method"
    assert budget.itm_config("V10") == make_config("paper", scenario="V10", e_c=30)
    assert Budget.make(False, "paper").itm_config("V10").e_c == 60            # the paper's preset stays


def test_table2s_learned_rows_start_from_the_full_methods_pretraining(tmp_path: Path) -> None:
    """Every ITM row of a seed starts from that seed's one pre-training job as far as it can share it:
    HRL/IMVE from both layers, the paper's candidate rows from the lower one (its own phase 1); the
    paper's method as first built (another lower head) and ITM/UL&LL (no phase to take) share nothing."""
    from agents.reproduce.common import ITM_PLAYERS, Context
    from agents.reproduce.tables import TABLE2_ABLATIONS
    from agents.reproduce.tasks import LEARNERS, SCRIPTED_PLAYERS, Budget

    ctx = Context("table2", tmp_path, tmp_path / "jobs", Budget.make(True), [0, 1])
    jobs, index = ctx.training_jobs(["V10"], (*TABLE2_ABLATIONS, "paper", "ITM/UL&LL"), tuple(LEARNERS))
    assert [ITM_PLAYERS[ab] for ab in TABLE2_ABLATIONS] == ["uq_hrl", "uq_hrl_paper_rows", "hrl_imve"]
    for seed in (0, 1):
        pre = ctx.pretrain_job("V10", seed)
        assert jobs.index(pre) < min(jobs.index(index[("V10", ab, seed)]) for ab in TABLE2_ABLATIONS)
        kept = {ab: index[("V10", ab, seed)].kwargs.get("keep") for ab in (*TABLE2_ABLATIONS, "paper", "ITM/UL&LL")}
        assert kept == {"none": "both", "paper_rows": "lower", "noIMVE": "both", "paper": None, "ITM/UL&LL": None}
        for ab in TABLE2_ABLATIONS:
            job = index[("V10", ab, seed)]
            assert job.after == (pre.key,) and job.kwargs["pretrained"] == str(tmp_path / "jobs" / pre.key / "run")
        assert index[("V10", "paper", seed)].after == () == index[("V10", "ITM/UL&LL", seed)].after
        assert index[("V10", "e2e", seed)].function == "agents.reproduce.baseline_jobs:e2e_job"
        # the practitioner's PPO trains from scratch on the seconds of the full method's run of its seed
        ppo, full = index[("V10", "e2e_ppo", seed)], index[("V10", "none", seed)]
        assert ppo.function == "agents.reproduce.baseline_jobs:e2e_ppo_job" and ppo.after == (full.key,)
        assert ppo.kwargs["itm_run"] == str(tmp_path / "jobs" / full.key / "run") and ppo.kwargs["warm_start"] is None
        assert jobs.index(ppo) > jobs.index(full)
    assert len(jobs) == len(set(j.key for j in jobs)) == 2 * 6 + 2 * 2
    assert "threshold_intercept" in SCRIPTED_PLAYERS and {"greedy_pursuit", "greedy_lead"} <= set(SCRIPTED_PLAYERS)


def test_the_fixed_and_the_held_out_sets_never_share_an_evaluation(tmp_path: Path) -> None:
    from agents.reproduce.common import Context
    from agents.reproduce.tasks import Budget

    for quick, sizes in ((False, (100, 1000)), (True, (4, 6))):
        ctx = Context("table2", tmp_path, tmp_path / "jobs", Budget.make(quick), [0])
        fixed, held = ctx.budget.sets
        assert (fixed.seed, fixed.n, held.seed, held.n) == (10000, sizes[0], 20000, sizes[1])
        assert ctx.budget.fixed == fixed and held.file("table2") == "table2_heldout" and fixed.file("t") == "t"
        a, b = (ctx.scripted_evals(["V10"], ("heuristic",), instances=s)[0] for s in (fixed, held))
        assert ctx.scripted_evals(["V10"], ("heuristic",))[0] == a               # the figures' set: the fixed one
        assert a.key.split("/")[2:4] == ["fixed", "V10"] and b.key.split("/")[2:4] == ["heldout", "V10"]
        assert (a.kwargs["seed"], a.kwargs["n_instances"], b.kwargs["seed"], b.kwargs["n_instances"]) == (
            10000, sizes[0], 20000, sizes[1])
    held_out = Job("h", "agents.reproduce.eval_jobs:eval_job", {**scripted_eval("h").kwargs, "seed": 20000})
    res = execute(held_out, str(tmp_path / "jobs"))
    assert res["seed"] == 20000 and len(res["outcome"]) == 2
    assert res["outcome"] == evaluate(scripted_policy("greedy_pursuit"), preset("V10", max_steps=20), 2,
                                      seed=20000).outcome.tolist()


class EngineSizes:
    """A policy that records the worlds of every engine it is reset on (the real policy plays)."""

    def __init__(self, policy: object) -> None:
        self.policy, self.worlds = policy, []

    @property
    def decision_seconds(self) -> float:
        return self.policy.decision_seconds

    def reset(self, engine) -> None:
        self.worlds.append(engine.n_worlds)
        self.policy.reset(engine)

    def step(self, engine):
        return self.policy.step(engine)


def test_an_evaluation_plays_its_instances_as_batched_worlds_each_with_its_own_result(tmp_path: Path) -> None:
    config = preset("V10", max_steps=60)
    for name in ("threshold_intercept", "greedy_lead"):
        alone = evaluate(scripted_policy(name), config, 5, seed=20000, batched=False)
        for chunk, engines in ((1000, [5]), (2, [2, 2, 1])):
            player = EngineSizes(scripted_policy(name))
            batched = evaluate(player, config, 5, seed=20000, chunk=chunk)
            assert player.worlds == engines                       # batched worlds, not one at a time
            for key in ("outcome", "returns", "captures", "arrivals", "collisions", "steps", "pursuer_steps"):
                np.testing.assert_array_equal(getattr(batched, key), getattr(alone, key), err_msg=f"{name} {key}")
            assert np.all(batched.decision_time > 0) and batched.decision_time.shape == (5,)
    # the reproduction's evaluation job plays the same per-instance games
    job = Job("e", "agents.reproduce.eval_jobs:eval_job",
              dict(policy={"kind": "scripted", "name": "threshold_intercept"}, name="threshold_intercept",
                   scenario="V10", n_instances=5, seed=20000, max_steps=60))
    res, alone = execute(job, str(tmp_path)), evaluate(scripted_policy("threshold_intercept"), config, 5, seed=20000,
                                                       batched=False)
    assert res["outcome"] == alone.outcome.tolist() and res["returns"] == alone.returns.tolist()

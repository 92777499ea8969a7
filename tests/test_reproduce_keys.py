"""Input keys of the reproduction's jobs (agents/reproduce/keys.py): a rerun with nothing changed
runs nothing; a changed argument or code reruns exactly that job and the jobs that wait for it;
folders of before keys are kept when their recorded arguments match."""

from __future__ import annotations

import ast
import json
import os
import textwrap
from collections.abc import Callable
from pathlib import Path

import pytest

from agents.reproduce.common import Context
from agents.reproduce.jobs import Job, load_result, run_jobs
from agents.reproduce.keys import KEYED_ANYWAY, UNKEYED, code_tokens, input_key, keyed_files, plan_inputs, read_recorded
from agents.reproduce.status import StatusContext, status_lines
from agents.reproduce.tasks import Budget

ROOT = Path(__file__).resolve().parents[1]


def counted(job_dir: str, tally: str, value: int) -> dict[str, int]:
    """A job that appends its folder's name to ``tally`` each time it runs: the count of executions."""
    with open(tally, "a") as f:
        f.write(Path(job_dir).name + "\n")
    return {"value": value}


def ran(tally: Path) -> list[str]:
    return tally.read_text().split() if tally.exists() else []


def job(name: str, tally: Path, value: int, after: tuple[str, ...] = ()) -> Job:
    return Job(name, "tests.test_reproduce_keys:counted", {"tally": str(tally), "value": value}, after)


def scripted_eval(name: str) -> Job:
    """A real job of a few hundredths of a second: a scripted policy on 2 instances of 20 steps."""
    return Job(name, "agents.reproduce.eval_jobs:eval_job", dict(policy={"kind": "scripted", "name": "greedy_pursuit"},
                                                            name="greedy_pursuit", scenario="V10", n_instances=2,
                                                            max_steps=20))


def stamps(root: Path) -> dict[str, int]:
    """Every file under ``root`` with its modification time (ns): what a run wrote."""
    return {str(p.relative_to(root)): p.stat().st_mtime_ns for p in root.rglob("*") if p.is_file()}


def test_a_rerun_runs_nothing_and_a_changed_argument_reruns_that_job_and_its_dependants(tmp_path: Path) -> None:
    tally, root = tmp_path / "tally", tmp_path / "jobs"

    def jobs(b: int = 2) -> list[Job]:       # a <- b <- c, d alone, and a real evaluation
        return [job("a", tally, 1), job("b", tally, b, after=("a",)), job("c", tally, 3, after=("b",)),
                job("d", tally, 4), scripted_eval("e")]

    first = run_jobs(jobs(), root)
    assert ran(tally) == ["a", "b", "c", "d"] and first["e"]["summary"]["policy"] == "greedy_pursuit"
    before, lines = stamps(root), []
    again = run_jobs(jobs(), root, log=lines.append)
    assert ran(tally) == ["a", "b", "c", "d"]                    # no job function ran
    assert stamps(root) == before and lines == []               # nothing was written, nothing logged
    assert again.keys() == first.keys() and again["e"] == load_result(root, "e")
    old_b = read_recorded(root, "b")["input_key"]
    changed = run_jobs(jobs(b=20), root, log=lines.append)
    assert ran(tally)[4:] == ["b", "c"]                          # exactly b and the job that waits for it
    assert changed["b"]["value"] == 20 and changed["a"] == first["a"]
    assert lines[0] == "jobs: 5 in all, 3 done, 2 to run (2 of them ran with other inputs: set aside as NAME.stale-KEY)"
    kept = {k: v for k, v in before.items() if k.split("/")[0] in ("a", "d", "e")}
    assert {k: stamps(root)[k] for k in kept} == kept             # the others' folders were not touched
    aside = root / f"b.stale-{old_b[:12]}"                       # the old result is kept, apart
    assert json.loads((aside / "result.json").read_text())["value"] == 2
    assert read_recorded(root, "b")["input_key"] != old_b
    assert read_recorded(root, "b")["inputs"]["kwargs"]["value"] == 20
    run_jobs(jobs(b=20), root)
    assert len(ran(tally)) == 6


def test_keys_carry_across_an_experiments_stages_and_status_shows_stale_jobs(tmp_path: Path) -> None:
    tally = tmp_path / "tally"

    def experiment(train: int, evaluate: int) -> Callable[[Context], None]:
        def fn(ctx: Context) -> None:          # a training stage, then an evaluation that waits for it
            ctx.run([job("stage/train", tally, train)])
            ctx.run([job("stage/eval", tally, evaluate, after=("stage/train",))])
            ctx.finish()
        return fn

    def context(cls: type[Context] = Context) -> Context:
        return cls("tiny", tmp_path / "out", tmp_path / "jobs", Budget.make(True), [0])

    (tmp_path / "out").mkdir()
    experiment(1, 1)(context())
    ctx = context()
    experiment(1, 1)(ctx)
    assert ran(tally) == ["train", "eval"] and ctx.skipped == ["stage/train", "stage/eval"]
    manifest = json.loads((tmp_path / "out" / "manifest.json").read_text())
    assert manifest["jobs"]["stage/eval"]["input_key"] == ctx.keys["stage/eval"] and \
        all(j["skipped"] for j in manifest["jobs"].values())
    lines = status_lines(context(StatusContext), experiment(1, 1))
    assert [x.split()[:2] for x in lines[1:-1]] == [["done", "stage/train"], ["done", "stage/eval"]]
    lines = status_lines(context(StatusContext), experiment(1, 2))
    assert lines[0] == "tiny: 1 done, 1 stale (jobs listed so far)"
    assert lines[2].split()[:2] == ["stale", "stage/eval"] and lines[2].endswith("arguments value changed: runs again")
    lines = status_lines(context(StatusContext), experiment(5, 1))   # the evaluation's stage waits for it
    assert [x.split()[:2] for x in lines[1:-1]] == [["stale", "stage/train"]]
    experiment(5, 1)(context())
    assert ran(tally)[2:] == ["train", "eval"]                   # the training changed: its evaluation reruns


def test_prose_does_not_change_a_key_and_code_does(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    source = '''\
        """A job module."""


        def work(job_dir: str, tally: str) -> dict:
            """Count a run."""
            with open(tally, "a") as f:   # one line per run
                f.write("x\\n")
            return {"n": 1}
        '''
    module = tmp_path / "keyed_job_module.py"
    module.write_text(textwrap.dedent(source))
    monkeypatch.syspath_prepend(str(tmp_path))
    tally, root = tmp_path / "tally", tmp_path / "jobs"
    work = [Job("w", "keyed_job_module:work", {"tally": str(tally)})]
    run_jobs(work, root)
    edited = textwrap.dedent(source).replace('"""Count a run."""', '"""Count a run, once."""\n    # a comment\n')
    module.write_text(edited.replace("# one line per run", "# a line per run"))
    os.utime(module, ns=(1, 1))                  # a time stamp of its own (the digest is cached by it)
    run_jobs(work, root)
    assert ran(tally) == ["x"]                                   # docstrings, comments, blank lines: reused
    module.write_text(edited.replace('{"n": 1}', '{"n": 2}'))
    os.utime(module, ns=(2, 2))
    run_jobs(work, root)
    assert ran(tally) == ["x", "x"]                              # the code changed: it ran again
    assert code_tokens("x = 1  # c\n") == code_tokens('"""doc"""\n\nx = 1\n') != code_tokens("x = 2\n")
    assert code_tokens("f(\n    'not a docstring'\n)\n") != code_tokens("f(\n)\n")


def test_a_folder_of_before_keys_is_kept_when_its_arguments_match(tmp_path: Path) -> None:
    tally, root = tmp_path / "tally", tmp_path / "jobs"
    for name, recorded in (("same", 7), ("other", 6)):          # finished before keys: a result, no job.json
        (root / name).mkdir(parents=True)
        (root / name / "result.json").write_text(json.dumps({"value": recorded, "job_commit": "abc"}))
    (root / "partial").mkdir()                                   # started before keys, interrupted
    (root / "partial" / "checkpoint").write_text("half")
    res = run_jobs([job("same", tally, 7), job("other", tally, 7), job("partial", tally, 7)], root)
    assert ran(tally) == ["other", "partial"]                    # "other" recorded another value
    assert res["same"] == {"value": 7, "job_commit": "abc"}
    assert read_recorded(root, "same")["adopted"] and "adopted" not in read_recorded(root, "other")
    assert (root / "other.stale-unkeyed" / "result.json").exists()
    assert (root / "partial" / "checkpoint").exists()             # resumed as before keys
    # one that waits for a job that runs again, or ran since, is not kept: it may hold the evaluation
    # of a model trained again
    for name, recorded in (("up", 6), ("down", 1), ("up2", 1), ("down2", 1), ("late", 1)):
        (root / name).mkdir()
        (root / name / "result.json").write_text(json.dumps({"value": recorded}))
    run_jobs([job("up", tally, 7), job("down", tally, 1, after=("up",)), job("up2", tally, 1),
              job("down2", tally, 1, after=("up2",))], root)
    assert ran(tally)[2:] == ["up", "down"]                      # up2 and down2: both of before keys, kept
    run_jobs([job("late", tally, 1, after=("up",))], root)      # "up" is done, and ran with keys
    assert ran(tally)[4:] == ["late"]
    # a folder started with other inputs is set aside whole, not resumed
    run_jobs([job("p2", tally, 1)], root)
    (root / "p2" / "result.json").unlink()
    (root / "p2" / "checkpoint").write_text("of value 1")
    assert run_jobs([job("p2", tally, 2)], root)["p2"]["value"] == 2
    assert not (root / "p2" / "checkpoint").exists()
    (aside,) = root.glob("p2.stale-*")
    assert (aside / "checkpoint").read_text() == "of value 1"


def test_a_key_covers_the_keys_of_the_jobs_waited_for_and_not_the_job_roots_place(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    tally = tmp_path / "tally"
    a = job("a", tally, 1)
    b = Job("b", "tests.test_reproduce_keys:counted", {"tally": str(tmp_path / "one" / "a" / "file"), "value": 2},
            after=("a",))
    here = plan_inputs([a, b], tmp_path / "one")
    moved = Job("b", b.function, {**b.kwargs, "tally": str(tmp_path / "two" / "a" / "file")}, b.after)
    there = plan_inputs([a, moved], tmp_path / "two")
    assert here["b"]["kwargs"]["tally"] == "<jobs>/a/file" and input_key(here["b"]) == input_key(there["b"])
    monkeypatch.chdir(tmp_path)                                   # the root named relative to the working folder
    assert input_key(plan_inputs([a, b], "one")["b"]) == input_key(here["b"])
    relative = Job("b", b.function, {**b.kwargs, "tally": "one/a/file"}, b.after)
    assert input_key(plan_inputs([a, relative], tmp_path / "one")["b"]) == input_key(here["b"])
    other = plan_inputs([job("a", tally, 9), b], tmp_path / "one")
    assert input_key(other["b"]) != input_key(here["b"]) and other["b"]["after"]["a"] == input_key(other["a"])
    with pytest.raises(ValueError, match="Job 'x': kwargs must be JSON"):
        plan_inputs([Job("x", "tests.test_reproduce_keys:counted", {"value": object()})], tmp_path)


def _imports(path: Path) -> set[str]:
    """The modules of this repository that ``path`` imports anywhere (functions included), as files."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        names = [a.name for a in node.names] if isinstance(node, ast.Import) else []
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module, *(f"{node.module}.{a.name}" for a in node.names)]
        for name in names:
            for candidate in (ROOT / f"{name.replace('.', '/')}.py", ROOT / name.replace(".", "/") / "__init__.py"):
                if candidate.is_file() and name.split(".")[0] in ("agents", "swarm_gym"):
                    parts = name.split(".")
                    found |= {f"{'/'.join(parts[:k])}/__init__.py" for k in range(1, len(parts))}  # run first
                    found.add(candidate.relative_to(ROOT).as_posix())
    return found


def test_no_module_a_job_imports_imports_the_unkeyed_modules() -> None:
    """The code digest leaves out UNKEYED (the command line, the reproduction's parent side, tuning,
    the RL Zoo, the calibration): the job functions' modules reach none of them
    (agents/reproduce/__init__.py, the package that Python imports first, only defines the
    experiments), and the runner only its keys and the commit."""
    jobs = ("agents/reproduce/train_jobs.py", "agents/reproduce/baseline_jobs.py", "agents/reproduce/eval_jobs.py")
    assert set(jobs) <= set(KEYED_ANYWAY)
    keyed = {p.relative_to(ROOT).as_posix() for p in keyed_files("agents.reproduce.eval_jobs:eval_job")}
    assert {"agents/reproduce/jobs.py", "agents/reproduce/eval_jobs.py", "swarm_gym/engine.py",
            "swarm_gym/fitted_presets.json"} <= keyed                  # data too: the presets play differently
    assert not any(p.startswith(UNKEYED) and p not in KEYED_ANYWAY or "__pycache__" in p for p in keyed)
    seen, todo = set(), list(jobs)
    while todo:
        path = todo.pop()
        if path not in seen:
            seen.add(path)
            todo += sorted(_imports(ROOT / path) - {"agents/reproduce/__init__.py"})
    unkeyed = sorted(p for p in seen if p.startswith(UNKEYED) and p not in KEYED_ANYWAY)
    assert not unkeyed, unkeyed
    assert len(seen) > 20                                         # the walk reaches the training code
    runner = {p for p in _imports(ROOT / "agents/reproduce/jobs.py") if p.startswith(UNKEYED)}
    assert runner <= {"agents/reproduce/__init__.py", "agents/reproduce/keys.py", "agents/reproduce/report.py"}


def test_a_job_is_keyed_on_the_code_its_module_reaches() -> None:
    """The ITM jobs' key covers the method's training code; the baselines' training and the
    evaluations' do not, so an edit of cross-training leaves them done. Every job covers the runner,
    the world (all of swarm_gym) and the classes that a model zip names by string."""
    def files(function: str) -> set[str]:
        return {p.relative_to(ROOT).as_posix() for p in keyed_files(function)}

    itm, e2e = files("agents.reproduce.train_jobs:itm_job"), files("agents.reproduce.baseline_jobs:e2e_job")
    evals = files("agents.reproduce.eval_jobs:eval_job")
    method = {"agents/itm/cross.py", "agents/itm/imitation.py", "agents/itm/selection.py", "agents/upper/callbacks.py"}
    assert method <= itm and not method & e2e and not method & evals
    for keyed in (itm, e2e, evals):
        assert {"agents/reproduce/jobs.py", "swarm_gym/engine.py", "swarm_gym/envs/hrl_vec.py"} <= keyed
    # agents.deploy.model_files loads a zip's classes by their module's name, written as a string
    assert "agents/upper/imve_dqn.py" in e2e and "agents/lower/maddpg.py" in evals
    assert not any(p.startswith("agents/reproduce/") and p not in KEYED_ANYWAY for p in itm | e2e | evals)

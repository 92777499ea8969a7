"""What a long job shows while it runs: the cross-training bar ends at its target, the upper
pre-training in its second process reports its progress to the parent, and a tuning trial moves
with its cross-training episodes."""

from __future__ import annotations

import json
import re

import pytest

from agents.common.progress import ProgressFile, ProgressLines, read_progress
from agents.itm.branch import branch
from agents.itm.config import make_config
from agents.itm.pretraining import UPPER_PROGRESS, phase_upper
from agents.itm.run import ITMRun
from tests.test_itm import TINY


def _last_bar(text: str, desc: str) -> str:
    """The last state that tqdm drew of the bar ``desc`` (it redraws on one line with ``\\r``)."""
    states = [s for s in re.split(r"[\r\n]", text) if s.startswith(f"{desc}:")]
    assert states, text
    return states[-1]


def test_the_cross_training_bar_ends_at_100_percent(tmp_path, itm_run, capsys):
    """The bar counts the episodes up to the target (SB3's counted upper decisions against an upper
    bound on them, and stood short of its end when the run ended): a budgeted run's bar ends at its
    budget, the resumed run's starts from its count and ends at E_c."""
    config = make_config("quick", **TINY)
    out = branch(itm_run, tmp_path / "run", config)
    ITMRun(config, out, seed=0, progress_bar=True).run(resume=True, until_episodes=1)
    assert "1/1" in _last_bar(capsys.readouterr().err, "cross-training")
    run = ITMRun(config, out, seed=0, progress_bar=True)
    seen: list[int] = []
    run.on_episode = seen.append
    run.run(resume=True)
    assert run.state.phase == "done" and seen == [2]
    last = _last_bar(capsys.readouterr().err, "cross-training")
    assert "100%" in last and "2/2" in last, last


def test_progress_lines_print_each_tenth_of_the_file_the_job_writes(tmp_path, capsys):
    path = tmp_path / "job" / "progress.json"
    job = ProgressFile(path, 20, "episodes")
    with ProgressLines(path, "job", every=3600.0) as lines:     # its thread never reads: the test does
        lines.poll()
        for k in range(1, 21):
            job.update(k)
            lines.poll()
    assert capsys.readouterr().err.splitlines() == [f"job: {10 * t}% ({2 * t}/20 episodes)" for t in range(11)]
    assert read_progress(path) == (20, 20, "episodes")


def test_the_last_line_is_read_when_the_job_has_ended(tmp_path, capsys):
    path = tmp_path / "progress.json"
    with ProgressLines(path, "job", every=3600.0):
        job = ProgressFile(path, 3, "iterations")
        job.update(3)
    assert capsys.readouterr().err.splitlines() == ["job: 100% (3/3 iterations)"]


def test_a_missing_or_foreign_progress_file_shows_nothing(tmp_path, capsys):
    path = tmp_path / "progress.json"
    assert read_progress(path) is None
    for text in ("", "{", '{"done": 5}', '{"done": 9, "total": 3, "unit": "x"}', "[1, 2]"):
        path.write_text(text)
        assert read_progress(path) is None, text
    with ProgressLines(path, "job", every=3600.0):
        pass
    assert capsys.readouterr().err == ""


def _upper_total(config: dict) -> tuple[int, str]:
    """What phase 1 counts to: DAgger's iterations (the quick preset's imitation), else E_pu episodes."""
    if config["upper_pretrain"] == "imitation":
        return config["imitation_iterations"] + 1, "iterations"
    return config["e_pu"], "episodes"


def test_phase_1_on_eq4_reports_its_episodes(tmp_path):
    """(DAgger's iterations: the suite's run, below.)"""
    config = make_config("quick", **{**TINY, "upper_pretrain": "eq4"})
    run = ITMRun(config, tmp_path / "run", seed=0)
    phase_upper(run.setup, progress=run.out / UPPER_PROGRESS)
    total, unit = _upper_total(config.to_json())
    assert read_progress(run.out / UPPER_PROGRESS) == (total, total, unit)


def test_the_upper_pretrainings_second_process_reports_its_progress(itm_run):
    """The suite's tiny run pre-trains in two processes (ITMConfig.parallel_pretrain): the child
    wrote its progress where the parent reads it."""
    config = json.loads((itm_run / "config.json").read_text())
    assert config["parallel_pretrain"]
    total, unit = _upper_total(config)
    assert read_progress(itm_run / UPPER_PROGRESS) == (total, total, unit)


@pytest.mark.slow
def test_a_parallel_pretraining_shows_the_upper_progress(tmp_path, capsys):
    """End to end: the parent prints the second process's progress, up to its 100 %."""
    config = make_config("quick", **TINY)
    ITMRun(config, tmp_path / "run", seed=0, progress_bar=True).run(until_episodes=0)
    lines = [s for s in capsys.readouterr().err.splitlines() if s.startswith("upper pre-training (second process): ")]
    total, unit = _upper_total(config.to_json())
    assert lines[0] == f"upper pre-training (second process): 0% (0/{total} {unit})"
    assert lines[-1] == f"upper pre-training (second process): 100% ({total}/{total} {unit})"


def test_a_tuning_trial_moves_with_its_episodes_and_shows_its_win_rates(tmp_path, capsys):
    """``swarm-hrl tune``'s second bar: the trial over its E_c episodes, its win rate after each
    evaluation (the study's bar moves once a trial). No pre-training (ITM/UL&LL) keeps it short."""
    pytest.importorskip("optuna")
    from agents import cli
    from tests.test_tune import TINY_YAML

    (tmp_path / "tiny.yml").write_text(TINY_YAML)
    assert cli.main(["tune", "--config", str(tmp_path / "tiny.yml"), "--ablation", "ITM/UL&LL", "--n-trials", "1",
                     "--stages", "2", "--n-instances", "2", "--sampler", "random", "--out", str(tmp_path)]) == 0
    states = [s.strip() for s in re.split(r"[\r\n]", capsys.readouterr().err) if s.strip().startswith("trial 0:")]
    counts = [re.search(r"\| (\d)/2 \[", s).group(1) for s in states]
    assert counts[0] == "0" and "pre-training" in states[0]
    assert counts[-1] == "2" and re.search(r"W\.R\. \d\.\d{3}", states[-1]), states
    assert any(c == "1" and "W.R." in s for c, s in zip(counts, states, strict=True))    # the first stage's

"""The upper pre-training may keep the network that wins most on held-out games (agents.itm.selection)."""

import csv

import numpy as np
import pytest
import torch as th

from agents.evaluation.evaluate import evaluate
from agents.hrl.policy import HierarchicalPolicy
from agents.itm.selection import WinRateSelection, held_out_win_rate
from agents.lower.teachers import InterceptPursuit
from agents.upper.pretrain import pretrain_upper
from swarm_gym.constants import EVAL_SEED, HELD_OUT_SEED, SELECT_SEED, TUNE_SEED
from swarm_gym.scenario import resolve


@pytest.mark.slow          # eq. 4's phase-1 selection (the paper's method); the ITM's use of it is tested below
def test_selection_puts_back_the_network_that_won_most(tmp_path):
    th.set_num_threads(1)
    cfg = resolve("V10")
    selection = WinRateSelection(cfg, every=20, n_instances=50)
    model = pretrain_upper(cfg, episodes=40, n_instances=10, seed=0, out_dir=tmp_path, callbacks=[selection],
                           env_kwargs={"random_start": 150})
    selection.write_csv(tmp_path / "selection.csv")
    with open(tmp_path / "selection.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [int(r["round"]) for r in rows] == [20, 40]
    rates = np.array([float(r["held_out_win_rate"]) for r in rows])
    assert rates.max() > rates.min()                                     # the choice is not a tie
    chosen = [i for i, r in enumerate(rows) if r["chosen"] == "1"]
    assert len(chosen) == 1 and rates[chosen[0]] == rates.max()
    assert chosen[0] == np.flatnonzero(rates == rates.max())[-1]           # the later network on ties
    # the model returned (and saved) is the chosen one: it wins what it won when it was measured
    assert held_out_win_rate(model, cfg, 50) == rates[chosen[0]]
    # and the held-out games are played as agents.evaluation plays its instance sets
    teacher = HierarchicalPolicy(model, InterceptPursuit.for_scenario(cfg), 16, refresh_on_loss=True)
    assert evaluate(teacher, cfg, 50, seed=SELECT_SEED).win_rate == rates[chosen[0]]


def test_held_out_games_are_apart_from_the_evaluation_and_tuning_sets():
    for other in (EVAL_SEED, TUNE_SEED):
        assert abs(SELECT_SEED - other) >= 10_000
    # nothing is fitted or selected on the held-out set: its 1000 instances lie below the selection's
    # and the tuning's seeds (30000 and up), and apart from the evaluation's
    assert HELD_OUT_SEED + 1000 <= min(SELECT_SEED, TUNE_SEED) and abs(HELD_OUT_SEED - EVAL_SEED) >= 10_000


def test_itm_chooses_phase_one_network_when_asked(tmp_path):
    from agents.itm.run import ITMRun, make_config
    from tests.test_itm import TINY

    th.set_num_threads(1)
    cfg = make_config("quick", "paper", **{**TINY, "upper_select_every": 10, "upper_select_instances": 10,
                                           "parallel_pretrain": False})      # the selection of eq. 4's phase 1
    ITMRun(cfg, tmp_path, seed=0).run(until_episodes=0)
    with open(tmp_path / "upper_pretrain" / "selection.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [int(r["round"]) for r in rows] == [10, 20] and sum(r["chosen"] == "1" for r in rows) == 1

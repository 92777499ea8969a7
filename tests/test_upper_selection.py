"""The upper pre-training may keep the network that wins most on held-out games (agents.upper.selection)."""

import csv

import numpy as np
import torch as th

from agents.upper.pretrain import pretrain_upper
from agents.upper.selection import held_out_win_rate
from swarm_gym.constants import EVAL_SEED, SELECT_SEED, TUNE_SEED
from swarm_gym.scenario import resolve

SMALL_HP = dict(policy_kwargs=dict(net_arch=[16]), learning_starts=10, batch_size=16, gradient_steps=1)


def test_selection_puts_back_the_network_that_won_most(tmp_path):
    th.set_num_threads(1)
    cfg = resolve("V10")
    model = pretrain_upper(cfg, episodes=30, n_instances=10, seed=1, out_dir=tmp_path, hyperparams=SMALL_HP,
                           select_every=10, select_instances=20)
    with open(tmp_path / "selection.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [int(r["round"]) for r in rows] == [10, 20, 30]
    rates = np.array([float(r["held_out_win_rate"]) for r in rows])
    chosen = [i for i, r in enumerate(rows) if r["chosen"] == "1"]
    assert len(chosen) == 1 and rates[chosen[0]] == rates.max()
    assert chosen[0] == np.flatnonzero(rates == rates.max())[-1]           # the later network on ties
    # the model returned (and saved) is the chosen one: it wins what it won when it was measured
    assert held_out_win_rate(model, cfg, 20) == rates[chosen[0]]


def test_held_out_games_are_apart_from_the_evaluation_and_tuning_sets():
    for other in (EVAL_SEED, TUNE_SEED):
        assert abs(SELECT_SEED - other) >= 10_000

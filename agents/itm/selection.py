"""Choosing the upper pre-training's network by the games it wins (ours).

Phase 1 (Algorithm 1, lines 1-5) optimises the static reward of eq. 4, and eq. 4 is a poor proxy
for winning: at V15 the three seeds' final eq. 4 returns rank their win rates in reverse
(docs/notebook/2026-12-20-seed-swap.md). :class:`WinRateSelection` plays the
network under training every ``every`` rounds on held-out games (base seed
:data:`~swarm_gym.constants.SELECT_SEED`, disjoint from the evaluation's and the tuning's), with
the lower layer's interception teacher below it (the pre-trained lower layer does not exist yet:
the two pre-trainings run at once), the fixed H of :data:`~swarm_gym.constants.H_FIXED` (16) and
re-allocation on a lost target, and keeps the network that won most. Measured:
docs/notebook/2026-12-20-phase1-selection.md.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from swarm_gym.constants import H_FIXED, SELECT_SEED
from swarm_gym.scenario import ScenarioConfig
from swarm_gym.validation import check_int


def held_out_win_rate(model: Any, config: ScenarioConfig, n_instances: int, seed: int = SELECT_SEED) -> float:
    """W.R. % of ``model``'s greedy allocation over the interception teacher on the held-out games
    (game k seeded ``seed + k``, all played at once, as ``agents.evaluation`` plays them)."""
    from agents.hrl.policy import HierarchicalPolicy
    from agents.lower.teachers import InterceptPursuit

    policy = HierarchicalPolicy(model, InterceptPursuit.for_scenario(config), H_FIXED, refresh_on_loss=True)
    return games_win_rate(policy, config, n_instances, seed)


def games_win_rate(policy: Any, config: ScenarioConfig, n_instances: int, seed: int = SELECT_SEED) -> float:
    """W.R. % of a swarm policy on games ``seed + k``, k < ``n_instances``, all played at once."""
    from agents.hrl.episode import run_episode
    from swarm_gym.engine import SwarmEngine

    engine = SwarmEngine(config, n_worlds=n_instances)
    engine.seed([seed + k for k in range(n_instances)])
    return float(100.0 * np.mean(run_episode(policy, engine).outcome == 1))


class WinRateSelection(BaseCallback):
    """A callback of the upper pre-training (:func:`agents.upper.pretrain.pretrain_upper`'s
    ``callbacks``): every ``every`` rounds, the held-out W.R. (:func:`held_out_win_rate`); at the
    end of training the network (online and target) that won most is put back, the later on ties,
    before the model is saved.

    :param config: the scenario.
    :param every: rounds (episodes) between two measurements.
    :param n_instances: held-out games per measurement.
    """

    def __init__(self, config: ScenarioConfig, every: int, n_instances: int = 100, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.config = config
        self.every = check_int("every", every)
        self.n_instances = check_int("n_instances", n_instances)
        self.history: list[tuple[int, float]] = []
        self._chosen_state: dict[str, Any] | None = None

    def _measure(self) -> None:
        rounds = self.num_timesteps // self.config.n_pursuers
        wr = held_out_win_rate(self.model, self.config, self.n_instances)
        self.history.append((rounds, wr))
        self.logger.record("select/held_out_win_rate", wr)
        if self.chosen == (rounds, wr):                  # this network is now the one to keep
            self._chosen_state = copy.deepcopy(self.model.policy.state_dict())
        if self.verbose:
            print(f"round {rounds}: held-out W.R. {wr:.1f}%")

    def _on_step(self) -> bool:
        if self.num_timesteps % (self.every * self.config.n_pursuers) == 0:
            self._measure()
        return True

    def _on_training_end(self) -> None:
        if not self.history or self.history[-1][0] != self.num_timesteps // self.config.n_pursuers:
            self._measure()
        assert self._chosen_state is not None
        self.model.policy.load_state_dict(self._chosen_state)

    @property
    def chosen(self) -> tuple[int, float]:
        """(round, held-out W.R.) of the network kept: the most wins, the later on ties."""
        if not self.history:
            raise RuntimeError("no measurement yet")
        return max(self.history, key=lambda rw: (rw[1], rw[0]))

    def write_csv(self, path: str | Path) -> None:
        """``round, held_out_win_rate, chosen`` per measurement."""
        from agents.common import plots

        chosen = self.chosen[0]
        plots.write_csv(Path(path), ["round", "held_out_win_rate", "chosen"],
                        [(r, w, int(r == chosen)) for r, w in self.history])


#: what :func:`guard_final_upper` writes into the run folder
GUARD_FILE = "cross_guard.json"


def guard_final_upper(run_dir: str | Path, n_instances: int, seed: int = SELECT_SEED) -> dict[str, Any]:
    """Keep cross-training's upper Q-network only where it wins at least as many held-out games as the
    pre-trained one (ours; a validation check on the selection games, never on the evaluation's).

    Cross-training moves a seed's W.R. by -13 to +8 points from the same imitated allocation
    (docs/notebook/2026-12-21-full-method-v10.md). The run's final pair (``upper.zip``, ``lower.zip``, H from
    the ensemble, re-allocating as it was cross-trained) plays ``n_instances`` games from ``seed``
    twice: with the cross-trained Q-network and with phase 1's (``upper_pretrain/model.zip``), the
    ensemble and the lower layer the same. If phase 1's wins more, its weights replace the Q-network's
    in ``upper.zip`` (online and target; atomically). The measurement goes to :data:`GUARD_FILE`.

    :return: ``{"cross": W.R. %, "pre": W.R. %, "kept": "cross" | "pre", "n_instances", "seed"}``.
    """
    import json

    from agents.common.json_files import read_json_object
    from agents.deploy.model_files import load_layer
    from agents.deploy.play import play_settings
    from agents.hrl.policy import HierarchicalPolicy, ensemble_h_fn
    from swarm_gym.io import atomic_write, atomic_write_text
    from swarm_gym.scenario import resolve

    run_dir = Path(run_dir)
    check_int("n_instances", n_instances)
    cfg = read_json_object(run_dir / "config.json", "run config")
    scenario = resolve(cfg["scenario"], **cfg.get("overrides", {}))

    model, lower = load_layer(run_dir / "upper.zip", "upper"), load_layer(run_dir / "lower.zip", "lower")
    settings = play_settings(run_dir / "upper.zip")   # as every evaluation plays the run
    refresh, fixed = settings.refresh_on_loss, settings.fixed_h

    def play(m: Any) -> HierarchicalPolicy:
        if fixed is not None or getattr(m, "upper_model", None) is None:
            return HierarchicalPolicy(m, lower, interaction_step=int(fixed or H_FIXED), refresh_on_loss=refresh)
        return HierarchicalPolicy(m, lower, h_fn=ensemble_h_fn(m), refresh_on_loss=refresh)

    cross = games_win_rate(play(model), scenario, n_instances, seed)
    cross_state = copy.deepcopy(model.policy.q_net.state_dict())
    phase1 = load_layer(run_dir / "upper_pretrain" / "model.zip", "upper")
    model.policy.q_net.load_state_dict(phase1.policy.q_net.state_dict())
    pre = games_win_rate(play(model), scenario, n_instances, seed)
    kept = "pre" if pre > cross else "cross"
    if kept == "pre":
        model.policy.q_net_target.load_state_dict(model.policy.q_net.state_dict())
        atomic_write(run_dir / "upper.zip", lambda tmp: model.save(tmp))
    else:
        model.policy.q_net.load_state_dict(cross_state)
    record = {"cross": cross, "pre": pre, "kept": kept, "n_instances": n_instances, "seed": seed}
    atomic_write_text(run_dir / GUARD_FILE, json.dumps(record, indent=2))
    return record

"""An upper pre-training that aims at winning: DAgger on the threshold rule (ours).

Algorithm 1's upper pre-training maximises the static reward of eq. 4, which ranks allocations in
reverse of how often they win (docs/notebook/2026-12-20-seed-swap.md). This
module teaches the size-free Q-network the strongest allocation rule instead: the heuristic's
response threshold as one sequential pass (:class:`~agents.baselines.threshold_intercept.ThresholdIntercept`),
read off the extended candidate rows (:mod:`swarm_gym.observe_ext`), where it is one score per
row (:func:`rule_actions`). So the Q-network can represent it, which the paper's rows could not
(docs/notebook/2026-12-20-clone-expert-allocation.md).

DAgger (Ross et al., 2011): iteration 0 plays the rule; iteration k plays the learner's greedy
choice with probability ``1 - beta^k`` per decision and the rule's otherwise, always records the
rule's choice on the state the play reached, and refits on everything recorded so far with
DQfD's large-margin loss (Hester et al., 2018; :func:`agents.upper.anchor.large_margin_loss`).
The learner may see only the paper's rows (``features="paper"``): the rule still reads the
extended rows of the play, whose first columns are the paper's (:data:`swarm_gym.observe_ext.EXTENDED_FEATURES`),
and the learner is fitted and played on those columns alone. That measures what the paper's rows
reach under the same teacher (docs/notebook/2026-12-21-paper-rows.md).

Games are full episodes of the hierarchy (:class:`~agents.hrl.policy.HierarchicalPolicy`) over a
lower layer (the interception teacher by default), re-allocated every H steps and on a lost
target, batched over worlds. Training instances come from seed :data:`IMITATION_SEED` upwards,
apart from the evaluation's (10000, 20000) and the selection's (30000).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th

import swarm_gym  # noqa: F401  (registers the envs)
from agents.common.interrupt import Interrupted, stop_requested
from agents.hrl.episode import run_episode
from agents.hrl.policy import HierarchicalPolicy
from agents.upper import IMVEDQN
from agents.upper.anchor import large_margin_loss
from agents.upper.policies import ACTION_MASK, CANDIDATES
from agents.upper.pretrain import PRETRAIN_DEFAULTS
from swarm_gym.constants import H_MIN
from swarm_gym.engine import SwarmEngine
from swarm_gym.io import atomic_write
from swarm_gym.observe_ext import EXTENDED_FEATURES, feature_dim
from swarm_gym.scenario import ScenarioConfig, resolve
from swarm_gym.threat import FIDELITY, threshold_score
from swarm_gym.validation import check_int

RESP, PREV = EXTENDED_FEATURES.index("resp_ij"), EXTENDED_FEATURES.index("prev_ij")
#: base seed of the imitation's training instances
IMITATION_SEED = 100_000


def rule_actions(candidates: np.ndarray, mask: np.ndarray, fidelity: float = FIDELITY) -> np.ndarray:
    """The sequential threshold rule's choice from extended rows, (n,) int: the valid candidate of
    largest response, the previous task's response counted ``1 + fidelity`` times
    (:func:`swarm_gym.threat.threshold_score`).

    :param candidates: (n, J, F) extended rows; :param mask: (n, J) valid candidates.
    """
    c = np.asarray(candidates)
    if c.ndim != 3 or c.shape[-1] != len(EXTENDED_FEATURES):
        raise ValueError(f"candidates must be extended rows (n, J, {len(EXTENDED_FEATURES)}), got {c.shape}")
    score = threshold_score(c[..., RESP], c[..., PREV], fidelity)
    return np.argmax(np.where(np.asarray(mask) > 0, score, -np.inf), axis=1)


class RowRule:
    """The threshold rule as an upper layer with SB3's ``predict`` (:func:`rule_actions`)."""

    def predict(self, observation: dict[str, np.ndarray], state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, None]:
        return rule_actions(observation[CANDIDATES], observation[ACTION_MASK]), None


@dataclass
class Demonstrations:
    """Recorded decisions: the learner's rows (N, J, F), masks (N, J) and the rule's choices (N,)."""

    candidates: list[np.ndarray] = field(default_factory=list)
    mask: list[np.ndarray] = field(default_factory=list)
    actions: list[np.ndarray] = field(default_factory=list)

    def __len__(self) -> int:
        return int(sum(len(a) for a in self.actions))

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return np.concatenate(self.candidates), np.concatenate(self.mask), np.concatenate(self.actions)


class DAggerUpper:
    """An upper layer that records the rule's choice on every state it is asked about and plays the
    learner's greedy choice with probability ``1 - beta``, the rule's otherwise. The learner sees the
    first ``width`` columns of the extended rows (all of them by default; the paper's: its rows)."""

    def __init__(self, q_net: th.nn.Module, beta: float, demos: Demonstrations, rng: np.random.Generator,
                 width: int = len(EXTENDED_FEATURES)) -> None:
        self.q_net, self.beta, self.demos, self.rng, self.width = q_net, float(beta), demos, rng, int(width)
        self.agree = [0, 0]

    def predict(self, observation: dict[str, np.ndarray], state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, None]:
        cand, mask = np.asarray(observation[CANDIDATES]), np.asarray(observation[ACTION_MASK])
        rule = rule_actions(cand, mask)
        cand = np.array(cand[..., :self.width], dtype=np.float32)        # a copy: the play reuses its arrays
        self.demos.candidates.append(cand)
        self.demos.mask.append(mask.astype(np.int8))
        self.demos.actions.append(rule)
        if self.beta >= 1.0:
            return rule, None
        with th.no_grad():
            q = self.q_net({CANDIDATES: th.as_tensor(cand), ACTION_MASK: th.as_tensor(mask, dtype=th.float32)})
        own = q.argmax(dim=1).numpy()
        self.agree[0] += int(np.sum(own == rule))
        self.agree[1] += own.size
        return np.where(self.rng.random(own.size) < self.beta, rule, own), None


def play(upper: Any, lower: Any, config: ScenarioConfig, seeds: list[int], horizon: int) -> np.ndarray:
    """Play the hierarchy on the worlds of ``seeds`` (one batched engine); outcomes (n,)."""
    engine = SwarmEngine(config, n_worlds=len(seeds))
    engine.seed(list(seeds))
    policy = HierarchicalPolicy(upper, lower, interaction_step=horizon, refresh_on_loss=True, lean=False,
                                features="extended")
    run_episode(policy, engine)
    return engine.outcome.copy()


def fit(q_net: th.nn.Module, optimizer: th.optim.Optimizer, demos: Demonstrations, updates: int, batch_size: int,
        margin: float, rng: np.random.Generator) -> float:
    """``updates`` gradient steps of the large-margin loss on batches of ``demos``; the last loss."""
    cand, mask, act = demos.arrays()
    cand_t, mask_t, act_t = th.as_tensor(cand), th.as_tensor(mask, dtype=th.float32), th.as_tensor(act)
    loss = th.zeros(())
    for _ in range(updates):
        idx = th.as_tensor(rng.integers(0, len(act), size=min(batch_size, len(act))))
        q, valid = q_net.q_values({CANDIDATES: cand_t[idx], ACTION_MASK: mask_t[idx]})
        loss = large_margin_loss(q, valid, act_t[idx], margin)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    return float(loss.detach())


def imitate_upper(scenario: str | ScenarioConfig = "V10", lower: Any = None, seed: int = 0, iterations: int = 5,
                  games: int = 64, updates: int = 2000, batch_size: int = 256, margin: float = 1.0,
                  learning_rate: float = 1e-3, beta: float = 0.5, horizon: int = H_MIN,
                  out_dir: str | Path | None = None, verbose: int = 0,
                  hyperparams: dict[str, Any] | None = None,
                  tensorboard_log: str | Path | None = None,
                  progress: Callable[[int], None] | None = None,
                  features: str = "extended") -> tuple[IMVEDQN, list[dict[str, float]]]:
    """DAgger of the threshold rule into an IMVEDQN (module docstring).

    :param lower: the lower layer the games are played with (default: the interception teacher).
    :param iterations: DAgger iterations after the rule's own games (iteration 0).
    :param games: games per iteration (one batched engine).
    :param updates: gradient steps after each iteration, on all decisions recorded so far.
    :param beta: the rule's share of the play decays as ``beta ** k`` at iteration k.
    :param horizon: H of the games (ITM passes its floor h_min of eq. 21, the cadence it plays at most).
    :param out_dir: where :func:`write_outputs` writes (None: nothing is written).
    :param tensorboard_log: TensorBoard folder of the iterations' ``imitation/*`` scalars (None: none).
    :param progress: called with the iterations done (of ``iterations + 1``) after each one.
    :param features: the learner's candidate rows, ``"extended"`` or ``"paper"`` (the rule reads
        the extended rows either way).
    :return: the model and one row of statistics per iteration.
    """
    for name, v in (("iterations", iterations), ("games", games), ("updates", updates), ("batch_size", batch_size),
                    ("horizon", horizon)):
        check_int(name, v, minimum=0 if name in ("iterations", "updates") else 1)
    if not (0.0 <= beta <= 1.0):
        raise ValueError(f"beta must be in [0, 1], got {beta!r}")
    if not (margin > 0.0 and learning_rate > 0.0):
        raise ValueError(f"margin and learning_rate must be > 0, got {margin!r}, {learning_rate!r}")
    cfg = resolve(scenario)
    th.set_num_threads(1)
    th.manual_seed(seed)
    if lower is None:
        from agents.lower.teachers import InterceptPursuit

        lower = InterceptPursuit.for_scenario(cfg)
    width = feature_dim(features)
    env = gym.make("SwarmAlloc-v0", scenario=cfg, features=features)
    model = IMVEDQN("SwarmQPolicy", env, seed=seed, **{**PRETRAIN_DEFAULTS, **(hyperparams or {})})
    q_net = model.policy.q_net
    optimizer = th.optim.Adam(q_net.parameters(), lr=learning_rate)
    rng = np.random.default_rng(seed)
    demos, stats = Demonstrations(), []
    logger = None
    if tensorboard_log is not None:
        from stable_baselines3.common.logger import configure

        logger = configure(str(tensorboard_log), ["tensorboard"])
    for k in range(iterations + 1):
        if stop_requested():                     # Ctrl-C: stop between iterations, write nothing
            raise Interrupted("the upper layer's imitation (phase 1)")
        seeds = [IMITATION_SEED + 1000 * seed + games * k + g for g in range(games)]
        upper = DAggerUpper(q_net, beta ** k if k else 1.0, demos, rng, width)
        outcome = play(upper, lower, cfg, seeds, horizon)
        loss = fit(q_net, optimizer, demos, updates, batch_size, margin, rng)
        row = dict(iteration=k, beta=upper.beta, decisions=len(demos), win_rate=float(np.mean(outcome > 0)),
                   agreement=upper.agree[0] / max(upper.agree[1], 1), loss=loss)
        stats.append(row)
        if logger is not None:
            for key in ("win_rate", "agreement", "loss", "decisions", "beta"):
                logger.record(f"imitation/{key}", row[key])
            logger.dump(step=k)
        if verbose:
            print("imitation " + " ".join(f"{key}={val:.4g}" for key, val in row.items()), flush=True)
        if progress is not None:
            progress(k + 1)
    model.q_net_target.load_state_dict(q_net.state_dict())
    if out_dir is not None:
        write_outputs(Path(out_dir), model, stats)
    return model, stats


def write_outputs(out: Path, model: IMVEDQN, stats: list[dict[str, float]]) -> None:
    """``model.zip``, ``imitation.csv`` (one row per iteration) and its learning curve (the games'
    win rate per DAgger iteration, the counterpart of Fig. 4a), each written atomically."""
    from agents.common import plots

    out.mkdir(parents=True, exist_ok=True)
    atomic_write(out / "model.zip", lambda tmp: model.save(tmp))
    plots.write_csv(out / "imitation.csv", list(stats[0]), [list(r.values()) for r in stats])
    plots.save_learning_curve(out / "learning_curve.png", [100.0 * r["win_rate"] for r in stats], 1,
                              "W.R. % of the iteration's games", "Upper pre-training: DAgger of the threshold rule")

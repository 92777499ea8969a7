"""Can the upper Q-network learn the expert system's allocation rules? DQfD on demonstrations.

A measured dead end (docs/notebook/2026-12-20-clone-expert-allocation.md); kept so that
the measurement can be rerun:

    python -m bench.upper_clone --root runs/abl --scenario V10 --seeds 0 1 2 --updates 8000

The upper pre-training of Algorithm 1 (lines 1-5) maximises the static reward of eq. 4, which
ranks the seeds' allocations in reverse of how often they win
(docs/notebook/2026-12-20-seed-swap.md). The expert system's allocation rules
(:func:`agents.baselines.expert.rule_based_allocation`) win more over the same lower layers. This
module teaches them to phase 1's Q-network (DQfD, Hester et al., 2018, as its pre-training does): on rounds of
SwarmAlloc-v0 allocated by the rules, the loss is eq. 5's double-DQN TD loss on the demonstrated
transitions plus ``margin_coef`` times the large-margin loss towards the demonstrated action
(:func:`agents.upper.anchor.large_margin_loss`). The TD term keeps Q on eq. 4's scale, so that
cross-training's TD targets start where the pre-training left them; the margin term puts the
rules' choice first.

The rules decide a round jointly (threat order, coverage, reinforcement), and a round of
SwarmAlloc-v0 asks the pursuers one by one: the demonstrated action of a pursuer is its evader in
the rules' allocation of the state the round starts from.

``--root`` holds ``bench.learning``'s pre-trained folders ``pre_SCENARIO_paper_sS``; each seed's
phase-1 network is cloned into a copy ``pre_SCENARIO_clone-TAG_sS`` and played with its own
pre-trained lower layer (H = 16, re-allocating on a lost target) on the fixed instances.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th

import swarm_gym  # noqa: F401  (registers the envs)
from agents.upper.anchor import large_margin_loss
from agents.upper.policies import ACTION_MASK, CANDIDATES
from swarm_gym.scenario import ScenarioConfig, resolve
from swarm_gym.validation import check_int


@dataclass
class Demonstrations:
    """Demonstrated allocation steps: observations (N, J, F) and masks (N, J) before and after
    each step, the demonstrated action (N,), eq. 4's reward (N,) and whether the round ended (N,)."""

    candidates: np.ndarray
    mask: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    next_candidates: np.ndarray
    next_mask: np.ndarray
    dones: np.ndarray

    def __len__(self) -> int:
        return int(self.actions.shape[0])

    def batch(self, idx: np.ndarray, device: th.device | str = "cpu") -> tuple[dict[str, th.Tensor], ...]:
        """(observations, next observations) as Q-network inputs, with the rows ``idx``."""
        def obs(c: np.ndarray, m: np.ndarray) -> dict[str, th.Tensor]:
            return {CANDIDATES: th.as_tensor(c[idx], device=device),
                    ACTION_MASK: th.as_tensor(m[idx].astype(np.float32), device=device)}
        return obs(self.candidates, self.mask), obs(self.next_candidates, self.next_mask)


def demonstrated_action(rules: np.ndarray, pursuer: int, mask: np.ndarray) -> int:
    """The rules' evader for ``pursuer``; the first valid one where the rules give none in play."""
    j = int(rules[pursuer])
    if 0 <= j < mask.shape[0] and mask[j]:
        return j
    return int(np.flatnonzero(mask)[0])


def expert_demonstrations(scenario: str | ScenarioConfig = "V10", rounds: int = 2000, seed: int = 0,
                          random_start: int = 150, **env_kwargs: Any) -> Demonstrations:
    """Rounds of SwarmAlloc-v0 allocated by the expert system's rules.

    :param scenario: preset name or ScenarioConfig.
    :param rounds: allocation rounds (each of I steps, fewer when pursuers are out of play).
    :param seed: seed of the instances drawn.
    :param random_start: SwarmAlloc-v0's ``random_start`` (mid-game rounds, as the pre-training's).
    """
    from agents.baselines.expert import rule_based_allocation

    check_int("rounds", rounds)
    env = gym.make("SwarmAlloc-v0", scenario=resolve(scenario), random_start=random_start, **env_kwargs)
    base = env.unwrapped
    seeds = np.random.default_rng(seed).integers(0, 2**31 - 1, rounds)
    rows: dict[str, list[Any]] = {k: [] for k in Demonstrations.__dataclass_fields__}
    for s in seeds:
        obs, info = env.reset(seed=int(s))
        rules = rule_based_allocation(base.engine)[0]
        done = False
        while not done:
            a = demonstrated_action(rules, int(info["pursuer"]), obs[ACTION_MASK].astype(bool))
            nxt, r, term, trunc, info = env.step(a)
            done = bool(term or trunc)
            for k, v in (("candidates", obs[CANDIDATES]), ("mask", obs[ACTION_MASK]), ("actions", a),
                         ("rewards", r), ("next_candidates", nxt[CANDIDATES]), ("next_mask", nxt[ACTION_MASK]),
                         ("dones", float(term))):
                rows[k].append(v)
            obs = nxt
    env.close()
    out = {k: np.asarray(v) for k, v in rows.items()}
    return Demonstrations(candidates=out["candidates"].astype(np.float32), mask=out["mask"].astype(bool),
                          actions=out["actions"].astype(np.int64), rewards=out["rewards"].astype(np.float32),
                          next_candidates=out["next_candidates"].astype(np.float32),
                          next_mask=out["next_mask"].astype(bool), dones=out["dones"].astype(np.float32))


def agreement(model: Any, demos: Demonstrations) -> float:
    """Fraction of demonstrated steps where the model's greedy action is the demonstrated one."""
    obs, _ = demos.batch(np.arange(len(demos)), model.device)
    with th.no_grad():
        greedy = model.q_net(obs).argmax(dim=1).cpu().numpy()
    return float(np.mean(greedy == demos.actions))


def clone_allocation(model: Any, demos: Demonstrations, updates: int = 4000, batch_size: int = 120,
                     margin: float = 0.5, margin_coef: float = 1.0, learning_rate: float | None = None,
                     seed: int = 0) -> dict[str, float]:
    """DQfD on the demonstrations: eq. 5's TD loss plus ``margin_coef`` x the large-margin loss.

    Updates ``model`` (an :class:`~agents.upper.IMVEDQN`) in place with its optimizer, its
    gradient clipping and a Polyak update of its target network at its ``tau`` after each step.

    :param learning_rate: the optimizer's learning rate while cloning (None: the model's).
    :return: the last 100 updates' mean TD and margin losses and the agreement with the rules.
    """
    from stable_baselines3.common.utils import polyak_update

    check_int("updates", updates, minimum=0)
    check_int("batch_size", batch_size)
    if not (margin >= 0 and margin_coef >= 0):
        raise ValueError(f"margin and margin_coef must be >= 0, got {margin!r}, {margin_coef!r}")
    if len(demos) == 0:
        raise ValueError("demos is empty")
    rng = np.random.default_rng(seed)
    dev = model.device
    rewards = th.as_tensor(demos.rewards, device=dev)
    dones = th.as_tensor(demos.dones, device=dev)
    actions = th.as_tensor(demos.actions, device=dev)
    if learning_rate is not None:
        for group in model.policy.optimizer.param_groups:
            group["lr"] = learning_rate
    model.policy.set_training_mode(True)
    td_hist, margin_hist = [], []
    for _ in range(updates):
        idx = rng.integers(0, len(demos), batch_size)
        obs, nxt = demos.batch(idx, dev)
        with th.no_grad():
            target = rewards[idx] + (1 - dones[idx]) * model.gamma * model._value(nxt)
        q_all, valid = model.q_net.q_values(obs)
        td = model._regression(q_all.gather(1, actions[idx].reshape(-1, 1)).squeeze(1), target).mean()
        lm = large_margin_loss(q_all, valid, actions[idx], margin)
        loss = td + margin_coef * lm
        model.policy.optimizer.zero_grad()
        loss.backward()
        th.nn.utils.clip_grad_norm_(model.policy.parameters(), model.max_grad_norm)
        model.policy.optimizer.step()
        polyak_update(model.q_net.parameters(), model.q_net_target.parameters(), model.tau)
        td_hist.append(td.item())
        margin_hist.append(lm.item())
    model.policy.set_training_mode(False)
    return dict(td_loss=float(np.mean(td_hist[-100:])) if td_hist else float("nan"),
                margin_loss=float(np.mean(margin_hist[-100:])) if margin_hist else float("nan"),
                agreement=agreement(model, demos))


def clone_pretrained(path: str | Path, scenario: str | ScenarioConfig = "V10", seed: int = 0, rounds: int = 2000,
                     random_start: int = 150, **clone_kwargs: Any) -> dict[str, float]:
    """Phase 1's saved upper layer at ``path``, taught the rules (:func:`clone_allocation`) and
    saved back atomically, with its statistics in ``clone.json`` beside it.

    The demonstrations are drawn from instance seeds of their own (``seed``), not the pre-training's pool.
    """
    from agents.deploy.model_files import load_layer
    from swarm_gym.io import atomic_write, atomic_write_text

    path = Path(path)
    model = load_layer(path, "upper")
    demos = expert_demonstrations(scenario, rounds=rounds, seed=seed + 7919, random_start=random_start)
    before = agreement(model, demos)
    stats = {"agreement_before": before, **clone_allocation(model, demos, seed=seed, **clone_kwargs),
             "demonstrations": len(demos)}
    atomic_write(path, lambda tmp: model.save(tmp))
    atomic_write_text(path.with_name("clone.json"), json.dumps(stats, indent=2))
    return stats


def main() -> None:
    from bench._common import learning_parser
    from bench.itm_batched import pretrained_wins

    p = learning_parser(__doc__, out=False)
    p.add_argument("--rounds", type=int, default=2000)
    p.add_argument("--updates", type=int, default=8000)
    p.add_argument("--learning-rate", type=float, default=None)
    args = p.parse_args()
    th.set_num_threads(1)
    root, sc = Path(args.root), args.scenario
    tag = f"clone-{args.rounds}x{args.updates}" + ("" if args.learning_rate is None else f"-lr{args.learning_rate:g}")
    for s in args.seeds:
        src, dst = root / f"pre_{sc}_paper_s{s}", root / f"pre_{sc}_{tag}_s{s}"
        if not (dst / "upper_pretrain" / "clone.json").exists():
            shutil.rmtree(dst, ignore_errors=True)
            shutil.copytree(src, dst, ignore=shutil.ignore_patterns("cross", "tb", "wins_*"))
            clone_pretrained(dst / "upper_pretrain" / "model.zip", sc, seed=s, rounds=args.rounds,
                             updates=args.updates, learning_rate=args.learning_rate)
        stats = json.loads((dst / "upper_pretrain" / "clone.json").read_text())
        before = 100 * pretrained_wins(src, sc, args.instances, refresh_on_loss=True).mean()
        after = 100 * pretrained_wins(dst, sc, args.instances, refresh_on_loss=True).mean()
        print(f"seed {s}: agreement with the rules {stats['agreement_before']:.2f} -> {stats['agreement']:.2f}; "
              f"W.R. {before:.1f}% -> {after:.1f}%", flush=True)


if __name__ == "__main__":
    main()

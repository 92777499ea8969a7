"""Evaluation of the upper layer alone: the learned allocation's eq. 43 against the exact optimum,
sequential greedy and random allocation on fixed instances (the pre-training table of
docs/notebook/2026-12-13-upper-pretraining.md)."""

from __future__ import annotations

from typing import Any

import numpy as np

from agents.evaluation.table import markdown_table
from agents.upper.solvers import solve_exact, solve_greedy, solve_random
from swarm_gym import rewards as R
from swarm_gym.constants import MAX_INSTANCES, UPPER_EVAL_SEED
from swarm_gym.engine import SwarmEngine
from swarm_gym.observe import alloc_features, capture_matrix
from swarm_gym.scenario import ScenarioConfig, resolve
from swarm_gym.validation import check_int


def instance_engine(scenario: str | ScenarioConfig, seeds: list[int] | np.ndarray) -> SwarmEngine:
    """A batched engine whose world b is the instance ``SwarmAlloc-v0.reset(seed=seeds[b])`` draws."""
    cfg = resolve(scenario)
    eng = SwarmEngine(cfg, n_worlds=len(seeds))
    eng.seed([int(s) for s in seeds])
    eng.reset()
    return eng


def learned_allocation(model: Any, engine: SwarmEngine) -> np.ndarray:
    """Roll the model's greedy policy through one allocation round in every world at once.

    :return: allocation (B, I, J) bool.
    """
    b, n_i, n_j = engine.n_worlds, engine.n_pursuers, engine.n_evaders
    q = capture_matrix(engine)
    alloc = np.zeros((b, n_i, n_j), dtype=bool)
    for i in range(n_i):                                   # the round is sequential by definition
        feats, mask = alloc_features(engine, np.full(b, i), alloc, q)
        act, _ = model.predict({"candidates": feats, "action_mask": mask}, deterministic=True)
        act = np.asarray(act).reshape(b)
        if not mask[np.arange(b), act].all():
            raise ValueError("the model chose a masked evader")
        alloc[np.arange(b), i, act] = True
    return alloc


def evaluate_allocation(model: Any, scenario: str | ScenarioConfig = "V10", n_instances: int = 100,
                        seed: int = UPPER_EVAL_SEED) -> dict[str, dict[str, float]]:
    """Eq. 43 of the learned, exact, greedy and random allocations on ``n_instances`` fixed instances.

    :return: per method: ``effectiveness`` (mean E), ``ratio`` (mean of E / E_opt), ``min_ratio``,
        ``optimal`` (fraction of instances within 1e-9 of the optimum), ``gap_closed`` (mean E minus
        random's, over the exact optimum's minus random's: how much of the room above random is used).
    """
    check_int("n_instances", n_instances, maximum=MAX_INSTANCES)
    seeds = seed + np.arange(n_instances)
    eng = instance_engine(scenario, seeds)
    q = capture_matrix(eng)
    vmax = eng.e_vmax
    rng = np.random.default_rng(seed)
    values: dict[str, np.ndarray] = {
        "exact": np.array([solve_exact(q[b], vmax)[0] for b in range(n_instances)]),
        "learned (IMVEDQN)": R.effectiveness(q, learned_allocation(model, eng), vmax),
        "greedy": np.array([solve_greedy(q[b], vmax)[0] for b in range(n_instances)]),
        "random": np.array([solve_random(q[b], vmax, rng=rng)[0] for b in range(n_instances)]),
    }
    opt, rand = values["exact"], values["random"]
    room = float(opt.mean() - rand.mean())
    return {k: {"effectiveness": float(v.mean()), "ratio": float(np.mean(v / opt)),
                "min_ratio": float(np.min(v / opt)), "optimal": float(np.mean(v >= opt - 1e-9)),
                "gap_closed": float((v.mean() - rand.mean()) / room) if room > 0 else float("nan")}
            for k, v in values.items()}


def allocation_table(results: dict[str, dict[str, float]], title: str = "") -> str:
    """Markdown table of :func:`evaluate_allocation`."""
    headers = ["allocation", "mean E (eq. 43)", "mean % of exact optimum", "worst %", "instances at optimum",
               "% of the random-to-optimum gap closed"]
    rows = [[name, f"{r['effectiveness']:.4f}", f"{100 * r['ratio']:.2f}", f"{100 * r['min_ratio']:.2f}",
             f"{100 * r['optimal']:.0f}%", f"{100 * r['gap_closed']:.1f}"] for name, r in results.items()]
    lines = [f"**{title}**", ""] if title else []
    return "\n".join([*lines, *markdown_table(headers, rows, right_align=True)])

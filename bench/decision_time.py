"""Decision time Ti. per episode (paper Sec. V-B, Tables II-III) of UQ-HRL and the scripted policies.

Ti. is the paper's definition: the wall seconds of all pursuers' target-allocation and
path-planning decisions in one episode (building their observations and calling the policies),
the simulator excluded (:mod:`agents.evaluation.evaluate`). Each instance runs alone (B = 1, as the paper
measures it); the table gives the mean over the instances, the mean episode length, Ti. scaled to
a full 300-step episode (the decision-time targets are per 300-step episode), and the paper's UQ-HRL
figure beside it with the ratio paper / ours. The paper's figures come from a desktop i7, ours from
this machine in this run, so the ratio is the comparison, not the absolute numbers.

Rows:

- ``stand_still``, ``nearest_chase``, ``greedy_pursuit``: the scripted policies of
  :mod:`swarm_gym.policies`.
- ``uq_hrl_untrained``: the UQ-HRL decision path with random networks in the shapes the quick
  ITM preset trains (the size-free masked Q-network [64, 64] above with the 5-member ensemble that
  sets H by eq. 21 once per round, MADDPG actors [64, 64] shared by ability level with the residual
  head below), through
  the lean inference of :mod:`agents.inference` (what :class:`HierarchicalPolicy` uses for SB3
  models): decision time does not depend on the weights, so this row is measured even when no
  trained model is at hand.
- ``uq_hrl_untrained_fixed_h``: the same with H fixed at H_FIXED = 16 (no ensemble call).
- ``uq_hrl_untrained_sb3``: the same networks as ``uq_hrl_untrained`` through SB3's ``predict``
  (``HierarchicalPolicy(lean=False)``, which re-sets training mode, re-checks and converts the
  observation on every call): the share of Ti. that is SB3's wrapper and torch's per-call overhead.
- ``uq_hrl``: the trained models given with ``--upper`` / ``--lower`` (SB3 ``.zip``).

More policies: add a factory ``config -> policy`` to :data:`POLICIES` (or pass ``extra`` to
:func:`run`); any object with ``reset(engine)``, ``step(engine)`` and ``decision_seconds`` works.

Run: ``python -m bench.decision_time`` (writes ``results/bench/decision_time.md``);
``--quick`` for fewer instances and sizes.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from agents.evaluation.evaluate import evaluate, hierarchical_from_paths
from agents.evaluation.scripted import SCRIPTED
from agents.hrl.episode import SwarmPolicy
from agents.hrl.policy import HierarchicalPolicy, ensemble_h_fn
from bench._common import environment_lines, markdown_table, set_threads, write_result
from swarm_gym.constants import EVAL_SEED, H_FIXED
from swarm_gym.scenario import ScenarioConfig, preset

SIZES = ("V10", "V15", "V20", "V25", "V30", "V35")
#: the paper's UQ-HRL Ti. (s): Table II (V10-V20) and Table III (V25-V35), by number of obstacles
PAPER_TI = {
    4: {"V10": 0.87, "V15": 1.22, "V20": 1.87, "V25": 2.41, "V30": 3.05, "V35": 4.20},
    8: {"V25": 2.88, "V30": 3.61, "V35": 4.93},
}
#: the decision-time targets for Ti. per 300-step episode on this machine (s)
TARGETS = {"V10": 0.09, "V35": 0.5}
FULL_EPISODE = 300

PolicyFactory = Callable[[ScenarioConfig], SwarmPolicy]


def _untrained_models(ensemble: bool) -> tuple[Any, Any]:
    """UQ-HRL's networks with random weights in the shapes the quick ITM preset trains on V10: the
    size-free masked Q-network ([64, 64], mean/max pooling), the ensemble of the eq. 21 H (5
    members of (64, 64)) when ``ensemble``, and MADDPG actors shared by ability level ([64, 64], the
    residual head that ``pretrain_lower`` trains by default)."""
    import gymnasium as gym
    import torch as th
    from gymnasium import spaces

    from agents.itm.config import ITMConfig
    from agents.lower.policies import MADDPGPolicy
    from agents.upper import IMVEDQN
    from agents.upper.policies import SwarmQPolicy
    from swarm_gym.envs.alloc import alloc_spaces

    th.manual_seed(0)
    itm = ITMConfig()
    if ensemble:
        upper: Any = IMVEDQN("SwarmQPolicy", gym.make("SwarmAlloc-v0", scenario="V10"), use_ensemble=True, seed=0,
                             truncation_kwargs=itm.truncation, ensemble_kwargs=itm.ensemble,
                             policy_kwargs=itm.upper_kwargs["policy_kwargs"], learning_starts=10 ** 9, device="cpu")
    else:
        obs_space, act_space = alloc_spaces(preset("V10"))
        upper = SwarmQPolicy(obs_space, act_space, lambda _: 1e-3, **itm.upper_kwargs["policy_kwargs"])
    from agents.lower.pretrain import RESIDUAL_SCALE

    lower = MADDPGPolicy(spaces.Box(-10, 10, (10, 16), np.float32), spaces.Box(-1, 1, (10, 2), np.float32),
                         lambda _: 1e-3, share_actor="level", action_head="residual", residual_scale=RESIDUAL_SCALE)
    with th.no_grad():                   # the residual head starts at zero; time a non-trivial correction
        lower.actor.layers[-1].weight.normal_(0.0, 0.1)
    return upper, lower


def untrained_uq_hrl(config: ScenarioConfig) -> HierarchicalPolicy:
    """UQ-HRL's decision path with trained-shape random networks (built for V10, acting on
    ``config``'s size), H from the ensemble (eq. 21), through the lean inference of :mod:`agents.inference`."""
    upper, lower = _untrained_models(ensemble=True)
    return HierarchicalPolicy(upper, lower, h_fn=ensemble_h_fn(upper))


def untrained_uq_hrl_sb3(config: ScenarioConfig) -> HierarchicalPolicy:
    """:func:`untrained_uq_hrl` through SB3's ``predict`` (``lean=False``): what the wrapper costs."""
    upper, lower = _untrained_models(ensemble=True)
    return HierarchicalPolicy(upper, lower, h_fn=ensemble_h_fn(upper, lean=False), lean=False)


def untrained_uq_hrl_fixed_h(config: ScenarioConfig) -> HierarchicalPolicy:
    """:func:`untrained_uq_hrl` with H fixed at H_FIXED (no ensemble call per round)."""
    upper, lower = _untrained_models(ensemble=False)
    return HierarchicalPolicy(upper, lower, interaction_step=H_FIXED)


POLICIES: dict[str, PolicyFactory] = {name: (lambda _cfg, f=f: f()) for name, f in SCRIPTED.items()}
POLICIES["uq_hrl_untrained"] = untrained_uq_hrl
POLICIES["uq_hrl_untrained_fixed_h"] = untrained_uq_hrl_fixed_h
POLICIES["uq_hrl_untrained_sb3"] = untrained_uq_hrl_sb3


def measure(factory: PolicyFactory, scenario: str, n_instances: int, seed: int) -> dict[str, float]:
    """Ti. per episode (B = 1 per instance) and the episode lengths, after one untimed warm-up
    episode (on another instance) that loads the compiled kernels and fills the caches."""
    cfg = preset(scenario)
    policy = factory(cfg)
    evaluate(policy, preset(scenario, max_steps=20), 1, seed=seed - 1, batched=False)
    res = evaluate(policy, cfg, n_instances, seed=seed, batched=False)
    ti, steps = res.decision_time, res.steps.astype(np.float64)
    return {"ti": float(ti.mean()), "ti_sd": float(ti.std(ddof=1)) if ti.size > 1 else 0.0,
            "steps": float(steps.mean()), "ti300": float(np.mean(ti / steps) * FULL_EPISODE),
            "wr": res.win_rate}


def run(sizes: Sequence[str] = SIZES, n_instances: int = 10, seed: int = EVAL_SEED,
        policies: Sequence[str] | None = None, extra: dict[str, PolicyFactory] | None = None,
        n_obstacles: int = 4) -> list[dict[str, Any]]:
    """One row per (policy, size)."""
    table = dict(POLICIES)
    table.update(extra or {})
    names = list(table) if policies is None else list(policies)
    unknown = [n for n in names if n not in table]
    if unknown:
        raise ValueError(f"unknown policies {unknown}; known: {', '.join(table)}")
    rows = []
    for size in sizes:                   # the policies of one size back to back: the same machine load
        for name in names:
            scen = size if n_obstacles == 4 else f"{size}-O{n_obstacles}"
            m = measure(table[name], scen, n_instances, seed)
            paper = PAPER_TI.get(n_obstacles, {}).get(size)
            rows.append({"policy": name, "scenario": scen, **m, "paper": paper,
                         "ratio": (paper / m["ti300"]) if paper else None, "target": TARGETS.get(size)})
            print(f"{name:18s} {scen:7s} Ti {m['ti']:.4f} s/episode ({m['steps']:.0f} steps), "
                  f"{m['ti300']:.4f} s per 300 steps", flush=True)
    order = {n: k for k, n in enumerate(names)}
    return sorted(rows, key=lambda r: order[r["policy"]])


def lean_speedups(rows: list[dict[str, Any]]) -> dict[str, float]:
    """Per scenario: Ti. through SB3's predict / Ti. through the lean inference (same networks)."""
    by = {(r["policy"], r["scenario"]): r["ti300"] for r in rows}
    return {sc: by[("uq_hrl_untrained_sb3", sc)] / by[("uq_hrl_untrained", sc)]
            for (pol, sc) in by if pol == "uq_hrl_untrained" and ("uq_hrl_untrained_sb3", sc) in by}


def to_markdown(rows: list[dict[str, Any]], n_instances: int, seed: int, header: list[str]) -> str:
    cells = []
    for r in rows:
        target = r["target"]
        meets = "-" if target is None else ("yes" if r["ti300"] <= target else "no")
        cells.append([r["policy"], r["scenario"], f"{r['ti']:.4f} +- {r['ti_sd']:.4f}", f"{r['steps']:.0f}",
                      f"{r['ti300']:.4f}", "-" if r["paper"] is None else f"{r['paper']:.2f}",
                      "-" if r["ratio"] is None else f"{r['ratio']:.1f}x",
                      "-" if target is None else f"<= {target} ({meets})", f"{r['wr']:.0f}"])
    body = markdown_table(["policy", "scenario", "Ti. (s/episode, mean +- sd)", "steps", "Ti. per 300 steps (s)",
                           "paper UQ-HRL Ti. (s)", "paper / ours", "target", "W.R. (%)"], cells)
    notes = [
        "", f"{n_instances} instances per row (seeds {seed}..{seed + n_instances - 1}), each alone in its engine "
        "(B = 1), after one untimed 20-step warm-up episode per row. "
        "Ti.: allocation + planning decisions of all pursuers in one episode, simulator excluded. "
        "Episodes end when decided, so Ti. per 300 steps scales each episode's Ti. to the full horizon; "
        "'paper / ours' compares the paper's UQ-HRL figure (desktop i7) with this row's Ti. per 300 steps. "
        "uq_hrl_untrained*: the UQ-HRL decision path with random weights in the trained shapes (timing only; "
        "its W.R. means nothing); *_sb3 through SB3's predict, the others through agents.inference.",
    ]
    speed = lean_speedups(rows)
    if speed:
        notes += ["", "Lean inference vs SB3's predict (uq_hrl_untrained_sb3 / uq_hrl_untrained, Ti. per 300 steps): "
                  + ", ".join(f"{sc} {x:.1f}x" for sc, x in speed.items()) + "."]
    return "\n".join(header + ["", body] + notes) + "\n"


def main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default=",".join(SIZES))
    ap.add_argument("--n-instances", type=int, default=10)
    ap.add_argument("--seed", type=int, default=EVAL_SEED)
    ap.add_argument("--obstacles", type=int, default=4, choices=(4, 8))
    ap.add_argument("--policies", default=None, help=f"comma-separated subset of {', '.join(POLICIES)}")
    ap.add_argument("--upper", default=None, help="trained upper model (.zip): adds the uq_hrl row")
    ap.add_argument("--lower", default=None, help="trained lower model (.zip): adds the uq_hrl row")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--quick", action="store_true", help="3 instances, V10 and V35 only")
    ap.add_argument("--out", default=None, help="markdown path (default results/bench/decision_time.md)")
    args = ap.parse_args(argv)
    set_threads(args.threads)
    import torch as th

    print(f"torch threads: {th.get_num_threads()}")
    sizes = ["V10", "V35"] if args.quick else [s.strip().upper() for s in args.sizes.split(",") if s.strip()]
    n = 3 if args.quick else args.n_instances
    extra: dict[str, PolicyFactory] = {}
    policies = None if args.policies is None else [p.strip() for p in args.policies.split(",") if p.strip()]
    if args.upper or args.lower:
        extra["uq_hrl"] = lambda _cfg: hierarchical_from_paths(args.upper, args.lower)
        if policies is not None and "uq_hrl" not in policies:
            policies.append("uq_hrl")
    start = time.perf_counter()
    rows = run(sizes, n, args.seed, policies, extra, args.obstacles)
    header = environment_lines("Decision time Ti. per episode", argv=[sys.argv[0], *(argv or sys.argv[1:])])
    header.append(f"- wall time of the benchmark: {time.perf_counter() - start:.0f} s")
    text = to_markdown(rows, n, args.seed, header)
    print(text)
    path = write_result("decision_time", text, args.out)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()

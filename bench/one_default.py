"""What the one default of each upper-layer setting changed: every path that used a default that
disagreed with the trained method's, run with the old value and with the new one.

- ``eps``: an IMVEDQN built with its own defaults (no ``exploration_final_eps``: 0.05 before, 0.02
  now) trained on SwarmAlloc-v0 for ``--rounds`` allocation rounds (E_pu, the paper's 300), its
  greedy allocation then scored against eq. 43's optimum on ``--instances`` held-out instances
  (:func:`agents.evaluation.upper.evaluate_allocation`). The same seeds for both values.
- ``zoo``: the SwarmHRL-v0 section of ``zoo_configs/imvedqn.yml`` (``imve_starts`` 500 and a
  (128, 128) ensemble before, 20 and (64, 64) now) for ``--zoo-steps`` upper decisions: the
  decision at which the IMVE loss switched on, the seconds per decision, the ensemble's size and
  V-hat (eq. 20) on replayed pairs at the end, with the IMVE horizon N (eq. 23) and weight w-hat
  (eq. 28) it gives there (the zoo run has no callback that sets H: it stays the scenario's).
- ``caps``: an ITM config whose ``upper_kwargs`` leaves out ``buffer_size`` or ``learning_starts``
  (only a hand-written dict does; the default names both): the upper replay capacity of
  cross-training (capped at 50,000 before, at IMVEDQN's 100,000 now) and the stored transitions at
  which the ensemble callback first trains (120 before, the model's own ``learning_starts``, 200,
  now), per preset and swarm size. Computed, not trained.

Usage: ``python -m bench.one_default [--seeds 0 1 2] [--rounds 300] [--zoo-steps 800]``
(writes ``results/bench/one_default.md``)
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
import yaml
from stable_baselines3.common.callbacks import BaseCallback

import swarm_gym  # noqa: F401  (registers the envs)
import zoo_configs
from agents.evaluation.upper import evaluate_allocation
from agents.itm.config import PRESETS, make_config
from agents.itm.cross import cross_buffer_sizes
from agents.upper import IMVEDQN
from agents.upper.hyperparameters import UPPER_DEFAULTS
from bench._common import environment_lines, markdown_table, set_threads, write_result
from swarm_gym.scenario import resolve

#: the values the changed paths had before (agents/upper/imve_dqn.py, world_model.py, itm.py at e396612)
OLD = dict(exploration_final_eps=0.05, imve_starts=500, hidden_sizes=[128, 128], buffer_cap=50_000,
           min_transitions=120)


def eps_case(seeds: list[int], rounds: int, instances: int, scenario: str = "V10") -> list[list[object]]:
    """IMVEDQN(defaults) on SwarmAlloc-v0 with exploration_final_eps old and new."""
    cfg = resolve(scenario)
    rows: list[list[object]] = []
    for eps in (OLD["exploration_final_eps"], UPPER_DEFAULTS.exploration_final_eps):
        ratios, gaps = [], []
        for seed in seeds:
            model = IMVEDQN("SwarmQPolicy", gym.make("SwarmAlloc-v0", scenario=cfg), seed=seed,
                            exploration_final_eps=eps)
            model.learn(rounds * cfg.n_pursuers)
            res = evaluate_allocation(model, cfg, n_instances=instances)["learned (IMVEDQN)"]
            ratios.append(res["ratio"])
            gaps.append(res["gap_closed"])
        rows.append([eps, " ".join(f"{r:.4f}" for r in ratios), f"{np.mean(ratios):.4f}",
                     " ".join(f"{g:.3f}" for g in gaps), f"{np.mean(gaps):.3f}"])
    return rows


class ImveOn(BaseCallback):
    """Records the first decision at which IMVEDQN's IMVE loss is on (ensemble updates >= imve_starts)."""

    def __init__(self) -> None:
        super().__init__()
        self.first: int | None = None

    def _on_step(self) -> bool:
        m = self.model
        if self.first is None and m.num_timesteps > m.learning_starts and m.ensemble_updates >= m.imve_starts:
            self.first = int(m.num_timesteps)
        return True


def zoo_case(seed: int, steps: int) -> list[list[object]]:
    """The zoo's SwarmHRL-v0 section with imve_starts and the ensemble's widths old and new."""
    section: dict[str, Any] = yaml.safe_load(zoo_configs.path("imvedqn.yml").read_text())["SwarmHRL-v0"]
    section = {k: v for k, v in section.items() if k not in ("n_timesteps", "policy")}
    rows: list[list[object]] = []
    for label, imve_starts, hidden in (("before", OLD["imve_starts"], OLD["hidden_sizes"]),
                                       ("now", section["imve_starts"], section["ensemble_kwargs"]["hidden_sizes"])):
        kwargs = {**section, "imve_starts": imve_starts,
                  "ensemble_kwargs": {**section["ensemble_kwargs"], "hidden_sizes": hidden}}
        model = IMVEDQN("SwarmQPolicy", gym.make("SwarmHRL-v0", scenario="V10"), seed=seed, device="cpu", **kwargs)
        cb = ImveOn()
        t0 = time.perf_counter()
        model.learn(steps, callback=cb)
        seconds = time.perf_counter() - t0
        data = model.replay_buffer.sample(512)
        with th.no_grad():
            v = model.upper_model.uncertainty(data.observations["candidates"].float(),
                                              data.observations["action_mask"].float(), data.actions.reshape(-1))
        v_hat = v.numpy().astype(np.float64)
        params = sum(p.numel() for p in model.upper_model.parameters())
        rows.append([label, imve_starts, tuple(hidden), params, cb.first if cb.first is not None else f"> {steps}",
                     f"{1000 * seconds / steps:.1f}", f"{v_hat.mean():.3f}",
                     f"{np.mean(model.truncation.n(v_hat)):.2f}", f"{np.mean(model.truncation.w(v_hat)):.3f}"])
    return rows


def caps_case() -> list[list[object]]:
    """The upper replay capacity a cross-training run needs, against the old and the new cap."""
    rows: list[list[object]] = []
    for preset in PRESETS:
        for scenario in ("V10", "V15", "V20"):
            cfg = make_config(preset, scenario=scenario)
            sc = resolve(cfg.scenario, **cfg.overrides)
            args = (cfg.e_c, cfg.n_worlds, sc.max_steps, sc.n_pursuers, cfg.truncation_rule().h_min)
            bound = cross_buffer_sizes(*args, upper_cap=10**12)[1]
            rows.append([preset, scenario, cfg.e_c, bound, cross_buffer_sizes(*args, upper_cap=OLD["buffer_cap"])[1],
                         cross_buffer_sizes(*args, upper_cap=UPPER_DEFAULTS.buffer_size)[1]])
    return rows


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--rounds", type=int, default=300, help="SwarmAlloc-v0 rounds of the eps case (E_pu)")
    p.add_argument("--instances", type=int, default=100, help="held-out allocation instances")
    p.add_argument("--zoo-steps", type=int, default=800, help="upper decisions of the zoo case")
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    set_threads(1)
    lines = environment_lines("The paths that used a disagreeing default: before and now")
    lines += ["", "## IMVEDQN with its own defaults on SwarmAlloc-v0 (`exploration_final_eps`)", "",
              f"{args.rounds} rounds of V10, seeds {args.seeds}; E / E_opt and the gap closed above random on "
              f"{args.instances} held-out instances.", "",
              markdown_table(["exploration_final_eps", "E / E_opt per seed", "mean", "gap closed per seed", "mean"],
                             eps_case(args.seeds, args.rounds, args.instances))]
    lines += ["", "## zoo_configs/imvedqn.yml, SwarmHRL-v0 (`imve_starts`, the ensemble's widths)", "",
              f"V10, seed {args.seeds[0]}, {args.zoo_steps} upper decisions; V-hat, N and w-hat on 512 replayed "
              "pairs at the end.", "",
              markdown_table(["", "imve_starts", "hidden", "ensemble parameters", "IMVE on from decision",
                              "ms per decision", "mean V-hat", "mean N", "mean w-hat"],
                             zoo_case(args.seeds[0], args.zoo_steps))]
    lines += ["", "## ITM with `upper_kwargs` that leave out `buffer_size` (the upper replay capacity)", "",
              "The bound on a run's upper transitions (`cross_buffer_sizes`, uncapped), and the capacity with the "
              f"old cap ({OLD['buffer_cap']}) and the new one ({UPPER_DEFAULTS.buffer_size}). Without "
              f"`learning_starts` the ensemble callback first trains at {UPPER_DEFAULTS.learning_starts} stored "
              f"transitions (before: {OLD['min_transitions']}), where the Q-network's updates start.", "",
              markdown_table(["preset", "scenario", "E_c", "bound", "capacity before", "capacity now"], caps_case())]
    path = write_result("one_default", "\n".join(lines) + "\n", args.out)
    print("\n".join(lines))
    print(f"\nwrote {path}")


if __name__ == "__main__":
    main()

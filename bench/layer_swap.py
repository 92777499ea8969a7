"""Which layer separates UQ-HRL from the expert system? Every upper with every lower, same instances.

Uppers: the run's pre-trained IMVEDQN (``--run``/upper_pretrain), greedy allocation on eq. 43, the
expert system's allocation rules. Lowers: the run's pre-trained MADDPG (``--run``/lower_pretrain),
straight-line pursuit, lead pursuit, route interception from eq. 7 alone
(:class:`agents.lower.teachers.InterceptPursuit`), and the expert system's own motion rules on the
engine (which see every neighbour and obstacle). H = 16, with and without re-allocation when a target
leaves play. Writes ``--out``.md.

    python -m bench.layer_swap --run runs/itm --scenario V10 --instances 100
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from swarm_gym.constants import H_FIXED
from swarm_gym.io import atomic_write_text


class ExpertMotion:
    """A :class:`~agents.hrl.policy.HierarchicalPolicy`'s allocation schedule with the expert
    system's motion rules below it (a SwarmPolicy)."""

    def __init__(self, hierarchical: Any) -> None:
        from agents.baselines.expert import ExpertSystem

        self.hp, self.decision_seconds = hierarchical, 0.0
        self.expert = ExpertSystem()

    def reset(self, engine: Any) -> None:
        self.hp.reset(engine)

    def step(self, engine: Any) -> tuple[np.ndarray, np.ndarray]:
        _, alloc = self.hp.step(engine)
        self.expert.allocate = lambda _engine, a=alloc: a        # the allocation in force, not the rules'
        return self.expert(engine), alloc


def main() -> None:
    from agents.baselines.expert import rule_based_allocation
    from agents.evaluation.evaluate import evaluate, load_model
    from agents.hrl.policy import HierarchicalPolicy
    from agents.lower.teachers import InterceptPursuit
    from swarm_gym.policies import LeadPursuit, StraightLinePursuit, greedy_allocation
    from swarm_gym.scenario import resolve

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--run", required=True, help="an ITM folder with upper_pretrain/ and lower_pretrain/")
    p.add_argument("--scenario", default="V10")
    p.add_argument("--instances", type=int, default=100)
    p.add_argument("--out", default="results/bench/layer_swap")
    args = p.parse_args()
    run = Path(args.run)
    uppers = {"IMVEDQN (pre-trained)": load_model(run / "upper_pretrain" / "model.zip", "upper"),
              "greedy (eq. 43)": greedy_allocation, "expert rules": rule_based_allocation}
    lowers: dict[str, Any] = {"MADDPG (pre-trained)": load_model(run / "lower_pretrain" / "model.zip", "lower"),
                              "straight-line pursuit": StraightLinePursuit(), "lead pursuit": LeadPursuit(),
                              "interception (eq. 7)": InterceptPursuit.for_scenario(resolve(args.scenario)),
                              "expert motion (engine)": None}
    lines = [f"# Layer swap on {args.scenario}, {args.instances} fixed instances, H = {H_FIXED}", "",
             f"`python -m bench.layer_swap --run RUN --scenario {args.scenario} --instances {args.instances}`", "",
             "| upper | lower | W.R. % | W.R. %, re-allocating on a lost target | collisions |",
             "|---|---|---|---|---|"]
    for un, upper in uppers.items():
        for ln, lower in lowers.items():
            res = []
            for refresh in (False, True):
                hp = HierarchicalPolicy(upper, lower if lower is not None else StraightLinePursuit(), H_FIXED,
                                        refresh_on_loss=refresh)
                res.append(evaluate(ExpertMotion(hp) if lower is None else hp, args.scenario, args.instances))
            lines.append(f"| {un} | {ln} | {res[0].win_rate:.1f} | {res[1].win_rate:.1f} | "
                         f"{res[1].collisions.mean():.1f} |")
            print(lines[-1], flush=True)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out.with_suffix(".md"), "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()

"""The re-allocation cadence: the threshold rule's W.R. against a fixed interaction step H.

    python -m bench.cadence --scenario V10 --instances 500 --h 1 2 4 8 13 19

The sequential threshold rule read off the extended rows (:class:`agents.itm.imitation.RowRule`,
what the imitated upper layer plays) over the interception teacher, re-allocated every H steps and
on a lost target, on the selection instances (seed 30000: the range of H is chosen here, the claims
are made on the held-out 20000). Its task fidelity is the commitment margin that keeps a small H
from thrashing. The report is the input of the choice of (H_min, H_base) for eq. 21.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from bench._common import markdown_table, set_threads, write_atomic

SELECTION_SEED = 30000


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="V10")
    p.add_argument("--instances", type=int, default=500)
    p.add_argument("--seed", type=int, default=SELECTION_SEED)
    p.add_argument("--h", type=int, nargs="+", default=[1, 2, 4, 8, 13, 19])
    p.add_argument("--out", default="results/learning")
    args = p.parse_args()
    set_threads(1)
    from agents.evaluation.evaluate import evaluate
    from agents.hrl.policy import HierarchicalPolicy
    from agents.itm.imitation import RowRule
    from agents.lower.teachers import InterceptPursuit
    from swarm_gym.scenario import resolve

    teacher = InterceptPursuit.for_scenario(resolve(args.scenario))
    rows = []
    for h in args.h:
        policy = HierarchicalPolicy(RowRule(), teacher, interaction_step=h, refresh_on_loss=True,
                                    features="extended", lean=False)
        r = evaluate(policy, args.scenario, args.instances, seed=args.seed, name=f"H={h}")
        lo, hi = r.win_rate_ci
        rows.append([h, f"{r.win_rate:.1f}", f"[{lo:.1f}, {hi:.1f}]", f"{r.captures.mean():.2f}"])
        print(rows[-1], flush=True)
    text = "\n".join([
        f"# The threshold rule's W.R. against H on {args.scenario}", "",
        f"`python -m bench.cadence --scenario {args.scenario} --instances {args.instances} --seed {args.seed} "
        f"--h {' '.join(map(str, args.h))}`", "",
        f"{args.instances} instances from seed {args.seed}; the rule over the interception teacher, "
        "re-allocated every H steps and on a lost target.", "",
        markdown_table(["H", "W.R. %", "95% (Wilson)", "captures"], rows), ""])
    write_atomic(Path(args.out) / f"cadence_{args.scenario}.md", text)
    print(text)


if __name__ == "__main__":
    main()

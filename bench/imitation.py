"""The upper layer imitating the threshold rule (DAgger, :mod:`agents.itm.imitation`) against the
scripted references, paired by (seed, instance) on the held-out instances.

    python -m bench.imitation --scenario V10 --seeds 0 1 2 --instances 1000

Each seed's upper layer is trained by :func:`agents.itm.imitation.imitate_upper` on the training
scenario (``--train-scenario``, default the evaluation's) and played with extended rows over a
lower layer (the interception teacher, or ``--lower`` a MADDPG zip), every 13 steps and on a lost
target, on ``--instances`` instances from ``--eval-seed`` (the held-out 20000). The report gives
every method's W.R. and the learned layer's paired difference to the strongest of the paper's
baselines and to ``threshold_intercept``. Trained models and every evaluation's wins are cached
under ``--root``, so an interrupted measurement resumes.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from agents.evaluation.stats import paired_win_difference as paired
from bench._common import learning_parser, markdown_table, set_threads, write_atomic
from bench.itm_batched import cached_wins
from swarm_gym.constants import EVAL_SEED, HELD_OUT_SEED

#: the paper's baselines (the yardstick is the strongest of them) and our reference
PAPER_BASELINES = ("expert_system", "game_theory", "heuristic")
REFERENCE = "threshold_intercept"


def learned_policy(model_path: Path, scenario: str, lower_path: str | None) -> Any:
    """The imitated upper layer over the teacher or a MADDPG, as :func:`agents.itm.imitation.play` plays it."""
    from agents.deploy.model_files import load_layer
    from agents.hrl.policy import HierarchicalPolicy
    from agents.lower.teachers import InterceptPursuit
    from swarm_gym.scenario import resolve

    lower = load_layer(lower_path, "lower") if lower_path else InterceptPursuit.for_scenario(resolve(scenario))
    return HierarchicalPolicy(load_layer(model_path, "upper"), lower, interaction_step=13, refresh_on_loss=True,
                              features="extended")


def main() -> None:
    p = learning_parser(__doc__)
    p.set_defaults(instances=1000, root="runs/imitation")
    p.add_argument("--eval-seed", type=int, default=HELD_OUT_SEED, help="base seed of the evaluation set")
    p.add_argument("--train-scenario", default=None, help="scenario of the training (default: --scenario)")
    p.add_argument("--iterations", type=int, default=3)
    p.add_argument("--games", type=int, default=64)
    p.add_argument("--updates", type=int, default=2000)
    p.add_argument("--lower", default=None, help="a MADDPG zip as the lower layer (default: the teacher)")
    p.add_argument("--tag", default="teacher", help="name of the lower layer in the report's file name")
    args = p.parse_args()
    set_threads(1)
    from agents.evaluation.scripted import scripted_policy
    from agents.itm.imitation import imitate_upper

    sc, n, es = args.scenario, args.instances, args.eval_seed
    train_sc = args.train_scenario or sc
    root = Path(args.root)
    if es == EVAL_SEED:
        print(f"note: seed {EVAL_SEED} is the tables' set, on which the calibration was fitted")
    scripted = {name: cached_wins(root / f"scripted_{sc}_{es}_{n}" / f"{name}.json",
                                  lambda name=name: scripted_policy(name), sc, n, es)
                for name in (*PAPER_BASELINES, REFERENCE)}
    learned = []
    for s in args.seeds:
        run = root / f"imit_{train_sc}_s{s}_i{args.iterations}_g{args.games}_u{args.updates}"
        if not (run / "model.zip").exists():
            imitate_upper(train_sc, seed=s, iterations=args.iterations, games=args.games, updates=args.updates,
                          out_dir=run, verbose=1)
        learned.append(cached_wins(run / f"wins_{sc}_{es}_{n}_{args.tag}.json",
                                   lambda run=run: learned_policy(run / "model.zip", sc, args.lower), sc, n, es))
        print(f"seed {s}: {100 * learned[-1].mean():.1f}%", flush=True)
    ours = np.stack(learned)
    best = max(PAPER_BASELINES, key=lambda k: scripted[k].mean())
    rows = [["imitated upper + " + args.tag, " / ".join(f"{100 * w.mean():.1f}" for w in ours),
             f"{100 * ours.mean():.1f}", ""]]
    for name, w in scripted.items():
        m, lo, hi = paired(ours, w)
        rows.append([name, "", f"{100 * w.mean():.1f}", f"{m:+.1f} [{lo:+.1f}, {hi:+.1f}]"])
    text = "\n".join([
        f"# The imitated upper layer on {sc} (trained on {train_sc}), lower: {args.tag}", "",
        f"`python -m bench.imitation --scenario {sc} --train-scenario {train_sc} --seeds "
        f"{' '.join(map(str, args.seeds))} --instances {n} --eval-seed {es} --iterations {args.iterations} "
        f"--games {args.games} --updates {args.updates}{' --lower LOWER' if args.lower else ''} --tag {args.tag}`",
        "", f"{n} instances from seed {es}; the strongest of the paper's baselines here: {best}.", "",
        markdown_table(["policy", "W.R. % per seed", "W.R. % pooled", "imitated minus it, paired [95% CI]"], rows),
        ""])
    write_atomic(Path(args.out) / f"imitation_{sc}_from_{train_sc}_{args.tag}.md", text)
    print(text)


if __name__ == "__main__":
    main()

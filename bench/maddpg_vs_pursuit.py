"""The lower layer's acceptance table: pre-trained MADDPG against straight-line pursuit on V10.

Pre-trains the lower layer with :func:`agents.lower.pretrain.pretrain_lower` (its defaults: the
residual head behaviour-cloned from :class:`agents.lower.pretrain.LeadPursuit`, then MADDPG with
8-step returns and the actor loss anchored to that teacher) on V10 with the greedy allocator
(``--warm-start pursuit`` trains from the straight-line pursuit warm start instead), then runs the learned
policy and :class:`swarm_gym.policies.StraightLinePursuit` on the same 100 fixed V10 instances
(instance b seeded ``EVAL_SEED + b``, never used in training) and prints the table of
:func:`agents.lower.pretrain.compare_with_pursuit` with the paired differences (mean +- standard
error) of the path reward (eq. 13) and of the collisions per episode. Exits with status 1 when the
learned policy is not better than pursuit on both by more than two standard errors.

Usage: ``python -m bench.maddpg_vs_pursuit [--episodes 8] [--n-envs 8] [--seed 0] [--out DIR]``
(``--model PATH`` evaluates a saved model instead of training). Measured (8 episodes x 8 worlds,
2-3 minutes of training on one thread): seed 0, path reward +294 +- 86 and collisions -98 +- 18;
seed 1, +232 +- 75 and -82 +- 19; seed 2, +278 +- 83 and -82 +- 20 (all better by > 2 s.e.); the
pursuit warm start: +14 +- 58 and -24 +- 19.
"""

from __future__ import annotations

import argparse
import time

import torch as th

from agents.evaluation.lower import compare_with_pursuit
from agents.lower.pretrain import pretrain_lower


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="V10")
    p.add_argument("--episodes", type=int, default=8, help="E_pl (episodes of every batched world)")
    p.add_argument("--n-envs", type=int, default=8)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--instances", type=int, default=100)
    p.add_argument("--out", default="runs/bench_maddpg_vs_pursuit")
    p.add_argument("--model", default=None, help="evaluate this saved model instead of training")
    p.add_argument("--warm-start", default="lead", choices=["lead", "pursuit"],
                   help="pre-training's warm start and its defaults (see pretrain_lower)")
    args = p.parse_args(argv)
    th.set_num_threads(1)
    t0 = time.perf_counter()
    if args.model is None:
        model = pretrain_lower(args.scenario, episodes=args.episodes, n_envs=args.n_envs, seed=args.seed,
                               out_dir=args.out, warm_start=args.warm_start)
        print(f"pre-training ({args.warm_start} warm start): {args.episodes} episodes x {args.n_envs} worlds, "
              f"seed {args.seed}, "
              f"{time.perf_counter() - t0:.0f} s (torch threads 1)")
    else:
        from agents.deploy.model_files import load_layer

        model = load_layer(args.model, "lower")           # never unpickles the file
    text, res = compare_with_pursuit(model, args.scenario, args.instances, return_results=True)
    print(text)
    (dr, dr_se), (dc, dc_se) = res["differences"]["path_reward"], res["differences"]["collisions"]
    better = dr > 2 * dr_se and dc < -2 * dc_se
    print(f"\nlearned policy better than pursuit on both by > 2 s.e.: {better}")
    return 0 if better else 1


if __name__ == "__main__":
    raise SystemExit(main())

"""Does the bfloat16 MADDPG update learn as well as the float32 one? (its condition: "without a
measured loss in learning")

For every training seed, pre-trains the lower layer twice with :func:`agents.lower.pretrain.pretrain_lower`
(its defaults; the same seeds, worlds and budget), once with ``train_dtype="float32"`` and once with
``"bfloat16"`` (the ``"auto"`` choice on a CPU with AMX), then evaluates both, and straight-line
pursuit, on the same fixed V10 instances. Prints each run's table and the paired differences
bfloat16 - float32 (mean +- standard error over the instances) of the path reward (eq. 13) and of
the collisions per episode, per seed and pooled over seeds.

Usage: ``python -m bench.maddpg_precision [--seeds 0 1] [--episodes 8] [--n-envs 8] [--out DIR]``
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch as th

from agents.evaluation.lower import evaluate_lower
from agents.evaluation.stats import paired_difference
from agents.lower.pretrain import pretrain_lower
from swarm_gym.policies import StraightLinePursuit


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="V10")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    p.add_argument("--episodes", type=int, default=8)
    p.add_argument("--n-envs", type=int, default=8)
    p.add_argument("--instances", type=int, default=100)
    p.add_argument("--out", default="runs/bench_maddpg_precision")
    args = p.parse_args(argv)
    th.set_num_threads(1)
    diffs: dict[str, list[np.ndarray]] = {"path_reward": [], "collisions": []}
    print(f"MADDPG pre-training on {args.scenario}, {args.episodes} episodes x {args.n_envs} worlds, "
          f"torch threads 1, evaluation on {args.instances} fixed instances")
    print("| seed | train_dtype | wall s | path reward | collisions | captures | win rate |")
    print("|---|---|---|---|---|---|---|")
    for seed in args.seeds:
        res = {}
        for dtype in ("float32", "bfloat16"):
            t0 = time.perf_counter()
            model = pretrain_lower(args.scenario, episodes=args.episodes, n_envs=args.n_envs, seed=seed,
                                   out_dir=Path(args.out) / f"seed{seed}_{dtype}",
                                   model_kwargs=dict(policy_kwargs=dict(train_dtype=dtype)))
            wall = time.perf_counter() - t0
            assert model.critic.compute_dtype == getattr(th, dtype)
            r = evaluate_lower(model.policy, args.scenario, args.instances, per_instance=True)
            res[dtype] = r
            print(f"| {seed} | {dtype} | {wall:.0f} | {r['path_reward']:.1f} | {r['collisions']:.1f} | "
                  f"{r['captures']:.2f} | {r['win_rate']:.2f} |", flush=True)
        for key, col in (("path_reward", "instance_path_reward"), ("collisions", "instance_collisions")):
            diffs[key].append(res["bfloat16"][col] - res["float32"][col])
        (dr, dr_se) = paired_difference(res["bfloat16"]["instance_path_reward"], res["float32"]["instance_path_reward"])
        (dc, dc_se) = paired_difference(res["bfloat16"]["instance_collisions"], res["float32"]["instance_collisions"])
        print(f"| {seed} | bfloat16 - float32 | | {dr:+.1f} +- {dr_se:.1f} | {dc:+.1f} +- {dc_se:.1f} | | |")
    pursuit = evaluate_lower(StraightLinePursuit(), args.scenario, args.instances)
    print(f"| - | straight-line pursuit | | {pursuit['path_reward']:.1f} | {pursuit['collisions']:.1f} | "
          f"{pursuit['captures']:.2f} | {pursuit['win_rate']:.2f} |")
    pooled = {k: np.concatenate(v) for k, v in diffs.items()}
    dr, dr_se = paired_difference(pooled["path_reward"], np.zeros_like(pooled["path_reward"]))
    dc, dc_se = paired_difference(pooled["collisions"], np.zeros_like(pooled["collisions"]))
    print(f"\npooled over seeds {args.seeds}: bfloat16 - float32 path reward {dr:+.1f} +- {dr_se:.1f}, "
          f"collisions {dc:+.1f} +- {dc_se:.1f} per episode")
    worse = dr < -2 * dr_se or dc > 2 * dc_se
    print(f"bfloat16 measurably worse (more than 2 s.e. on either): {worse}")
    return 1 if worse else 0


if __name__ == "__main__":
    raise SystemExit(main())

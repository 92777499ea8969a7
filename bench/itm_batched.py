"""Batched cross-training against one world: wall time and final win rate, paired by instance.

For each seed the paper preset's pre-training (phases 1-2) runs once; cross-training (phase 3,
E_c = 60) then starts from those same layers once per number of worlds B. Each final UQ-HRL
(both layers, H from the ensemble, as ``make demo`` plays it) is evaluated on the same 100 fixed
V10 instances; the differences of B worlds against one are paired by (seed, instance).

    python -m bench.itm_batched --seeds 0 1 2 --worlds 1 8

Every run folder is kept under ``--root``; finished runs and evaluations are skipped on a rerun,
so an interrupted benchmark resumes. Writes ``--out``.md/.csv.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from agents.evaluation.stats import Z95, paired_difference
from agents.itm.branch import cross_train_from, pretrain_only
from agents.itm.run import make_config
from swarm_gym.constants import EVAL_SEED, H_FIXED
from swarm_gym.io import atomic_write_text


def pretrained(root: Path, seed: int, scenario: str) -> Path:
    """The folder of the seed's pre-trained layers (phases 1-2 done, cross-training not begun)."""
    return pretrain_only(make_config("paper", scenario=scenario), root / f"pre_s{seed}", seed)


def cross_trained(root: Path, pre: Path, seed: int, n_worlds: int, scenario: str) -> Path:
    """Cross-training with ``n_worlds`` worlds from a copy of the pre-trained folder."""
    config = make_config("paper", scenario=scenario, n_worlds=n_worlds)
    return cross_train_from(pre, root / f"cross_B{n_worlds}_s{seed}", config, seed).out


def cached_wins(cache: Path, policy: Callable[[], Any], scenario: str, n_instances: int,
                seed: int = EVAL_SEED) -> np.ndarray:
    """(n,) 1 where ``policy()`` won instance k of the set from ``seed``, evaluated once and cached in
    ``cache`` (its folder made if needed)."""
    from agents.evaluation.evaluate import evaluate

    if not cache.exists():
        won = evaluate(policy(), scenario, n_instances, seed=seed).outcome == 1
        cache.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(cache, json.dumps(won.astype(int).tolist()))
    return np.array(json.loads(cache.read_text()), dtype=float)


def wins(run_dir: Path, scenario: str, n_instances: int) -> np.ndarray:
    """UQ-HRL of a cross-trained run (as ``make demo`` plays it)."""
    from agents.cli.main import uq_hrl_policy

    return cached_wins(run_dir / f"wins_{scenario}_{n_instances}.json", lambda: uq_hrl_policy(run_dir),
                       scenario, n_instances)


def pretrained_wins(pre: Path, scenario: str, n_instances: int, refresh_on_loss: bool = False,
                    lower_from: Path | None = None) -> np.ndarray:
    """The seed's pre-trained pair before cross-training (H = H_FIXED, 16), cached in ``pre``; re-allocating
    on a lost target if ``refresh_on_loss``; the lower layer from ``lower_from``'s pre-training if
    given (``bench.seed_swap``)."""
    from agents.evaluation.evaluate import hierarchical_from_paths

    lower = pre if lower_from is None else lower_from
    tag = ("_h16r" if refresh_on_loss else "") + ("" if lower == pre else f"_lower-{lower.name}")
    return cached_wins(pre / f"wins{tag}_{scenario}_{n_instances}.json", lambda: hierarchical_from_paths(
        pre / "upper_pretrain" / "model.zip", lower / "lower_pretrain" / "model.zip", H_FIXED,
        refresh_on_loss=refresh_on_loss), scenario, n_instances)


def paired(diff: np.ndarray) -> tuple[float, float, float]:
    """Mean of paired differences and its normal 95% interval
    (:func:`agents.evaluation.stats.paired_difference`)."""
    mean, sem = paired_difference(diff, np.zeros_like(diff))
    return mean, mean - Z95 * sem, mean + Z95 * sem


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--worlds", type=int, nargs="+", default=[1, 8],
                   help="numbers of worlds; the first is the reference")
    p.add_argument("--scenario", default="V10")
    p.add_argument("--instances", type=int, default=100)
    p.add_argument("--root", default="runs/itm_batched")
    p.add_argument("--out", default="results/bench/itm_batched")
    args = p.parse_args()
    root = Path(args.root)
    rows, won = [], {}
    for seed in args.seeds:
        t0 = time.perf_counter()
        pre = pretrained(root, seed, args.scenario)
        pre_state = json.loads((pre / "state.json").read_text())
        won[seed, "pre"] = pretrained_wins(pre, args.scenario, args.instances)
        print(f"seed {seed}: pre-trained in {pre}, {time.perf_counter() - t0:.0f} s", flush=True)
        for b in args.worlds:
            run_dir = cross_trained(root, pre, seed, b, args.scenario)
            won[seed, b] = wins(run_dir, args.scenario, args.instances)
            state = json.loads((run_dir / "state.json").read_text())
            rows.append(dict(seed=seed, worlds=b, cross_s=state["wall_seconds"]["cross"],
                             pretrain_s=pre_state["wall_seconds"].get("pretrain", sum(
                                 pre_state["wall_seconds"].get(k, 0.0) for k in ("upper", "lower"))),
                             wr=100 * won[seed, b].mean()))
            print(rows[-1], flush=True)
    ref = args.worlds[0]
    lines = [f"# Batched cross-training, paper preset, {args.scenario}, {args.instances} instances",
             "", "`python -m bench.itm_batched " + " ".join(
                 f"--{k} {' '.join(map(str, v)) if isinstance(v, list) else v}" for k, v in vars(args).items()) + "`",
             "", "| seed | worlds B | cross-training s | W.R. % |", "|---|---|---|---|"]
    lines += [f"| {r['seed']} | {r['worlds']} | {r['cross_s']:.0f} | {r['wr']:.0f} |" for r in rows]
    pre_wr = [100 * won[s, "pre"].mean() for s in args.seeds]
    lines += ["", "Pre-trained layers before cross-training (H = 16), W.R. % per seed: "
              + ", ".join(f"{w:.0f}" for w in pre_wr) + f" (mean {np.mean(pre_wr):.1f})."]
    lines += ["", f"| worlds B | mean W.R. % | paired difference to B = {ref}, points [95% CI] | cross-training s, "
              "mean | ratio to B = " + str(ref) + " |", "|---|---|---|---|---|"]
    for b in args.worlds:
        diff = np.concatenate([won[s, b] - won[s, ref] for s in args.seeds])
        m, lo, hi = paired(100 * diff)
        t = np.mean([r["cross_s"] for r in rows if r["worlds"] == b])
        t_ref = np.mean([r["cross_s"] for r in rows if r["worlds"] == ref])
        wr = np.mean([100 * won[s, b].mean() for s in args.seeds])
        lines.append(f"| {b} | {wr:.1f} | {m:+.1f} [{lo:+.1f}, {hi:+.1f}] | {t:.0f} | {t_ref / t:.1f}x |")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out.with_suffix(".md"), "\n".join(lines) + "\n")
    header = "seed,worlds,cross_s,pretrain_s,wr"
    atomic_write_text(out.with_suffix(".csv"), "\n".join([header] + [
        f"{r['seed']},{r['worlds']},{r['cross_s']:.1f},{r['pretrain_s']:.1f},{r['wr']:.1f}" for r in rows]) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()

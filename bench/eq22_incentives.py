"""What eq. 22 rewards: episode returns of SwarmHRL-v0 under fixed allocation rules, beside their win rates.

Cross-training teaches the upper layer to maximise the return of eq. 22
(``H r_allo + sum r_path + r_capt`` per round). This script plays the same fixed V10 instances
with straight-line pursuit below three allocation rules (greedy on eq. 43's marginal gain, nearest
evader, random) and prints, for each ``path_weight`` on the path term, the mean episode return,
the win rate, the mean length and the mean size of each term per round. A reward that ranks the
rules against their win rates teaches the upper layer to lose.

Usage: ``python -m bench.eq22_incentives [--instances 40] [--path-weights 1 0] [--h 13]``
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

import numpy as np

from swarm_gym.constants import EVAL_SEED
from swarm_gym.envs.hrl import SwarmHRLEnv
from swarm_gym.observe import ALLOC_FEATURES

DIST, GAIN = ALLOC_FEATURES.index("dist"), ALLOC_FEATURES.index("gain_ij")
Rule = Callable[[np.ndarray, np.ndarray, np.random.Generator], int]
RULES: dict[str, Rule] = {
    "greedy (max marginal gain, eq. 44)": lambda c, m, _r: int(np.argmax(np.where(m, c[:, GAIN], -np.inf))),
    "nearest evader": lambda c, m, _r: int(np.argmin(np.where(m, c[:, DIST], np.inf))),
    "random": lambda _c, m, r: int(r.choice(np.flatnonzero(m))),
}


def play(rule: Rule, n: int, h: int, path_weight: float, scenario: str) -> dict[str, float]:
    """Mean episode return, win rate, length (lower steps) and per-round eq. 22 terms over n instances."""
    rng = np.random.default_rng(0)
    rets, wins, lengths = [], [], []
    terms: dict[str, list[float]] = {"H r_allo": [], "sum r_path": [], "r_capt": []}
    for k in range(n):
        env = SwarmHRLEnv(scenario, interaction_step=h, path_weight=path_weight)
        obs, info = env.reset(seed=EVAL_SEED + k)
        done, ret = False, 0.0
        while not done:
            obs, r, term, trunc, info = env.step(rule(obs["candidates"], obs["action_mask"].astype(bool), rng))
            ret += r
            if info.get("option_steps", 0) > 0:
                terms["H r_allo"].append(info["option_steps"] * info["round_r_allo"])
                terms["sum r_path"].append(info["round_path_reward"])
                terms["r_capt"].append(info["round_captures"])
            done = term or trunc
        rets.append(ret)
        wins.append(bool(info.get("is_success", False)))
        lengths.append(info["t"])
    out = {"return": float(np.mean(rets)), "return_se": float(np.std(rets, ddof=1) / np.sqrt(n)),
           "win": float(np.mean(wins)), "length": float(np.mean(lengths))}
    out.update({k: float(np.mean(v)) for k, v in terms.items()})
    return out


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="V10")
    p.add_argument("--instances", type=int, default=40)
    p.add_argument("--path-weights", type=float, nargs="+", default=[1.0, 0.0])
    p.add_argument("--h", type=int, default=13, help="interaction step H")
    args = p.parse_args(argv)
    print(f"{args.scenario}, {args.instances} fixed instances (seeds {EVAL_SEED}..), H = {args.h}, "
          "straight-line pursuit below every rule; per-round terms are unweighted")
    print("| path_weight | allocation rule | episode return (eq. 22) | win rate | length | H r_allo / round | "
          "sum r_path / round | r_capt / round |")
    print("|---|---|---|---|---|---|---|---|")
    for w in args.path_weights:
        for name, rule in RULES.items():
            r = play(rule, args.instances, args.h, w, args.scenario)
            print(f"| {w:g} | {name} | {r['return']:.1f} +- {r['return_se']:.1f} | {r['win']:.2f} | "
                  f"{r['length']:.0f} | {r['H r_allo']:.2f} | {r['sum r_path']:.1f} | {r['r_capt']:.2f} |", flush=True)


if __name__ == "__main__":
    main()

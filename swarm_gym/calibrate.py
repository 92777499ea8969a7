"""Calibration of the world: pursuer win rates of the scripted policies over fixed instances.

``python -m swarm_gym.calibrate`` runs stand-still, nearest-chase and greedy-pursuit pursuers on
100 fixed instances per scenario (V10 .. V35, 4 obstacles) and prints win rates with 95% Wilson
confidence intervals, mean captures, arrivals and collisions; ``--out table.md`` / ``table.csv``
writes the table too. All instances of one scenario are stepped as one batch of worlds.

Fixed instances: instance k of a set with base seed s is the world drawn by
``numpy.random.default_rng(s + k)`` (``engine.seed([s + k for k in range(n)])``), the world an env
gives after ``reset(seed=s + k)``. Instance k is thus the same whatever the number of instances
(the first 60 of a 100-instance run are a 60-instance run), and with the default base seed
:data:`CALIBRATION_SEED` the calibration instances are the evaluation instances of
``agents.evaluate`` (its ``EVAL_SEED``).

design.md's bands: stand-still wins at most 10% at every size; nearest-chase wins between 10% and
75% at V10, V15 and V20; the best scripted baseline stays below 90%.
"""

from __future__ import annotations

import argparse
import csv
import io
import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass

import numpy as np

from swarm_gym.constants import EVAL_SEED as CALIBRATION_SEED
from swarm_gym.engine import ONGOING, PURSUERS_WIN, SwarmEngine
from swarm_gym.io import atomic_write_text
from swarm_gym.policies import GreedyPursuit, nearest_chase, stand_still
from swarm_gym.scenario import PRESET_SIZES, ScenarioConfig, preset

DEFAULT_SCENARIOS = tuple(f"V{n}" for n in PRESET_SIZES)
POLICIES: dict[str, Callable[[], Callable[[SwarmEngine], np.ndarray]]] = {
    "stand-still": lambda: stand_still,
    "nearest-chase": lambda: nearest_chase,
    "greedy-pursuit": lambda: GreedyPursuit(),
}
BANDS = {
    "stand-still": {"sizes": DEFAULT_SCENARIOS, "low": 0.0, "high": 0.10},
    "nearest-chase": {"sizes": ("V10", "V15", "V20"), "low": 0.10, "high": 0.75},
}


def wilson_interval(successes: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """95% Wilson score interval of a binomial proportion (z = 1.96)."""
    if n <= 0:
        raise ValueError(f"n must be positive, got {n}")
    if not 0 <= successes <= n:
        raise ValueError(f"successes must lie in [0, n={n}], got {successes}")
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    lo = 0.0 if successes == 0 else max(0.0, centre - half)      # exact ends (no rounding residue)
    hi = 1.0 if successes == n else min(1.0, centre + half)
    return lo, hi


@dataclass
class CalibrationRow:
    """One (scenario, policy) cell of the calibration table."""

    scenario: str
    policy: str
    n_instances: int
    wins: int
    win_rate: float
    ci_low: float
    ci_high: float
    captures: float
    arrivals: float
    collisions: float
    steps: float
    density_scaled: bool
    n_obstacles: int


def run_instances(config: ScenarioConfig, policy: Callable[[SwarmEngine], np.ndarray], n_instances: int,
                  seed: int = CALIBRATION_SEED) -> dict[str, np.ndarray]:
    """Play ``n_instances`` fixed instances of ``config`` as one batch until every world is decided.

    :param policy: ``engine -> (B, I, 2)`` pursuer velocities (a fresh one; stateful policies keep
        their state across the steps of this call).
    :return: per-instance arrays ``outcome``, ``captures``, ``arrivals``, ``collisions``, ``steps``.
    """
    if isinstance(n_instances, bool) or not isinstance(n_instances, int | np.integer) or n_instances < 1:
        raise ValueError(f"n_instances must be a positive integer, got {n_instances!r}")
    engine = SwarmEngine(config, n_worlds=int(n_instances))
    engine.seed([seed + k for k in range(int(n_instances))])
    engine.reset()
    for _ in range(config.max_steps):
        if not np.any(engine.outcome == ONGOING):
            break
        engine.step(policy(engine))
    if np.any(engine.outcome == ONGOING):
        raise RuntimeError("calibration episode still ongoing after max_steps")
    return {
        "outcome": engine.outcome.copy(),
        "captures": engine.e_captured.sum(axis=1),
        "arrivals": engine.e_arrived.sum(axis=1),
        "collisions": engine.collisions.copy(),
        "steps": engine.t.copy(),
    }


def scenario_config(name: str, n_obstacles: int = 4, density_scaled: bool = False) -> ScenarioConfig:
    return preset(name, n_obstacles=n_obstacles, density_scaled=density_scaled)


def calibration_table(scenarios: Sequence[str] = DEFAULT_SCENARIOS, n_instances: int | dict[str, int] = 100,
                      n_obstacles: int = 4, density_scaled: bool = False,
                      policies: Sequence[str] = tuple(POLICIES), seed: int = CALIBRATION_SEED) -> list[CalibrationRow]:
    """The calibration table as data: one row per (scenario, policy).

    :param n_instances: instances per scenario, or a dict scenario -> count.
    """
    unknown = [p for p in policies if p not in POLICIES]
    if unknown:
        raise ValueError(f"unknown policy name(s) {unknown}; known: {list(POLICIES)}")
    rows = []
    for name in scenarios:
        cfg = scenario_config(name, n_obstacles, density_scaled)
        n = n_instances[name] if isinstance(n_instances, dict) else n_instances
        for pol in policies:
            res = run_instances(cfg, POLICIES[pol](), n, seed)
            wins = int(np.sum(res["outcome"] == PURSUERS_WIN))
            lo, hi = wilson_interval(wins, n)
            rows.append(CalibrationRow(
                scenario=name.upper(), policy=pol, n_instances=n, wins=wins, win_rate=wins / n, ci_low=lo,
                ci_high=hi, captures=float(res["captures"].mean()), arrivals=float(res["arrivals"].mean()),
                collisions=float(res["collisions"].mean()), steps=float(res["steps"].mean()),
                density_scaled=density_scaled, n_obstacles=n_obstacles))
    return rows


def band_violations(rows: Sequence[CalibrationRow]) -> list[str]:
    """design.md's bands checked on a table: a list of violations (empty when all hold)."""
    out = []
    for r in rows:
        band = BANDS.get(r.policy)
        if band and r.scenario in band["sizes"] and not band["low"] <= r.win_rate <= band["high"]:
            out.append(f"{r.policy} at {r.scenario}: {r.win_rate:.0%} outside [{band['low']:.0%}, {band['high']:.0%}]")
        if r.win_rate >= 0.90:
            out.append(f"{r.policy} at {r.scenario}: {r.win_rate:.0%} >= 90% (design.md: scripted baselines should "
                       "stay below 90%, to leave learning room)")
    return out


def to_markdown(rows: Sequence[CalibrationRow]) -> str:
    """The table as GitHub Markdown: one line per scenario, one column group per policy."""
    pols = list(dict.fromkeys(r.policy for r in rows))
    scen = list(dict.fromkeys(r.scenario for r in rows))
    cell = {(r.scenario, r.policy): r for r in rows}
    head = "| scenario | n | " + " | ".join(f"{p} W.R. [95% CI] (capt / arr / coll)" for p in pols) + " |"
    lines = [head, "|---|---|" + "---|" * len(pols)]
    for s in scen:
        n = next(cell[(s, p)].n_instances for p in pols if (s, p) in cell)
        cells = []
        for p in pols:
            r = cell.get((s, p))
            cells.append("" if r is None else
                         f"{r.win_rate:.0%} [{r.ci_low:.0%}, {r.ci_high:.0%}] "
                         f"({r.captures:.1f} / {r.arrivals:.1f} / {r.collisions:.1f})")
        lines.append(f"| {s} | {n} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def to_csv(rows: Sequence[CalibrationRow]) -> str:
    buf = io.StringIO()
    names = list(asdict(rows[0])) if rows else [f for f in CalibrationRow.__dataclass_fields__]
    w = csv.DictWriter(buf, fieldnames=names, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow(asdict(r))
    return buf.getvalue()


def write_table(rows: Sequence[CalibrationRow], path: str | os.PathLike) -> None:
    """Write the table as CSV (``.csv``) or Markdown (anything else), atomically."""
    text = to_csv(rows) if str(path).lower().endswith(".csv") else to_markdown(rows)
    atomic_write_text(path, text)


# --------------------------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    parser.add_argument("--n-instances", type=int, default=100, help="fixed instances per scenario")
    parser.add_argument("--obstacles", type=int, default=4, help="moving obstacles per world")
    parser.add_argument("--density-scaled", action="store_true",
                        help="arena width and start bands scaled with sqrt(N / 10)")
    parser.add_argument("--scenarios", nargs="+", default=list(DEFAULT_SCENARIOS), help="preset names")
    parser.add_argument("--policies", nargs="+", default=list(POLICIES), choices=list(POLICIES))
    parser.add_argument("--seed", type=int, default=CALIBRATION_SEED, help="base seed: instance k uses seed + k")
    parser.add_argument("--out", action="append", default=[],
                        help="also write the table here (.md or .csv); may be repeated")
    parser.add_argument("--check", action="store_true", help="exit 1 when design.md's bands are violated")
    return parser


def run_from_args(args: argparse.Namespace) -> int:
    if args.n_instances < 1:
        raise ValueError(f"--n-instances must be >= 1, got {args.n_instances}")
    start = time.perf_counter()
    rows = calibration_table(args.scenarios, args.n_instances, args.obstacles, args.density_scaled,
                             args.policies, args.seed)
    arena = "density-scaled arena" if args.density_scaled else "paper's arena (40 x 20 m)"
    print(f"Pursuer win rates, {args.obstacles} obstacles, {arena}, seed {args.seed}:")
    print(to_markdown(rows), end="")
    print(f"({time.perf_counter() - start:.1f} s)")
    for path in args.out:
        write_table(rows, path)
        print(f"wrote {path}")
    bad = band_violations(rows)
    for line in bad:
        print(f"band: {line}")
    return 1 if (args.check and bad) else 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m swarm_gym.calibrate", description=__doc__.split("\n")[0])
    parser = add_arguments(parser)
    return run_from_args(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())

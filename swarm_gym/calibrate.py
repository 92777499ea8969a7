"""Calibration of the world: win rates of the scripted policies over fixed instances, and the fit.

``python -m swarm_gym.calibrate`` (``swarm-hrl calibrate``) plays every scripted policy (stand-still,
nearest-chase, greedy pursuit, greedy lead) on 100 fixed instances per preset, V10 .. V35 with 4
and 8 obstacles, for the calibrated family and the paper-constant family, and prints win rates
with 95% Wilson intervals, the captured and arrived fractions and the collisions; ``--out
table.md`` / ``table.csv`` writes the table too. All instances of a preset step as one batch.

``--fit`` bisects the calibration knob, ``ScenarioConfig.capture_radius_scale``, per preset so that
the strongest scripted policy wins inside the band (:data:`BANDS`); where the floor (stand-still)
then wins more than 10% by time-outs, the time limit ``max_steps`` (T_l) is raised along
:data:`MAX_STEPS_LADDER` and the radius refitted. The fitted values go into
the presets' table, ``swarm_gym/fitted_presets.json``
(data, read by :mod:`swarm_gym.fitted`). A preset already in band at the paper's radii
(scale 1) keeps them. Why these knobs: docs/calibration.md.

Fixed instances: instance k of a set with base seed s is the world drawn by
``numpy.random.default_rng(s + k)``, the world an env gives after ``reset(seed=s + k)``; instance k
is the same whatever the number of instances (the first 60 of a 100-instance run are a
60-instance run). With the default base seed :data:`CALIBRATION_SEED` they are the evaluation
instances of ``agents.evaluation`` (``swarm_gym.constants.EVAL_SEED``).
"""

from __future__ import annotations

import argparse
import csv
import functools
import importlib.metadata
import io
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass

import numpy as np

from swarm_gym.constants import EVAL_SEED as CALIBRATION_SEED
from swarm_gym.constants import MAX_INSTANCES
from swarm_gym.engine import ONGOING, PURSUERS_WIN, SwarmEngine
from swarm_gym.fitted import (
    FITTED_PATH,
    FitSettings,
    FittedPreset,
    FittedPresets,
    Strongest,
    fitted_presets,
    write_fitted,
)
from swarm_gym.io import atomic_write_text
from swarm_gym.policies import GreedyLead, GreedyPursuit, nearest_chase, stand_still
from swarm_gym.scenario import FAMILIES, PRESET_OBSTACLES, PRESET_SIZES, ScenarioConfig, preset, scenario_argument
from swarm_gym.stats import wilson_interval
from swarm_gym.validation import check_int

DEFAULT_SCENARIOS = tuple(f"V{n}" for n in PRESET_SIZES)
POLICIES: dict[str, Callable[[], Callable[[SwarmEngine], np.ndarray]]] = {
    "stand-still": lambda: stand_still,
    "nearest-chase": lambda: nearest_chase,
    "greedy-pursuit": lambda: GreedyPursuit(),
    "greedy-lead": lambda: GreedyLead(),
}
#: group of the package entry points that add scripted policies to the calibration (each names a
#: dict name -> factory of engine policies; ``agents.baselines`` registers the paper's baselines)
ENTRY_POINT_GROUP = "swarm_gym.scripted_policies"
#: group of the entry points whose policies the table shows beside the others but the bands do not
#: count (``agents.baselines`` registers ``threshold-intercept``, a reference above the paper's)
REFERENCE_GROUP = "swarm_gym.reference_policies"
#: the floor: pursuers that never move (not a contender for "strongest")
FLOOR = "stand-still"
#: design bands of the strongest scripted policy's win rate, by obstacle count; the floor's ceiling
BANDS: dict[int, tuple[float, float]] = {4: (0.60, 0.80), 8: (0.55, 0.85)}
FLOOR_MAX = 0.10
#: the fit aims at the band's centre; instances of the fast test's subset must stay in band too
FIT_TARGET = 0.70
FIT_SUBSET = 60
FIT_RANGE = (0.2, 1.0)
#: the second knob: time limits tried, shortest first, until the floor is in band as well
MAX_STEPS_LADDER = (300, 350, 400, 450, 500, 600)


@functools.cache
def scripted_policies() -> dict[str, Callable[[], Callable[[SwarmEngine], np.ndarray]]]:
    """Every scripted policy of the calibration: :data:`POLICIES` and those that installed packages
    register under the entry-point group :data:`ENTRY_POINT_GROUP` (loaded once; a plugin that
    fails to import raises, so that no policy is dropped without a word)."""
    out = dict(POLICIES)
    for group in (ENTRY_POINT_GROUP, REFERENCE_GROUP):
        for ep in sorted(importlib.metadata.entry_points(group=group), key=lambda e: e.name):
            for name, factory in ep.load().items():
                if name in out:
                    raise ValueError(f"scripted policy {name!r} of entry point {ep.value!r} is already registered")
                out[name] = factory
    return out


@functools.cache
def reference_policies() -> frozenset[str]:
    """The policies of :data:`REFERENCE_GROUP`: in the table, never the band's "strongest"."""
    return frozenset(name for ep in importlib.metadata.entry_points(group=REFERENCE_GROUP) for name in ep.load())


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
    family: str = "calibrated"
    capture_radius_scale: float = 1.0
    max_steps: int = 300
    captured_fraction: float = 0.0
    arrived_fraction: float = 0.0


def run_instances(config: ScenarioConfig, policy: Callable[[SwarmEngine], np.ndarray], n_instances: int,
                  seed: int = CALIBRATION_SEED) -> dict[str, np.ndarray]:
    """Play ``n_instances`` fixed instances of ``config`` as one batch until every world is decided.

    :param policy: ``engine -> (B, I, 2)`` pursuer velocities (a fresh one; stateful policies keep
        their state across the steps of this call).
    :return: per-instance arrays ``outcome``, ``captures``, ``arrivals``, ``collisions``, ``steps``.
    """
    n_instances = check_int("n_instances", n_instances, maximum=MAX_INSTANCES)
    engine = SwarmEngine(config, n_worlds=n_instances)
    engine.seed([seed + k for k in range(n_instances)])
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


def scenario_config(name: str, n_obstacles: int = 4, density_scaled: bool = False,
                    family: str = "calibrated", **overrides: object) -> ScenarioConfig:
    """The preset ``name`` (``"V20"``) with ``n_obstacles`` obstacles from ``family``."""
    if family not in FAMILIES:
        raise ValueError(f"family must be one of {FAMILIES}, got {family!r}")
    if "-" in name:              # "V10-O8" would become "V10-O8-O8": the suffixes come from the arguments
        raise ValueError(f"scenarios: give a size such as {name.split('-')[0]!r}, not {name!r}: the obstacle count "
                         f"comes from --obstacles and the family from --family")
    label = name + ("-O8" if n_obstacles == 8 else "") + ("-paper" if family == "paper" else "")
    return preset(label, n_obstacles=n_obstacles, density_scaled=density_scaled, **overrides)


def play(cfg: ScenarioConfig, policies: Sequence[str], n: int, seed: int, family: str) -> list[CalibrationRow]:
    """One row per policy for the scenario ``cfg`` on ``n`` fixed instances."""
    rows = []
    for pol in policies:
        res = run_instances(cfg, scripted_policies()[pol](), n, seed)
        wins = int(np.sum(res["outcome"] == PURSUERS_WIN))
        lo, hi = wilson_interval(wins, n)
        rows.append(CalibrationRow(
            scenario=cfg.name, policy=pol, n_instances=n, wins=wins, win_rate=wins / n,
            ci_low=lo, ci_high=hi, captures=float(res["captures"].mean()), arrivals=float(res["arrivals"].mean()),
            collisions=float(res["collisions"].mean()), steps=float(res["steps"].mean()),
            density_scaled=cfg.density_scaled, n_obstacles=cfg.n_obstacles, family=family,
            capture_radius_scale=cfg.capture_radius_scale, max_steps=cfg.max_steps,
            captured_fraction=float(res["captures"].mean()) / cfg.n_evaders,
            arrived_fraction=float(res["arrivals"].mean()) / cfg.n_evaders))
    return rows


def calibration_table(scenarios: Sequence[str] = DEFAULT_SCENARIOS, n_instances: int | dict[str, int] = 100,
                      n_obstacles: int = 4, density_scaled: bool = False,
                      policies: Sequence[str] | None = None, seed: int = CALIBRATION_SEED,
                      family: str = "calibrated") -> list[CalibrationRow]:
    """The calibration table as data: one row per (scenario, policy).

    :param n_instances: instances per scenario, or a dict scenario -> count.
    :param policies: names from :func:`scripted_policies` (default: all).
    """
    policies = check_policies(policies)
    rows = []
    for name in scenarios:
        n = n_instances[name] if isinstance(n_instances, dict) else n_instances
        rows += play(scenario_config(name, n_obstacles, density_scaled, family), policies, n, seed, family)
    return rows


def check_policies(policies: Sequence[str] | None) -> tuple[str, ...]:
    """The policy names, all of :func:`scripted_policies` when None; unknown names raise."""
    known = scripted_policies()
    if policies is None:
        return tuple(known)
    unknown = [p for p in policies if p not in known]
    if unknown:
        raise ValueError(f"unknown policy name(s) {unknown}; known: {list(known)}")
    return tuple(policies)


def strongest(rows: Sequence[CalibrationRow]) -> dict[str, CalibrationRow]:
    """Per scenario, the row of the strongest scripted policy (highest win rate; the floor and the
    references of :func:`reference_policies` excluded)."""
    best: dict[str, CalibrationRow] = {}
    for r in rows:
        if r.policy != FLOOR and r.policy not in reference_policies() and (
                r.scenario not in best or r.win_rate > best[r.scenario].win_rate):
            best[r.scenario] = r
    return best


def band_violations(rows: Sequence[CalibrationRow]) -> list[str]:
    """The design bands checked on a table: a list of violations (empty when all hold).

    The strongest scripted policy wins 60-80% with 4 obstacles, 55-85% with 8 (other obstacle
    counts are not banded); the floor (stand-still) wins at most 10%.
    """
    out = []
    for r in rows:
        if r.policy == FLOOR and r.win_rate > FLOOR_MAX:
            out.append(f"{FLOOR} at {r.scenario}: {r.win_rate:.0%} > {FLOOR_MAX:.0%}")
    for s, r in strongest(rows).items():
        lo, hi = BANDS.get(r.n_obstacles, (0.0, 1.0))
        if not lo <= r.win_rate <= hi:
            out.append(f"strongest ({r.policy}) at {s}: {r.win_rate:.0%} outside [{lo:.0%}, {hi:.0%}]")
    return out


# --------------------------------------------------------------------------------------------
# the fit
def strongest_rate(cfg: ScenarioConfig, n: int, seed: int,
                   policies: Sequence[str] | None = None) -> tuple[float, float, str]:
    """(win rate on n instances, on the first FIT_SUBSET of them, policy) of the strongest policy."""
    best = (-1.0, -1.0, "")
    for pol in check_policies(policies):
        if pol == FLOOR or pol in reference_policies():
            continue
        won = run_instances(cfg, scripted_policies()[pol](), n, seed)["outcome"] == PURSUERS_WIN
        rate = (float(won.mean()), float(won[:FIT_SUBSET].mean()), pol)
        best = max(best, rate)
    return best


def fit_scale(cfg: ScenarioConfig, n: int = 100, seed: int = CALIBRATION_SEED,
              policies: Sequence[str] | None = None, iterations: int = 12,
              tolerance: float = 0.03) -> dict[str, object]:
    """Bisect ``capture_radius_scale`` so that the strongest scripted policy wins in band.

    The strongest policy's win rate grows with the capture radii. Scale 1 (the paper's radii) is
    kept when it is in band on the n instances and on their first :data:`FIT_SUBSET`; otherwise
    the bisection on :data:`FIT_RANGE` aims at :data:`FIT_TARGET` (stopping once a scale is in
    band within ``tolerance`` of it) and returns, of the scales it tried, the one closest to the
    target whose two rates are both in band (rounded to 1e-3).
    """
    lo_band, hi_band = BANDS[cfg.n_obstacles if cfg.n_obstacles in BANDS else 4]

    def score(scale: float) -> tuple[float, float, str]:
        return strongest_rate(cfg.replace(capture_radius_scale=scale), n, seed, policies)

    def ok(rates: tuple[float, float, str]) -> bool:
        return lo_band <= rates[0] <= hi_band and lo_band <= rates[1] <= hi_band

    tried = {1.0: score(1.0)}
    if not ok(tried[1.0]):
        lo, hi = FIT_RANGE
        for _ in range(iterations):
            mid = round((lo + hi) / 2, 3)
            if mid in tried:
                break
            tried[mid] = score(mid)
            if ok(tried[mid]) and abs(tried[mid][0] - FIT_TARGET) <= tolerance:
                break
            lo, hi = (mid, hi) if tried[mid][0] < FIT_TARGET else (lo, mid)
    good = [s for s in tried if ok(tried[s])]
    if not good:
        raise RuntimeError(f"no capture_radius_scale in {sorted(tried)} puts {cfg.name} in band "
                           f"[{lo_band:.0%}, {hi_band:.0%}]: {tried}")
    best = 1.0 if ok(tried[1.0]) else min(good, key=lambda s: (abs(tried[s][0] - FIT_TARGET), s))
    rate, subset, pol = tried[best]
    return {"scale": best, "win_rate": rate, "subset_win_rate": subset, "policy": pol, "tried": len(tried)}


def fit_preset(cfg: ScenarioConfig, n: int = 100, seed: int = CALIBRATION_SEED,
               policies: Sequence[str] | None = None) -> dict[str, object]:
    """:func:`fit_scale` at the shortest time limit of :data:`MAX_STEPS_LADDER` (from the preset's
    own) at which the floor also stays in band (at most 10% on the n instances and their subset)."""
    for steps in [t for t in MAX_STEPS_LADDER if t >= cfg.max_steps]:
        fit = fit_scale(cfg.replace(max_steps=steps), n, seed, policies)
        fitted = cfg.replace(max_steps=steps, capture_radius_scale=fit["scale"])
        won = run_instances(fitted, scripted_policies()[FLOOR](), n, seed)["outcome"] == PURSUERS_WIN
        floor = (float(won.mean()), float(won[:FIT_SUBSET].mean()))
        if max(floor) <= FLOOR_MAX:
            return {**fit, "max_steps": steps, "floor_win_rate": floor[0]}
    raise RuntimeError(f"{cfg.name}: stand-still wins more than {FLOOR_MAX:.0%} at every time limit tried")


def table_of_fits(fits: dict[tuple[int, int], dict[str, object]], n: int, seed: int) -> FittedPresets:
    """The presets' table of the given fits (:func:`fit_preset`'s form; ``max_steps`` 300 where a
    fit has none), fitted on ``n`` instances from ``seed``."""
    settings = FitSettings(seed=seed, n_instances=n, subset=FIT_SUBSET, target=FIT_TARGET, bands=dict(BANDS),
                           floor_max=FLOOR_MAX)
    return FittedPresets(fit=settings, presets={
        key: FittedPreset(capture_radius_scale=float(v["scale"]), max_steps=int(v.get("max_steps", 300)),
                          strongest=Strongest(policy=str(v["policy"]), win_rate=float(v["win_rate"]),
                                              subset_win_rate=float(v["subset_win_rate"])))
        for key, v in sorted(fits.items())})


def fitted_table() -> dict[tuple[int, int], dict[str, object]]:
    """The presets' table as ``swarm_gym/fitted_presets.json`` holds it now, in :func:`fit_preset`'s form."""
    return {key: {"scale": p.capture_radius_scale, "max_steps": p.max_steps, "policy": p.strongest.policy,
                  "win_rate": p.strongest.win_rate, "subset_win_rate": p.strongest.subset_win_rate}
            for key, p in fitted_presets().presets.items()}


def fit_presets(sizes: Sequence[int] = PRESET_SIZES, obstacles: Sequence[int] = PRESET_OBSTACLES, n: int = 100,
                seed: int = CALIBRATION_SEED, write: bool = True, progress: Callable[[str], None] = print,
                path: str | os.PathLike = FITTED_PATH) -> dict[tuple[int, int], dict[str, object]]:
    """Fit the given presets and (``write``) rewrite the table at ``path`` atomically: the presets
    fitted replace their rows, the others keep theirs (a partial refit loses nothing)."""
    fits = {}
    for k in obstacles:
        for size in sizes:
            cfg = scenario_config(f"V{size}", k, family="paper")
            fits[(size, k)] = fit = fit_preset(cfg, n, seed)
            progress(f"V{size} with {k} obstacles: capture_radius_scale {fit['scale']}, max_steps {fit['max_steps']} "
                     f"-> {fit['policy']} {fit['win_rate']:.0%} (first {FIT_SUBSET}: {fit['subset_win_rate']:.0%}), "
                     f"stand-still {fit['floor_win_rate']:.0%}")
    if write:
        write_fitted(table_of_fits({**fitted_table(), **fits}, n, seed), path)
    return fits


def to_markdown(rows: Sequence[CalibrationRow]) -> str:
    """The table as GitHub Markdown: one line per scenario (with its capture-radius scale and time
    limit), one column per policy: W.R. [95% Wilson CI] (captured fraction / arrived fraction /
    collisions per episode), the strongest in bold. Rows of several families or obstacle counts
    give one titled table each."""
    groups = list(dict.fromkeys((r.family, r.n_obstacles) for r in rows))
    if len(groups) > 1:
        return "\n".join(f"{fam} presets, {k} obstacles:\n\n" +
                         _markdown_table([r for r in rows if (r.family, r.n_obstacles) == (fam, k)])
                         for fam, k in groups)
    return _markdown_table(rows)


def _markdown_table(rows: Sequence[CalibrationRow]) -> str:
    pols = list(dict.fromkeys(r.policy for r in rows))
    scen = list(dict.fromkeys(r.scenario for r in rows))
    cell = {(r.scenario, r.policy): r for r in rows}
    head = "| scenario | rho_c scale | T_l | n | " + " | ".join(pols) + " |"
    lines = [head, "|---|---|---|---|" + "---|" * len(pols)]
    best = {s: r.policy for s, r in strongest(rows).items()}
    for s in scen:
        first = next(cell[(s, p)] for p in pols if (s, p) in cell)
        cells = []
        for p in pols:
            r = cell.get((s, p))
            text = "" if r is None else (f"{r.win_rate:.0%} [{r.ci_low:.0%}, {r.ci_high:.0%}] "
                                         f"({r.captured_fraction:.2f} / {r.arrived_fraction:.2f} / {r.collisions:.0f})")
            cells.append(f"**{text}**" if r is not None and best.get(s) == p else text)
        lines.append(f"| {s} | {first.capture_radius_scale:g} | {first.max_steps} | {first.n_instances} | "
                     + " | ".join(cells) + " |")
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
    parser.add_argument("--n-instances", type=int, default=100,
                        help=f"fixed instances per scenario (at most {MAX_INSTANCES})")
    parser.add_argument("--obstacles", type=int, nargs="+", default=list(PRESET_OBSTACLES),
                        help="moving obstacles per world (one table each)")
    parser.add_argument("--families", nargs="+", default=list(FAMILIES), choices=list(FAMILIES),
                        help="preset families: calibrated (the defaults) and paper (the paper's radii everywhere)")
    parser.add_argument("--density-scaled", action="store_true",
                        help="arena width and start bands scaled with sqrt(N / 10)")
    parser.add_argument("--scenarios", nargs="+", default=list(DEFAULT_SCENARIOS), type=scenario_argument,
                        help="preset names (any case), e.g. V10 V20")
    parser.add_argument("--policies", nargs="+", default=None,
                        help=f"scripted policies (default: all; built in: {', '.join(POLICIES)}, plus the "
                             f"entry points of {ENTRY_POINT_GROUP}, e.g. the paper's baselines)")
    parser.add_argument("--seed", type=int, default=CALIBRATION_SEED, help="base seed: instance k uses seed + k")
    parser.add_argument("--out", action="append", default=[],
                        help="also write the table here (.md or .csv); may be repeated")
    parser.add_argument("--check", action="store_true",
                        help="exit 1 when the calibrated family leaves the design bands")
    parser.add_argument("--fit", action="store_true",
                        help=f"first refit capture_radius_scale per preset and rewrite swarm_gym/{FITTED_PATH.name}")
    return parser


def run_from_args(args: argparse.Namespace) -> int:
    check_int("--n-instances", args.n_instances, maximum=MAX_INSTANCES)
    bad_k = [k for k in args.obstacles if k < 0]
    if bad_k:
        raise ValueError(f"--obstacles must be >= 0, got {bad_k}")
    if args.fit:
        sizes = sorted({preset(s).n_pursuers for s in args.scenarios})
        start = time.perf_counter()
        fit_presets(sizes, [k for k in args.obstacles if k in PRESET_OBSTACLES], args.n_instances, args.seed)
        print(f"fitted in {time.perf_counter() - start:.1f} s; wrote {FITTED_PATH.name}")
    start = time.perf_counter()
    arena = "density-scaled arena" if args.density_scaled else "the paper's arena (40 x 20 m)"
    all_rows, bad = [], []
    for family in args.families:
        for k in args.obstacles:
            rows = calibration_table(args.scenarios, args.n_instances, k, args.density_scaled, args.policies,
                                     args.seed, family)
            all_rows += rows
            print(f"\n{family} presets, {k} obstacles, {arena}, {args.n_instances} instances from seed {args.seed}; "
                  "W.R. [95% CI] (captured / arrived fraction / collisions), strongest in bold:")
            print(to_markdown(rows), end="")
            for line in band_violations(rows):
                print(f"band: {family}: {line}")
                bad += [line] if family == "calibrated" else []
    print(f"({time.perf_counter() - start:.1f} s)")
    for path in args.out:
        write_table(all_rows, path)
        print(f"wrote {path}")
    return 1 if (args.check and bad) else 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m swarm_gym.calibrate", description=__doc__.split("\n")[0])
    parser = add_arguments(parser)
    return run_from_args(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())

"""The calibration's games: fixed instances of a preset played by scripted policies, as one batch.

Instance k of a set with base seed s is the world drawn by ``numpy.random.default_rng(s + k)``,
the world an env gives after ``reset(seed=s + k)``; instance k is the same whatever the number of
instances (the first 60 of a 100-instance run are a 60-instance run). With the default base seed
:data:`CALIBRATION_SEED` they are the evaluation instances of ``agents.evaluation``
(``swarm_gym.constants.EVAL_SEED``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from swarm_gym.calibrate.registry import check_policies, scripted_policies
from swarm_gym.constants import EVAL_SEED as CALIBRATION_SEED
from swarm_gym.constants import MAX_INSTANCES
from swarm_gym.engine import ONGOING, PURSUERS_WIN, SwarmEngine
from swarm_gym.scenario import FAMILIES, PRESET_SIZES, ScenarioConfig, preset
from swarm_gym.stats import wilson_interval
from swarm_gym.validation import check_int

DEFAULT_SCENARIOS = tuple(f"V{n}" for n in PRESET_SIZES)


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
    :param policies: names from :func:`~swarm_gym.calibrate.registry.scripted_policies` (default: all).
    """
    policies = check_policies(policies)
    rows = []
    for name in scenarios:
        n = n_instances[name] if isinstance(n_instances, dict) else n_instances
        rows += play(scenario_config(name, n_obstacles, density_scaled, family), policies, n, seed, family)
    return rows


def wins_of(cfg: ScenarioConfig, policy: str, n: int, seed: int) -> np.ndarray:
    """Per instance, whether the pursuers of ``policy`` (a name of the registry) win: shape (n,), bool."""
    return run_instances(cfg, scripted_policies()[policy](), n, seed)["outcome"] == PURSUERS_WIN

"""The fit of the calibrated presets: ``capture_radius_scale`` and ``max_steps`` per preset.

:func:`fit_scale` bisects the capture-radius scale (the search itself:
:func:`~swarm_gym.calibrate.bands.bisect_scale`) so that the strongest scripted policy wins inside
its band on the fixed instances; :func:`fit_preset` raises the time limit along
:data:`MAX_STEPS_LADDER` where the floor (stand-still) would otherwise win more than
:data:`~swarm_gym.calibrate.bands.FLOOR_MAX` by time-outs; :func:`fit_presets` writes the values
into the presets' table, ``swarm_gym/fitted_presets.json`` (:mod:`swarm_gym.fitted`).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence

from swarm_gym.calibrate.bands import (
    BANDS,
    FIT_TARGET,
    FLOOR,
    FLOOR_MAX,
    Rates,
    bisect_scale,
    choose_scale,
    fit_band,
)
from swarm_gym.calibrate.registry import check_policies, reference_policies
from swarm_gym.calibrate.runner import CALIBRATION_SEED, scenario_config, wins_of
from swarm_gym.fitted import (
    FITTED_PATH,
    FitSettings,
    FittedPreset,
    FittedPresets,
    Strongest,
    fitted_presets,
    write_fitted,
)
from swarm_gym.scenario import PRESET_OBSTACLES, PRESET_SIZES, ScenarioConfig

#: instances of the fast test's subset (the first ones of the set) must stay in band too
FIT_SUBSET = 60
#: the second knob: time limits tried, shortest first, until the floor is in band as well
MAX_STEPS_LADDER = (300, 350, 400, 450, 500, 600)


def strongest_rate(cfg: ScenarioConfig, n: int, seed: int, policies: Sequence[str] | None = None) -> Rates:
    """(win rate on n instances, on the first FIT_SUBSET of them, policy) of the strongest policy."""
    best = (-1.0, -1.0, "")
    for pol in check_policies(policies):
        if pol == FLOOR or pol in reference_policies():
            continue
        won = wins_of(cfg, pol, n, seed)
        best = max(best, (float(won.mean()), float(won[:FIT_SUBSET].mean()), pol))
    return best


def fit_scale(cfg: ScenarioConfig, n: int = 100, seed: int = CALIBRATION_SEED,
              policies: Sequence[str] | None = None, iterations: int = 12,
              tolerance: float = 0.03) -> dict[str, object]:
    """Bisect ``capture_radius_scale`` so that the strongest scripted policy wins in band.

    The strongest policy's win rate grows with the capture radii. Scale 1 (the paper's radii) is
    kept when it is in band on the n instances and on their first :data:`FIT_SUBSET`; otherwise
    the bisection on :data:`~swarm_gym.calibrate.bands.FIT_RANGE` aims at
    :data:`~swarm_gym.calibrate.bands.FIT_TARGET` (stopping once a scale is in band within
    ``tolerance`` of it) and returns, of the scales it tried, the one closest to the target whose
    two rates are both in band (rounded to 1e-3).
    """
    band = fit_band(cfg.n_obstacles)
    tried = bisect_scale(lambda scale: strongest_rate(cfg.replace(capture_radius_scale=scale), n, seed, policies),
                         band, iterations, tolerance)
    best = choose_scale(tried, band)
    if best is None:
        raise RuntimeError(f"no capture_radius_scale in {sorted(tried)} puts {cfg.name} in band "
                           f"[{band[0]:.0%}, {band[1]:.0%}]: {tried}")
    rate, subset, pol = tried[best]
    return {"scale": best, "win_rate": rate, "subset_win_rate": subset, "policy": pol, "tried": len(tried)}


def fit_preset(cfg: ScenarioConfig, n: int = 100, seed: int = CALIBRATION_SEED,
               policies: Sequence[str] | None = None) -> dict[str, object]:
    """:func:`fit_scale` at the shortest time limit of :data:`MAX_STEPS_LADDER` (from the preset's
    own) at which the floor also stays in band (at most 10% on the n instances and their subset)."""
    for steps in [t for t in MAX_STEPS_LADDER if t >= cfg.max_steps]:
        fit = fit_scale(cfg.replace(max_steps=steps), n, seed, policies)
        won = wins_of(cfg.replace(max_steps=steps, capture_radius_scale=fit["scale"]), FLOOR, n, seed)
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

"""Scenario definitions: every constant of the swarm-confrontation world (paper Sec. III-A).

A :class:`ScenarioConfig` is frozen and validated at construction, so an invalid value fails
with a ``ValueError`` naming the field before any world is built. Presets ``V10`` .. ``V35``
follow the paper's naming (I pursuers versus J = I evaders) with 4 or 8 moving obstacles.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass, field, fields

import numpy as np

from swarm_gym.constants import H_FIXED
from swarm_gym.fitted import fitted_presets

PRESET_SIZES = (10, 15, 20, 25, 30, 35)


def _check_count(name: str, value: object, minimum: int) -> None:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ValueError(f"ScenarioConfig.{name} must be an integer, got {value!r}")
    if value < minimum:
        raise ValueError(f"ScenarioConfig.{name} must be >= {minimum}, got {value}")


def _check_positive(name: str, value: object, allow_zero: bool = False) -> None:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise ValueError(f"ScenarioConfig.{name} must be a finite number, got {value!r}")
    if value < 0 or (value == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"ScenarioConfig.{name} must be {bound}, got {value}")


def _check_range(name: str, value: object) -> None:
    if not (isinstance(value, tuple) and len(value) == 2):
        raise ValueError(f"ScenarioConfig.{name} must be a (low, high) tuple, got {value!r}")
    _check_positive(f"{name}[0]", value[0])
    _check_positive(f"{name}[1]", value[1])
    if value[0] > value[1]:
        raise ValueError(f"ScenarioConfig.{name} must have low <= high, got {value}")


@dataclass(frozen=True)
class ScenarioConfig:
    """All constants of one swarm-confrontation scenario.

    Distances in metres, speeds in m/s, times in seconds. The defaults are design.md's table
    (the paper's where it gives them, ours where it is silent).

    :param n_pursuers: I, the number of pursuers.
    :param n_evaders: J, the number of evaders (may differ from I).
    :param n_obstacles: K, the number of moving obstacles (may be 0).
    :param arena_length: D1, the arena spans x in [-D1/2, D1/2] (eq. 0).
    :param arena_width: D2, the arena spans y in [-D2/2, D2/2] (eq. 0).
    :param pursuer_start_x: centre x of the pursuers' start band.
    :param evader_start_x: centre x of the evaders' start band (D3 = evader_start_x - pursuer_start_x).
    :param start_depth: extent of each start band along x.
    :param start_width: extent of each start band along y.
    :param target: the evaders' target point.
    :param target_radius: an evader within this distance of the target has arrived.
    :param dt: time step delta-t of eq. 13_1.
    :param max_steps: episode horizon in steps (T_l).
    :param capture_radius_range: rho_c spread evenly over ``n_ability_levels`` levels (the paper's
        0.6-1.0 m).
    :param capture_radius_scale: the calibration knob: every rho_c is ``capture_radius_range``'s
        level times this factor (1 = the paper's radii). The calibrated presets set it per size
        (``swarm_gym/fitted_presets.json``, read by :mod:`swarm_gym.fitted`; why this knob:
        docs/calibration.md).
    :param pursuer_vmax_range: pursuers' v_max spread evenly over the levels.
    :param evader_vmax_range: evaders' v_max spread evenly over the levels.
    :param n_ability_levels: number of ability levels; agent i has level ``i % n_ability_levels``.
    :param agent_radius: rho_u.
    :param start_spacing: minimum centre distance between two agents of one side at t = 0, so that
        no agents overlap at the start (ours; must be > 2 rho_u for no contact at t = 0).
    :param obstacle_radius: rho_o.
    :param obstacle_speed_range: obstacle speed drawn uniformly in this range each interval.
    :param obstacle_interval: steps between obstacle velocity resamples.
    :param influence_range: APF repulsion cut-off of the evaders (eq. 38).
    :param density_scaled: scale arena width and start bands with sqrt(max(I, J) / 10), keeping
        the agent density of V10 (our option for the generalization experiments).
    :param r_a: capture bonus of eq. 9.
    :param r_b: obstacle-threat constant of eq. 11.
    :param r_c: neighbour-threat constant of eq. 12.
    :param d_thr: threat distance of eqs. 11-12.
    :param w1: weight between local and global allocation rewards (eq. 4).
    :param w2: weight between intrinsic and avoidance rewards (eq. 13).
    :param route_reward: eq. 9's distance term measures a pursuer's distance to its evader's
        straight route to the target (the foot point) while it is ahead of the evader on that
        route, and to the evader otherwise; the capture bonus still needs the evader within
        rho_c (ours: eq. 9 pays for chasing, so the lower layer's updates pull an interception
        policy back towards chasing; docs/notebook/2026-12-20-route-reward.md). False: eq. 9 as the paper.
    :param interaction_step: default interaction step H between two allocations
        (:data:`~swarm_gym.constants.H_FIXED`).
    """

    n_pursuers: int = 10
    n_evaders: int = 10
    n_obstacles: int = 4
    arena_length: float = 40.0
    arena_width: float = 20.0
    pursuer_start_x: float = -12.0
    evader_start_x: float = 18.0
    start_depth: float = 4.0
    start_width: float = 16.0
    target: tuple[float, float] = (-18.0, 0.0)
    target_radius: float = 2.0
    dt: float = 0.25
    max_steps: int = 300
    capture_radius_range: tuple[float, float] = (0.6, 1.0)
    capture_radius_scale: float = 1.0
    pursuer_vmax_range: tuple[float, float] = (0.5, 0.5)
    evader_vmax_range: tuple[float, float] = (0.6, 1.0)
    n_ability_levels: int = 5
    agent_radius: float = 0.2
    start_spacing: float = 0.5
    obstacle_radius: float = 0.5
    obstacle_speed_range: tuple[float, float] = (0.2, 0.5)
    obstacle_interval: int = 25
    influence_range: float = 2.0
    density_scaled: bool = False
    r_a: float = 3.0
    r_b: float = 0.3
    r_c: float = 0.3
    d_thr: float = 0.4
    w1: float = 0.5
    w2: float = 0.5
    route_reward: bool = False
    interaction_step: int = H_FIXED
    name: str = field(default="custom", compare=False)

    def __post_init__(self) -> None:
        _check_count("n_pursuers", self.n_pursuers, 1)
        _check_count("n_evaders", self.n_evaders, 1)
        _check_count("n_obstacles", self.n_obstacles, 0)
        _check_count("max_steps", self.max_steps, 1)
        _check_count("n_ability_levels", self.n_ability_levels, 1)
        _check_count("obstacle_interval", self.obstacle_interval, 1)
        _check_count("interaction_step", self.interaction_step, 1)
        for name in ("arena_length", "arena_width", "start_depth", "start_width", "target_radius",
                     "dt", "agent_radius", "obstacle_radius", "influence_range", "capture_radius_scale"):
            _check_positive(name, getattr(self, name))
        for name in ("r_a", "r_b", "r_c", "d_thr", "start_spacing"):
            _check_positive(name, getattr(self, name), allow_zero=True)
        for name in ("w1", "w2"):
            _check_positive(name, getattr(self, name), allow_zero=True)
            if getattr(self, name) > 1:
                raise ValueError(f"ScenarioConfig.{name} must lie in [0, 1], got {getattr(self, name)}")
        if not isinstance(self.route_reward, bool):
            raise ValueError(f"ScenarioConfig.route_reward must be true or false, got {self.route_reward!r}")
        for name in ("capture_radius_range", "pursuer_vmax_range", "evader_vmax_range",
                     "obstacle_speed_range"):
            _check_range(name, getattr(self, name))
        if not (isinstance(self.target, tuple) and len(self.target) == 2):
            raise ValueError(f"ScenarioConfig.target must be an (x, y) tuple, got {self.target!r}")
        hx, hy = self.half_extent
        tx, ty = self.target
        if not (-hx <= tx <= hx and -hy <= ty <= hy):
            raise ValueError(f"ScenarioConfig.target {self.target} lies outside the arena (+-{hx}, +-{hy})")
        for side, cx in (("pursuer", self.pursuer_start_x), ("evader", self.evader_start_x)):
            x0, x1 = cx - self.start_depth / 2, cx + self.start_depth / 2
            half_w = self.scaled_start_width / 2
            if x0 < -hx or x1 > hx or half_w > hy:
                raise ValueError(
                    f"ScenarioConfig.{side}_start_x/start_depth/start_width: the {side} start area "
                    f"x in [{x0}, {x1}], y in [{-half_w}, {half_w}] lies outside the arena "
                    f"x in [{-hx}, {hx}], y in [{-hy}, {hy}]"
                )
        # start spacing: a side's discs of diameter start_spacing must fill at most 40% of its band
        # (random sequential placement jams near 55%), so that spaced starts can always be drawn
        band = self.start_depth * self.scaled_start_width
        for side, n in (("pursuer", self.n_pursuers), ("evader", self.n_evaders)):
            if n * math.pi * (self.start_spacing / 2) ** 2 > 0.4 * band:
                raise ValueError(
                    f"ScenarioConfig.start_spacing {self.start_spacing} is too large for {n} {side}s in a "
                    f"{self.start_depth} x {self.scaled_start_width} m start band")

    # ----------------------------------------------------------------------------------------
    @property
    def scale(self) -> float:
        """Width scale factor: sqrt(max(I, J) / 10) when density-scaled, else 1."""
        if not self.density_scaled:
            return 1.0
        return max(1.0, math.sqrt(max(self.n_pursuers, self.n_evaders) / 10.0))

    @property
    def half_extent(self) -> tuple[float, float]:
        """(D1 / 2, D2 / 2) of eq. 0, after density scaling of the width."""
        return self.arena_length / 2.0, self.arena_width * self.scale / 2.0

    @property
    def scaled_start_width(self) -> float:
        return self.start_width * self.scale

    def _levels(self, n: int, lo_hi: tuple[float, float]) -> np.ndarray:
        levels = np.linspace(lo_hi[0], lo_hi[1], self.n_ability_levels)
        return levels[np.arange(n) % self.n_ability_levels].astype(np.float64)

    @property
    def capture_radii(self) -> np.ndarray:
        """rho_c of each pursuer, shape (I,): the level's radius times ``capture_radius_scale``."""
        return self._levels(self.n_pursuers, self.capture_radius_range) * self.capture_radius_scale

    @property
    def pursuer_vmax(self) -> np.ndarray:
        """v_max of each pursuer, shape (I,)."""
        return self._levels(self.n_pursuers, self.pursuer_vmax_range)

    @property
    def evader_vmax(self) -> np.ndarray:
        """v_max of each evader, shape (J,)."""
        return self._levels(self.n_evaders, self.evader_vmax_range)

    @property
    def pursuer_levels(self) -> np.ndarray:
        """Ability level of each pursuer, shape (I,), in [0, n_ability_levels)."""
        return np.arange(self.n_pursuers) % self.n_ability_levels

    def replace(self, **overrides: object) -> ScenarioConfig:
        """A copy with some fields changed (validated again)."""
        known = {f.name for f in fields(self)}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise ValueError(f"unknown ScenarioConfig field(s): {', '.join(unknown)}")
        return dataclasses.replace(self, **overrides)


FAMILIES = ("calibrated", "paper")
PRESET_OBSTACLES = (4, 8)


def parse_preset(name: str) -> tuple[int, int, str]:
    """``"V20"`` -> (20, 4, "calibrated"); ``"V20-O8"``, ``"v20-o8-paper"``, ``"V20-PAPER"`` likewise.

    :raises ValueError: naming the preset list when ``name`` is not a preset.
    """
    if not isinstance(name, str):
        raise ValueError(f"scenario must be a preset name or a ScenarioConfig, got {type(name).__name__}")
    parts = name.upper().replace("_", "-").split("-")
    base, rest = parts[0], parts[1:]
    family = "calibrated"
    if rest and rest[-1] == "PAPER":
        family, rest = "paper", rest[:-1]
    if (not base.startswith("V") or not base[1:].isdigit() or int(base[1:]) not in PRESET_SIZES
            or len(rest) > 1):
        raise ValueError(f"unknown scenario {name!r}; presets are {', '.join(list_presets())}")
    k = 4
    if rest:
        if rest[0] not in ("O4", "O8"):
            raise ValueError(f"unknown obstacle suffix in {name!r}; use -O4 or -O8")
        k = int(rest[0][1:])
    return int(base[1:]), k, family


def scenario_name(name: str) -> str:
    """The canonical spelling of a preset name: a preset may be written in any case, with ``_`` for
    ``-`` and with the default ``-O4`` (``"v20_o8"`` -> ``"V20-O8"``, ``"v10-o4"`` -> ``"V10"``,
    ``"v20-paper"`` -> ``"V20-paper"``); every command and :class:`~agents.itm.config.ITMConfig`
    carry it on in this spelling, so that a run, its files and its resume name one scenario.

    :raises ValueError: naming the preset list when ``name`` is not a preset.
    """
    n, k, family = parse_preset(name)
    return f"V{n}" + ("" if k == 4 else f"-O{k}") + ("-paper" if family == "paper" else "")


def scenario_argument(text: str) -> str:
    """``argparse``'s ``type=`` of a ``--scenario`` option: :func:`scenario_name`, its error the
    option's one-line usage error."""
    import argparse

    try:
        return scenario_name(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def calibrated_values(n: int, n_obstacles: int) -> dict[str, object]:
    """The fitted fields (``capture_radius_scale``, ``max_steps``) of the calibrated preset with
    ``n`` agents per side.

    Fitted for 4 and 8 obstacles (``python -m swarm_gym.calibrate --fit``, which writes
    ``swarm_gym/fitted_presets.json``); other obstacle counts (an override such as
    ``n_obstacles=0``) take the 4-obstacle values.
    """
    fitted = fitted_presets().presets.get((n, n_obstacles if n_obstacles in PRESET_OBSTACLES else 4))
    if fitted is None:
        return {}
    return {"capture_radius_scale": fitted.capture_radius_scale, "max_steps": fitted.max_steps}


def preset(name: str, **overrides: object) -> ScenarioConfig:
    """A named preset: ``"V10"`` .. ``"V35"`` (4 obstacles) or ``"V20-O8"`` (8 obstacles), from the
    calibrated family by default, or the paper-constant family with the suffix ``-paper``
    (``"V20-paper"``, ``"V20-O8-paper"``: every size with the paper's capture radii).

    The calibrated family differs from the paper's constants in ``capture_radius_scale`` and, where
    the floor needs it, the time limit ``max_steps``, fitted per size and obstacle count so that
    the strongest scripted policy wins inside the design bands (docs/calibration.md). Keyword
    overrides replace fields, e.g. ``preset("V10", n_obstacles=8, max_steps=100)``; an
    ``n_obstacles`` override takes the values fitted for that obstacle count, an explicit
    ``capture_radius_scale`` or ``max_steps`` wins over the table.
    """
    n, k, family = parse_preset(name)
    k_eff = overrides.get("n_obstacles", k)
    fitted: dict[str, object] = {}
    if family == "calibrated" and isinstance(k_eff, int) and not isinstance(k_eff, bool):
        fitted = calibrated_values(n, k_eff)
    cfg = ScenarioConfig(n_pursuers=n, n_evaders=n, n_obstacles=k, name=scenario_name(name), **fitted)
    return cfg.replace(**overrides) if overrides else cfg


def list_presets(family: str | None = None) -> list[str]:
    """The preset names: the calibrated family (default), ``"paper"``, or ``"all"``."""
    fams = {None: ("calibrated",), "calibrated": ("calibrated",), "paper": ("paper",), "all": FAMILIES}
    if family not in fams:
        raise ValueError(f"family must be one of {FAMILIES} or 'all', got {family!r}")
    return [f"V{n}{suffix}{'-paper' if fam == 'paper' else ''}" for fam in fams[family]
            for n in PRESET_SIZES for suffix in ("", "-O8")]


def resolve(scenario: str | ScenarioConfig | None, **overrides: object) -> ScenarioConfig:
    """A ScenarioConfig from a preset name, a config, or None (V10), with overrides applied."""
    if scenario is None:
        scenario = "V10"
    if isinstance(scenario, str):
        return preset(scenario, **overrides)
    if isinstance(scenario, ScenarioConfig):
        return scenario.replace(**overrides) if overrides else scenario
    raise ValueError(f"scenario must be a preset name or a ScenarioConfig, got {type(scenario).__name__}")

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
    :param capture_radius_range: rho_c spread evenly over ``n_ability_levels`` levels.
    :param pursuer_vmax_range: pursuers' v_max spread evenly over the levels.
    :param evader_vmax_range: evaders' v_max spread evenly over the levels.
    :param n_ability_levels: number of ability levels; agent i has level ``i % n_ability_levels``.
    :param agent_radius: rho_u.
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
    :param interaction_step: default interaction step H between two allocations.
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
    pursuer_vmax_range: tuple[float, float] = (0.5, 0.5)
    evader_vmax_range: tuple[float, float] = (0.6, 1.0)
    n_ability_levels: int = 5
    agent_radius: float = 0.2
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
    interaction_step: int = 16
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
                     "dt", "agent_radius", "obstacle_radius", "influence_range"):
            _check_positive(name, getattr(self, name))
        for name in ("r_a", "r_b", "r_c", "d_thr"):
            _check_positive(name, getattr(self, name), allow_zero=True)
        for name in ("w1", "w2"):
            _check_positive(name, getattr(self, name), allow_zero=True)
            if getattr(self, name) > 1:
                raise ValueError(f"ScenarioConfig.{name} must lie in [0, 1], got {getattr(self, name)}")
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
        """rho_c of each pursuer, shape (I,)."""
        return self._levels(self.n_pursuers, self.capture_radius_range)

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


def preset(name: str, **overrides: object) -> ScenarioConfig:
    """A named preset: ``"V10"`` .. ``"V35"`` (4 obstacles) or ``"V20-O8"`` (8 obstacles).

    Keyword overrides replace fields, e.g. ``preset("V10", n_obstacles=8, max_steps=100)``.
    """
    key = name.upper().replace("_", "-")
    base, _, obs = key.partition("-")
    if not base.startswith("V") or not base[1:].isdigit() or int(base[1:]) not in PRESET_SIZES:
        raise ValueError(f"unknown scenario {name!r}; presets are {', '.join(list_presets())}")
    n = int(base[1:])
    k = 4
    if obs:
        if obs not in ("O4", "O8"):
            raise ValueError(f"unknown obstacle suffix in {name!r}; use -O4 or -O8")
        k = int(obs[1:])
    cfg = ScenarioConfig(n_pursuers=n, n_evaders=n, n_obstacles=k, name=name.upper())
    return cfg.replace(**overrides) if overrides else cfg


def list_presets() -> list[str]:
    return [f"V{n}{suffix}" for n in PRESET_SIZES for suffix in ("", "-O8")]


def resolve(scenario: str | ScenarioConfig | None, **overrides: object) -> ScenarioConfig:
    """A ScenarioConfig from a preset name, a config, or None (V10), with overrides applied."""
    if scenario is None:
        scenario = "V10"
    if isinstance(scenario, str):
        return preset(scenario, **overrides)
    if isinstance(scenario, ScenarioConfig):
        return scenario.replace(**overrides) if overrides else scenario
    raise ValueError(f"scenario must be a preset name or a ScenarioConfig, got {type(scenario).__name__}")

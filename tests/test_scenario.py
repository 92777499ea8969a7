"""ScenarioConfig: presets, overrides, validation and the density-scaled variant (paper Sec. III-A)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from swarm_gym.engine import SwarmEngine
from swarm_gym.scenario import PRESET_SIZES, ScenarioConfig, list_presets, preset, resolve


# ------------------------------------------------------------------------------------------------
# presets and overrides
@pytest.mark.parametrize("size", PRESET_SIZES)
@pytest.mark.parametrize("n_obstacles", [4, 8])
def test_presets_sizes_and_obstacles(size: int, n_obstacles: int) -> None:
    name = f"V{size}" if n_obstacles == 4 else f"V{size}-O8"
    cfg = preset(name)
    assert (cfg.n_pursuers, cfg.n_evaders, cfg.n_obstacles) == (size, size, n_obstacles)
    assert cfg.name == name
    # the explicit -O4 / -O8 suffix and lower case spell the same scenario
    assert preset(f"v{size}-o{n_obstacles}") == cfg
    assert name in list_presets()


def test_preset_list_is_sizes_times_obstacles() -> None:
    assert sorted(list_presets()) == sorted(
        [f"V{n}" for n in (10, 15, 20, 25, 30, 35)] + [f"V{n}-O8" for n in (10, 15, 20, 25, 30, 35)])
    assert list_presets("paper") == [f"{name}-paper" for name in list_presets()]
    assert sorted(list_presets("all")) == sorted(list_presets() + list_presets("paper"))
    for name in list_presets("all"):                   # every listed name is a preset of its own name
        assert preset(name).name == name
    with pytest.raises(ValueError, match="family"):
        list_presets("fitted")


@pytest.mark.parametrize("name", ["V20-paper", "v20-o8-PAPER", "V20_O8_paper"])
def test_paper_family_by_name(name: str) -> None:
    cfg = preset(name)
    assert cfg.capture_radius_scale == 1.0 and cfg.max_steps == 300 and cfg.name.endswith("-paper")
    assert cfg.n_pursuers == 20 and cfg.n_obstacles == (8 if "8" in name[3:] else 4)


@pytest.mark.parametrize("name", ["V12", "V40", "X10", "V", "V20-O5", "V20-8", "20", "V20-O8-O4", "V20-fitted"])
def test_unknown_preset_raises(name: str) -> None:
    with pytest.raises(ValueError, match="unknown"):
        preset(name)


def test_paper_constants_in_default() -> None:
    """The constants the paper itself gives (Sec. V-A): 40 x 20 m arena, radii 0.2 / 0.5 m,
    rho_c evenly 0.6..1.0 m and evader v_max evenly 0.6..1.0 m/s over 5 levels, pursuer v_max 0.5,
    in the paper-constant family; the calibrated V10 differs in its capture radii alone."""
    cfg = preset("V10-paper")
    assert ScenarioConfig() == cfg and cfg.capture_radius_scale == 1.0 and cfg.max_steps == 300
    calibrated = preset("V10")
    assert calibrated.replace(capture_radius_scale=1.0) == cfg
    np.testing.assert_allclose(calibrated.capture_radii, cfg.capture_radii * calibrated.capture_radius_scale)
    assert (cfg.arena_length, cfg.arena_width) == (40.0, 20.0)
    assert cfg.half_extent == (20.0, 10.0)
    assert (cfg.agent_radius, cfg.obstacle_radius) == (0.2, 0.5)
    levels = np.array([0.6, 0.7, 0.8, 0.9, 1.0])
    np.testing.assert_allclose(cfg.capture_radii, np.concatenate([levels, levels]))
    np.testing.assert_allclose(cfg.evader_vmax, np.concatenate([levels, levels]))
    np.testing.assert_array_equal(cfg.pursuer_vmax, np.full(10, 0.5))
    np.testing.assert_array_equal(cfg.pursuer_levels, np.arange(10) % 5)
    assert cfg.obstacle_speed_range == (0.2, 0.5)


def test_overrides_apply_and_revalidate() -> None:
    cfg = preset("V10", n_obstacles=8, max_steps=100)
    assert (cfg.n_pursuers, cfg.n_obstacles, cfg.max_steps) == (10, 8, 100)
    # everything not overridden keeps the preset's value
    assert cfg.dt == preset("V10").dt
    again = cfg.replace(dt=0.1)
    assert again.dt == 0.1 and again.max_steps == 100
    with pytest.raises(ValueError, match="n_pursuers"):
        cfg.replace(n_pursuers=0)
    with pytest.raises(ValueError, match="no_such_field"):
        preset("V10", no_such_field=3)


def test_resolve() -> None:
    assert resolve(None) == preset("V10")
    assert resolve("V20", n_obstacles=8) == preset("V20-O8")
    base = preset("V15")
    assert resolve(base) is base
    assert resolve(base, max_steps=7).max_steps == 7
    with pytest.raises(ValueError, match="scenario"):
        resolve(10)  # type: ignore[arg-type]


def test_config_is_frozen() -> None:
    cfg = preset("V10")
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.n_pursuers = 3  # type: ignore[misc]


# ------------------------------------------------------------------------------------------------
# validation: a ValueError naming the field
@pytest.mark.parametrize(
    ("field", "value"),
    [
        # zero or negative counts
        ("n_pursuers", 0), ("n_pursuers", -3), ("n_evaders", 0), ("n_evaders", -1),
        ("n_obstacles", -1), ("max_steps", 0), ("n_ability_levels", 0), ("obstacle_interval", 0),
        ("interaction_step", 0),
        # non-integer counts, bool counts
        ("n_pursuers", 10.0), ("n_pursuers", 10.5), ("n_evaders", "10"), ("n_obstacles", 4.0),
        ("max_steps", 300.0), ("n_pursuers", True), ("n_evaders", False), ("n_obstacles", True),
        # zero or negative radii
        ("agent_radius", 0.0), ("agent_radius", -0.2), ("obstacle_radius", 0.0), ("obstacle_radius", -0.5),
        ("target_radius", 0.0), ("influence_range", -2.0),
        ("capture_radius_range", (0.0, 1.0)), ("capture_radius_range", (-0.6, 1.0)),
        ("capture_radius_range", (1.0, 0.6)), ("capture_radius_range", (0.6,)),
        # zero or negative speeds
        ("pursuer_vmax_range", (0.0, 0.5)), ("pursuer_vmax_range", (0.5, -0.5)),
        ("evader_vmax_range", (-1.0, 1.0)), ("evader_vmax_range", (0.0, 0.0)),
        ("obstacle_speed_range", (-0.2, 0.5)),
        # other non-finite or out-of-range numbers
        ("dt", 0.0), ("dt", float("nan")), ("dt", float("inf")), ("arena_length", -40.0),
        ("arena_width", 0.0), ("w1", 1.5), ("w2", -0.1), ("r_a", -1.0), ("d_thr", float("nan")),
    ],
)
def test_invalid_value_names_field(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=field):
        ScenarioConfig(**{field: value})


def test_zero_obstacles_and_numpy_integers_are_valid() -> None:
    assert ScenarioConfig(n_obstacles=0).n_obstacles == 0
    cfg = ScenarioConfig(n_pursuers=np.int64(12), n_evaders=np.int32(9))
    assert cfg.capture_radii.shape == (12,) and cfg.evader_vmax.shape == (9,)


@pytest.mark.parametrize(
    ("overrides", "field"),
    [
        ({"pursuer_start_x": -19.0}, "pursuer_start_x"),   # band x in [-21, -17], arena from -20
        ({"evader_start_x": 19.0}, "evader_start_x"),      # band x in [17, 21], arena to 20
        ({"evader_start_x": 25.0}, "evader_start_x"),
        ({"start_depth": 20.0}, "start_depth"),            # pursuer band x in [-22, -2]
        ({"start_width": 24.0}, "start_width"),            # y in [-12, 12], arena +-10
        ({"arena_width": 10.0}, "start_width"),            # start width 16 > new width 10
        ({"arena_length": 36.0}, "evader_start_x"),        # evader band [16, 20] beyond x = 18
    ],
)
def test_start_area_outside_arena(overrides: dict, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        ScenarioConfig(**overrides)


@pytest.mark.parametrize("target", [(-25.0, 0.0), (0.0, 10.5), (20.5, -10.5), (0.0, -11.0)])
def test_target_outside_arena(target: tuple[float, float]) -> None:
    with pytest.raises(ValueError, match="target"):
        ScenarioConfig(target=target)


@pytest.mark.parametrize("target", [(1.0,), (1.0, 2.0, 3.0)])
def test_target_must_be_pair_tuple(target: object) -> None:
    with pytest.raises(ValueError, match="target"):
        ScenarioConfig(target=target)  # type: ignore[arg-type]


def test_target_on_arena_edge_is_valid() -> None:
    assert ScenarioConfig(target=(-20.0, 10.0)).target == (-20.0, 10.0)


# ------------------------------------------------------------------------------------------------
# unequal counts and density scaling
def test_unequal_counts_allowed_and_engine_shapes() -> None:
    cfg = ScenarioConfig(n_pursuers=7, n_evaders=12, n_obstacles=3)
    assert cfg.capture_radii.shape == (7,) and cfg.pursuer_vmax.shape == (7,)
    assert cfg.evader_vmax.shape == (12,)
    eng = SwarmEngine(cfg, n_worlds=2, seed=0)
    eng.reset()
    assert eng.p_pos.shape == (2, 7, 2) and eng.e_pos.shape == (2, 12, 2) and eng.o_pos.shape == (2, 3, 2)
    ev = eng.step(np.zeros((2, 7, 2)))
    assert ev.new_captures.shape == (2, 12) and ev.pursuer_collisions.shape == (2, 7)


@pytest.mark.parametrize("size", PRESET_SIZES)
def test_density_scaled_widens_by_sqrt_n_over_10(size: int) -> None:
    plain = preset(f"V{size}")
    scaled = preset(f"V{size}", density_scaled=True)
    factor = math.sqrt(size / 10)          # V10: 1, V20: 1.414..., V35: 1.870...
    assert plain.half_extent == (20.0, 10.0)
    assert plain.scaled_start_width == 16.0
    assert scaled.half_extent[0] == pytest.approx(20.0)          # length unchanged
    assert scaled.half_extent[1] == pytest.approx(10.0 * factor)
    assert scaled.scaled_start_width == pytest.approx(16.0 * factor)
    assert scaled.scale == pytest.approx(factor)


def test_density_scale_uses_larger_team_and_never_shrinks() -> None:
    assert ScenarioConfig(n_pursuers=10, n_evaders=40, density_scaled=True).scale == pytest.approx(2.0)
    assert ScenarioConfig(n_pursuers=40, n_evaders=10, density_scaled=True).scale == pytest.approx(2.0)
    assert ScenarioConfig(n_pursuers=5, n_evaders=5, density_scaled=True).scale == 1.0


def test_density_scaled_engine_uses_wide_arena() -> None:
    """V35 density-scaled: starts spread over y in +-8 * sqrt(3.5) = +-14.97 m, positions bounded
    by +-10 * sqrt(3.5) = +-18.71 m instead of +-10 m."""
    cfg = preset("V35", density_scaled=True)
    eng = SwarmEngine(cfg, n_worlds=4, seed=3)
    eng.reset()
    np.testing.assert_allclose(eng.half_extent, [20.0, 10.0 * math.sqrt(3.5)])
    half_w = 8.0 * math.sqrt(3.5)
    assert np.all(np.abs(eng.p_pos[..., 1]) <= half_w) and np.all(np.abs(eng.e_pos[..., 1]) <= half_w)
    # 4 x 35 uniform draws on +-14.97: the chance that none lies beyond the plain band's 8 m is ~1e-38
    assert np.abs(eng.p_pos[..., 1]).max() > 8.0 and np.abs(eng.e_pos[..., 1]).max() > 8.0

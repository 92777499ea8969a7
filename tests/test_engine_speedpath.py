"""The engine's fast step paths follow the reference step exactly.

The reference is the step as first written (``bench/reference/engine.py``); the current numpy
step and, where numba is installed, the compiled step must give bit-identical state arrays and
StepEvents on long V10 and V35 runs with 8 obstacles in which captures (rules 1-3), arrivals,
collisions, outcomes (rules 4-5), obstacle interval changes and resets all happen.
"""

from __future__ import annotations

import numpy as np
import pytest

from bench.reference.engine import ReferenceEngine
from swarm_gym.engine import BACKEND_ENV, StepEvents, SwarmEngine
from swarm_gym.scenario import ScenarioConfig, preset
from tests.backends import engine_backends

STATE = ("p_pos", "p_vel", "e_pos", "e_vel", "o_pos", "o_vel", "p_active", "e_active", "e_captured",
         "e_arrived", "captured_by", "t", "outcome", "collisions", "pp_contact", "po_contact")
EVENTS = ("new_captures", "captured_by", "new_arrivals", "pursuer_collisions", "new_collisions", "terminated",
          "truncated", "outcome")


def fast_backends() -> list[str]:
    return engine_backends()


def chase(eng: SwarmEngine, rng: np.random.Generator, noise: float = 0.3) -> np.ndarray:
    """Nearest-evader chase with noise and some over-speed commands (exercises the speed cap)."""
    dx = eng.e_pos[:, None, :, 0] - eng.p_pos[:, :, None, 0]
    dy = eng.e_pos[:, None, :, 1] - eng.p_pos[:, :, None, 1]
    d2 = np.where(eng.e_active[:, None, :], dx * dx + dy * dy, np.inf)
    j = np.argmin(d2, axis=2)[..., None]
    v = np.stack([np.take_along_axis(dx, j, 2)[..., 0], np.take_along_axis(dy, j, 2)[..., 0]], axis=-1)
    return 0.6 * v + rng.normal(0.0, noise, size=v.shape)


def assert_same(engines: dict[str, SwarmEngine], events: dict[str, StepEvents], step: int) -> None:
    ref, ref_ev = engines["reference"], events["reference"]
    for name, eng in engines.items():
        for key in STATE:
            a, b = getattr(eng, key), getattr(ref, key)
            assert a.shape == b.shape and np.array_equal(a, b), f"{name}: state {key} differs at step {step}"
        for key in EVENTS:
            assert np.array_equal(getattr(events[name], key), getattr(ref_ev, key)), \
                f"{name}: event {key} differs at step {step}"


def run_lockstep(cfg: ScenarioConfig, n_steps: int, seed: int, seen: dict[str, int]) -> None:
    """Step the reference and every fast backend side by side, comparing after each step."""
    n_worlds = 6
    engines: dict[str, SwarmEngine] = {"reference": ReferenceEngine(cfg, n_worlds=n_worlds, seed=seed)}
    for name in fast_backends():
        engines[name] = SwarmEngine(cfg, n_worlds=n_worlds, seed=seed, backend=name)
        assert engines[name].backend == name
    for eng in engines.values():
        eng.reset()
    rng = np.random.default_rng(seed)
    for step in range(n_steps):
        v = chase(engines["reference"], rng)
        v[n_worlds // 2:] = 0.0                # idle pursuers there: evaders reach the target
        events = {name: eng.step(v) for name, eng in engines.items()}
        assert_same(engines, events, step)
        ev = events["reference"]
        seen["captures"] += int(ev.new_captures.sum())
        seen["arrivals"] += int(ev.new_arrivals.sum())
        seen["collisions"] += int(ev.pursuer_collisions.sum())
        seen["pursuer_wins"] += int(((ev.outcome == 1) & ev.terminated).sum())
        seen["evader_wins"] += int(((ev.outcome == -1) & ev.terminated).sum())
        seen["time_limits"] += int((ev.terminated & (engines["reference"].t >= cfg.max_steps)).sum())
        assert not ev.truncated.any()                  # rule 5 decides at T_l: a terminal step
        done = np.flatnonzero(engines["reference"].outcome != 0)
        if done.size and step % 3 == 0:        # finished worlds sit idle for a step or two first
            for eng in engines.values():
                eng.reset(done)


@pytest.mark.parametrize("scenario, n_steps", [("V10", 350), ("V35", 220)])
def test_fast_paths_follow_the_reference(scenario: str, n_steps: int) -> None:
    seen = dict.fromkeys(("captures", "arrivals", "collisions", "pursuer_wins", "evader_wins", "time_limits"), 0)
    # fast evaders: arrivals and evader wins; fast pursuers on a short horizon: captures, time-outs
    run_lockstep(preset(scenario, n_obstacles=8, max_steps=200, evader_vmax_range=(0.9, 1.3)), n_steps, 11, seen)
    run_lockstep(preset(scenario, n_obstacles=8, max_steps=80, pursuer_vmax_range=(1.0, 1.5)), n_steps, 12, seen)
    # the comparison covered every kind of event
    assert all(n > 0 for n in seen.values()), str(seen)


@pytest.mark.parametrize("backend", fast_backends())
def test_batch_equals_single_engines(backend: str) -> None:
    cfg = preset("V10", n_obstacles=8, max_steps=120)
    seeds = [3, 17, 29, 101]
    batch = SwarmEngine(cfg, n_worlds=len(seeds), backend=backend)
    batch.seed(seeds)
    batch.reset()
    singles = [SwarmEngine(cfg, n_worlds=1, backend=backend) for _ in seeds]
    for eng, s in zip(singles, seeds, strict=True):
        eng.seed([s])
        eng.reset()
    rng = np.random.default_rng(0)
    for step in range(200):
        v = chase(batch, rng)
        ev = batch.step(v)
        for b, eng in enumerate(singles):
            ev1 = eng.step(v[b:b + 1])
            for key in STATE:
                assert np.array_equal(getattr(eng, key)[0], getattr(batch, key)[b]), (key, b, step)
            for key in EVENTS:
                assert np.array_equal(getattr(ev1, key)[0], getattr(ev, key)[b]), (key, b, step)


@pytest.mark.parametrize("backend", fast_backends())
def test_step_replaces_arrays_like_the_reference(backend: str) -> None:
    """Arrays the reference replaces each step are new objects (a reference held before a step
    keeps the old values); the masks and the collision count are updated in place."""
    cfg = preset("V10", n_obstacles=4)
    eng = SwarmEngine(cfg, n_worlds=2, seed=0, backend=backend)
    eng.reset()
    held = {k: getattr(eng, k) for k in STATE}
    copies = {k: v.copy() for k, v in held.items()}
    eng.step(np.ones((2, cfg.n_pursuers, 2)))
    for k in ("p_pos", "p_vel", "e_pos", "e_vel", "o_pos", "o_vel", "captured_by", "t", "outcome"):
        assert getattr(eng, k) is not held[k], k
        assert np.array_equal(held[k], copies[k]), k
    for k in ("p_active", "e_active", "e_captured", "e_arrived", "collisions"):
        assert getattr(eng, k) is held[k], k
    assert not np.array_equal(eng.p_pos, copies["p_pos"])


@pytest.mark.parametrize("backend", fast_backends())
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_command_raises_and_changes_nothing(backend: str, bad: float) -> None:
    cfg = preset("V10", n_obstacles=4)
    eng = SwarmEngine(cfg, n_worlds=3, seed=1, backend=backend)
    eng.reset()
    before = eng.state_dict()
    v = np.zeros((3, cfg.n_pursuers, 2))
    v[2, 7, 1] = bad
    with pytest.raises(ValueError, match="NaN or inf"):
        eng.step(v)
    for k, val in eng.state_dict().items():
        assert np.array_equal(val, before[k]), k
    with pytest.raises(ValueError, match="shape"):
        eng.step(np.zeros((3, cfg.n_pursuers + 1, 2)))


@pytest.mark.parametrize("backend", fast_backends())
def test_float32_and_list_commands_match_float64(backend: str) -> None:
    cfg = preset("V10", n_obstacles=4)
    a, b = (SwarmEngine(cfg, n_worlds=2, seed=4, backend=backend) for _ in range(2))
    a.reset()
    b.reset()
    rng = np.random.default_rng(2)
    for _ in range(30):
        v = rng.normal(0, 1, size=(2, cfg.n_pursuers, 2)).astype(np.float32)
        a.step(v)
        b.step(v.astype(np.float64).tolist())
    for k in STATE:
        assert np.array_equal(getattr(a, k), getattr(b, k)), k


def test_backend_selection(monkeypatch: pytest.MonkeyPatch) -> None:
    cfg = preset("V10")
    with pytest.raises(ValueError, match="backend"):
        SwarmEngine(cfg, backend="fortran")
    monkeypatch.setenv(BACKEND_ENV, "numpy")
    assert SwarmEngine(cfg).backend == "numpy"
    monkeypatch.setenv(BACKEND_ENV, "bogus")
    with pytest.raises(ValueError, match="backend"):
        SwarmEngine(cfg)
    monkeypatch.delenv(BACKEND_ENV)
    assert SwarmEngine(cfg).backend == fast_backends()[-1]       # auto: numba when it imports


def test_replaced_constants_are_used_by_every_backend() -> None:
    """A per-agent constant array replaced after construction (e.g. larger capture radii) takes
    effect on the next step in every backend, as it does in the reference."""
    cfg = preset("V10", n_obstacles=4)
    engines = [ReferenceEngine(cfg, n_worlds=3, seed=8)] + [
        SwarmEngine(cfg, n_worlds=3, seed=8, backend=name) for name in fast_backends()]
    rng = np.random.default_rng(1)
    for eng in engines:
        eng.reset()
        eng.step(np.zeros((3, cfg.n_pursuers, 2)))       # the compiled path packs its constants here
        eng.e_pos = eng.p_pos.copy() + np.array([1.5, 0.0])  # 1.5 m off: out of reach of the preset radii
        eng.capture_radius = eng.capture_radius * 3.0     # ... and within reach of the new ones
    v = chase(engines[0], rng)
    events = [eng.step(v) for eng in engines]
    assert events[0].new_captures.sum() > 0
    for eng, ev in zip(engines[1:], events[1:], strict=True):
        for key in STATE:
            assert np.array_equal(getattr(eng, key), getattr(engines[0], key)), key
        assert np.array_equal(ev.new_captures, events[0].new_captures)


@pytest.mark.slow
def test_multithreaded_build_follows_the_reference() -> None:
    """The multi-threaded build of the compiled step (bench/engine.py's numba reference) gives
    the same trajectories as the reference (its first compilation takes tens of seconds)."""
    if "numba" not in fast_backends():
        pytest.skip("numba is not installed")
    from swarm_gym import _engine_numba

    cfg = preset("V10", n_obstacles=8, max_steps=80, pursuer_vmax_range=(1.0, 1.5))
    ref, par = ReferenceEngine(cfg, n_worlds=16, seed=4), SwarmEngine(cfg, n_worlds=16, seed=4, backend="numba")
    par._kernel = _engine_numba.step_worlds_parallel
    ref.reset()
    par.reset()
    rng = np.random.default_rng(3)
    for step in range(200):
        v = chase(ref, rng)
        events = {"reference": ref.step(v), "parallel": par.step(v)}
        assert_same({"reference": ref, "parallel": par}, events, step)
        done = np.flatnonzero(ref.outcome != 0)
        ref.reset(done)
        par.reset(done)

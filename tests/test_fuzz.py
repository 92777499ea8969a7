"""Property-based fuzz of the world (hypothesis): scenario configs x action sequences.

Whatever the scenario fields (within their validated ranges) and whatever the actions, the lower
env's observations stay finite and inside their space, no agent leaves the arena, and the counts
are conserved: every evader is exactly one of active, captured or arrived, and every pursuer
that captured is frozen (rule 3).
"""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from swarm_gym.envs.path import SwarmPathVecEnv
from swarm_gym.scenario import ScenarioConfig

configs = st.builds(
    lambda n_p, n_e, k, ev, pv, cr, infl, spacing, steps: ScenarioConfig(
        n_pursuers=n_p, n_evaders=n_e, n_obstacles=k, evader_vmax_range=(ev, ev * 1.5),
        pursuer_vmax_range=(pv, pv), capture_radius_scale=cr, influence_range=infl, start_spacing=spacing,
        max_steps=steps),
    n_p=st.integers(1, 12), n_e=st.integers(1, 12), k=st.integers(0, 6),
    ev=st.floats(0.05, 2.0), pv=st.floats(0.05, 2.0), cr=st.floats(0.1, 3.0), infl=st.floats(0.1, 4.0),
    spacing=st.floats(0.0, 0.6), steps=st.integers(1, 60))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(cfg=configs, seed=st.integers(0, 2**31 - 1), actions=st.sampled_from(["random", "extreme", "zero"]))
def test_world_invariants_under_random_scenarios_and_actions(cfg: ScenarioConfig, seed: int, actions: str) -> None:
    venv = SwarmPathVecEnv(n_envs=3, scenario=cfg, seed=seed)
    obs = venv.reset()
    rng = np.random.default_rng(seed)
    hx, hy = cfg.half_extent
    eng = venv.engine
    for _ in range(cfg.max_steps + 5):
        assert obs.dtype == np.float32 and np.isfinite(obs).all()
        assert venv.observation_space.contains(obs[0])
        shape = (3, cfg.n_pursuers, 2)
        if actions == "random":
            a = rng.uniform(-1.5, 1.5, size=shape)          # out-of-range values are clipped
        elif actions == "extreme":
            a = rng.choice([-1.0, 1.0], size=shape)
        else:
            a = np.zeros(shape)
        obs, rewards, dones, infos = venv.step(a.astype(np.float32))
        assert np.isfinite(rewards).all()
        for pos in (eng.p_pos, eng.e_pos):
            assert (np.abs(pos[..., 0]) <= hx).all() and (np.abs(pos[..., 1]) <= hy).all()
        assert (eng.e_active.astype(int) + eng.e_captured + eng.e_arrived == 1).all()
        captors = eng.captured_by[eng.e_captured]
        assert (captors >= 0).all()
        for b in range(3):                                    # rule 3: one capture per pursuer, frozen
            c = eng.captured_by[b][eng.e_captured[b]]
            assert len(set(c.tolist())) == len(c) and not eng.p_active[b, c].any()
        for info in infos:
            assert info["captures"] + info["arrivals"] <= cfg.n_evaders
            assert np.isfinite(info["agent_rewards"]).all()

"""The compiled lower step (nearest entities and path rewards, eqs. 9-13) equals the numpy path."""

from __future__ import annotations

import numpy as np
import pytest

from swarm_gym.envs._kernels import lower_step_kernel
from swarm_gym.envs.lower import LowerCore
from swarm_gym.scenario import preset
from tests.backends import numba_expected

pytestmark = pytest.mark.skipif(not numba_expected(), reason="SWARM_GYM_TEST_BACKENDS=numpy: numpy path only")


@pytest.mark.parametrize("scenario, obstacles, route", [("V10", 8, False), ("V35", 4, False), ("V10", 0, False),
                                                       ("V10", 4, True), ("V35", 4, True)])
def test_compiled_lower_step_equals_numpy(scenario: str, obstacles: int, route: bool) -> None:
    """Two cores in lockstep, one compiled and one numpy, through captures (frozen pursuers and
    targets out of play), arrivals and resets: rewards, nearest indices and observations agree
    to the byte."""
    cfg = preset(scenario, n_obstacles=obstacles, max_steps=120, pursuer_vmax_range=(0.9, 1.2), route_reward=route)
    cores = [LowerCore(cfg, 6, interaction_step=7, compiled=flag) for flag in (True, False)]
    assert lower_step_kernel() is not None, "numba is installed but the lower-step kernel did not compile"
    assert cores[0]._kernel is not None and cores[1]._kernel is None
    for core in cores:
        core.engine.seed(list(range(6)))
        core.reset()
    rng = np.random.default_rng(0)
    frozen_seen = 0
    for step in range(300):
        action = rng.uniform(-1.0, 1.0, size=(6, cfg.n_pursuers, 2))
        action[:3, :, 1] = 0.0                       # half the worlds head east, toward the evaders
        out = [core.step(action) for core in cores]
        np.testing.assert_array_equal(out[0][0], out[1][0], err_msg=f"rewards at step {step}")
        np.testing.assert_array_equal(cores[0]._nearest[0], cores[1]._nearest[0])
        np.testing.assert_array_equal(cores[0]._nearest[1], cores[1]._nearest[1])
        np.testing.assert_array_equal(cores[0].observe(), cores[1].observe())
        eng = cores[0].engine
        alloc = cores[0].allocation
        frozen_seen += int(((alloc >= 0) & ~np.take_along_axis(eng.e_active, np.maximum(alloc, 0), 1)).sum())
        done = np.nonzero(eng.outcome != 0)[0]
        if done.size:
            for core in cores:
                core.reset(done)
    assert frozen_seen > 0                           # targets out of play were exercised

"""agents.common.memory: MADDPG's updates stop faulting their pages in once freed memory is retained."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from agents.common.memory import retain_freed_memory

ROOT = Path(__file__).resolve().parents[1]

# page faults of ten V10 MADDPG updates (batch 1256) after four warm-up updates, in a fresh process
SCRIPT = """
import resource, sys
import numpy as np, torch as th
th.set_num_threads(1)
from stable_baselines3.common.logger import Logger
from agents.lower import MADDPG
from swarm_gym.envs.path import SwarmPathVecEnv
env = SwarmPathVecEnv(1, scenario="V10")
m = MADDPG("MlpPolicy", env, batch_size=1256, buffer_size=1300, seed=0, retain_memory=sys.argv[1] == "1",
           policy_kwargs=dict(share_actor="per_agent", train_dtype="float32"))
m.set_logger(Logger(folder=None, output_formats=[]))
rng = np.random.default_rng(0)
for _ in range(1300):
    obs, nxt = rng.uniform(-1, 1, (2, 1, 10, 16)).astype(np.float32)
    r = rng.normal(size=10)
    m.replay_buffer.add(obs, nxt, rng.uniform(-1, 1, (1, 10, 2)).astype(np.float32), np.array([r.sum()]),
                        np.array([False]), [{"agent_rewards": r, "agent_active": np.ones(10, bool)}])
m.train(4, 1256)
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
m.train(10, 1256)
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def _faults(retain: bool) -> int:
    out = subprocess.run([sys.executable, "-c", SCRIPT, "1" if retain else "0"], cwd=ROOT, check=True,
                         capture_output=True, text=True, timeout=300)
    return int(out.stdout.strip().splitlines()[-1])


def test_retain_freed_memory_is_idempotent() -> None:
    first = retain_freed_memory()
    assert isinstance(first, bool)
    assert retain_freed_memory() is first


@pytest.mark.slow   # a kernel counter that depends on the machine's load: out of the default suite
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc")
def test_retained_memory_stops_the_updates_page_faults() -> None:
    """As the process finds it, glibc hands the updates' megabyte activations back and most updates
    fault them in again (1,500-2,300 faults each); with ``retain_memory=True`` (the default) the heap
    only grows now and then (a few hundred faults, none in most updates)."""
    if not retain_freed_memory():
        pytest.skip("not glibc: retain_freed_memory does not apply")
    retained, found = _faults(True), _faults(False)
    assert 4 * retained < found, (retained, found)  # the ten updates stop faulting their activations in


# a saved MADDPG loaded in a fresh process: the allocator changes only once it trains
LOAD_SCRIPT = """
import sys
import torch as th
th.set_num_threads(1)
from stable_baselines3.common.logger import Logger
from agents.common import memory
from agents.lower import MADDPG
from swarm_gym.envs.path import SwarmPathVecEnv
m = MADDPG.load(sys.argv[1], env=SwarmPathVecEnv(1, scenario="V10"))
print(memory._applied)
m.set_logger(Logger(folder=None, output_formats=[]))
m.learn(40)
print(memory._applied)
"""


def test_load_changes_nothing_process_wide(tmp_path) -> None:
    from agents.lower import MADDPG
    from swarm_gym.envs.path import SwarmPathVecEnv

    model = MADDPG("MlpPolicy", SwarmPathVecEnv(1, scenario="V10"), batch_size=16, learning_starts=20,
                   buffer_size=100, seed=0, policy_kwargs=dict(net_arch=[8]))
    model.save(tmp_path / "m.zip")
    out = subprocess.run([sys.executable, "-c", LOAD_SCRIPT, str(tmp_path / "m.zip")], cwd=ROOT, check=True,
                         capture_output=True, text=True, timeout=300)
    after_load, after_learn = out.stdout.split()[-2:]
    assert after_load == "None"                      # load() left malloc as the process found it
    assert after_learn == str(retain_freed_memory())  # the first update applied retain_memory=True

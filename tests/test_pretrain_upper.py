"""Upper pre-training (Algorithm 1, 1-5), the exact allocation solver of eq. 43 and the quality table."""

import argparse

import gymnasium as gym
import numpy as np
import pytest

import swarm_gym  # noqa: F401
from agents.cli.pretrain_upper import add_cli
from agents.evaluation.upper import allocation_table, evaluate_allocation, instance_engine
from agents.upper import IMVEDQN
from agents.upper.pretrain import InstancePool, pretrain_upper
from agents.upper.solvers import allocation_value, solve_bruteforce, solve_exact, solve_greedy, solve_random
from swarm_gym.constants import UPPER_EVAL_SEED
from swarm_gym.observe import capture_matrix
from swarm_gym.scenario import ScenarioConfig

SMALL_HP = dict(policy_kwargs=dict(net_arch=[16]), learning_starts=10, batch_size=16, gradient_steps=1)


@pytest.mark.parametrize("seed", range(20))
def test_exact_equals_bruteforce(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n_i, n_j = int(rng.integers(1, 7)), int(rng.integers(1, 5))
    q = rng.uniform(0, 1, (n_i, n_j))
    vmax = rng.uniform(0.6, 1.0, n_j)
    mask = rng.random(n_j) < 0.8
    mask[rng.integers(n_j)] = True
    val, assign = solve_exact(q, vmax, mask)
    bval, _ = solve_bruteforce(q, vmax, mask)
    assert val == pytest.approx(bval, abs=1e-12)
    assert allocation_value(q, vmax, assign) == pytest.approx(val, abs=1e-12)
    assert mask[assign].all() and (assign >= 0).all()
    assert solve_greedy(q, vmax, mask)[0] <= val + 1e-12
    assert solve_random(q, vmax, mask, rng=rng)[0] <= val + 1e-12


def test_exact_at_v10_beats_greedy() -> None:
    """(Its speed is measured by bench/timings.py, not asserted here.)"""
    eng = instance_engine("V10", [1, 2, 3, 4, 5])
    q = capture_matrix(eng)
    for b in range(5):
        val, assign = solve_exact(q[b], eng.e_vmax)
        assert val >= solve_greedy(q[b], eng.e_vmax)[0] - 1e-12
        assert allocation_value(q[b], eng.e_vmax, assign) == pytest.approx(val)


def test_solver_bad_input() -> None:
    with pytest.raises(ValueError, match="q"):
        solve_exact(np.zeros(3), np.ones(3))
    with pytest.raises(ValueError, match="evader_vmax"):
        solve_exact(np.zeros((2, 3)), np.ones(2))
    with pytest.raises(ValueError, match="mask"):
        solve_exact(np.zeros((2, 3)), np.ones(3), np.zeros(3, bool))
    with pytest.raises(ValueError, match="pursuers"):
        solve_exact(np.zeros((15, 2)), np.ones(2))
    with pytest.raises(ValueError, match="max_allocations"):
        solve_bruteforce(np.zeros((12, 10)), np.ones(10))


def test_instances_match_env() -> None:
    env = gym.make("SwarmAlloc-v0")
    env.reset(seed=77)
    eng = instance_engine("V10", [5, 77])
    np.testing.assert_array_equal(env.unwrapped.engine.p_pos[0], eng.p_pos[1])
    np.testing.assert_array_equal(env.unwrapped.engine.e_pos[0], eng.e_pos[1])
    pool = InstancePool(gym.make("SwarmAlloc-v0"), [3, 4], seed=0)
    firsts = {tuple(pool.reset()[0]["candidates"][0, :2]) for _ in range(20)}
    assert len(firsts) == 2


def test_pretrain_writes_outputs_and_table(tmp_path) -> None:
    cfg = ScenarioConfig(n_pursuers=4, n_evaders=4, name="V4")
    pretrain_upper(cfg, episodes=12, n_instances=5, out_dir=tmp_path, hyperparams=SMALL_HP)
    assert (tmp_path / "model.zip").is_file() and (tmp_path / "learning_curve.png").stat().st_size > 1000
    rows = (tmp_path / "learning_curve.csv").read_text().strip().splitlines()
    assert len(rows) == 1 + 12
    assert list((tmp_path / "tb").glob("IMVEDQN_pretrain_1/events.out.tfevents.*"))
    loaded = IMVEDQN.load(tmp_path / "model.zip")
    res = evaluate_allocation(loaded, cfg, n_instances=10)
    # the optimum the ratios divide by is the brute-force one (not the exact solver compared with itself)
    eng = instance_engine(cfg, UPPER_EVAL_SEED + np.arange(10))
    q = capture_matrix(eng)
    brute = [solve_bruteforce(q[b], eng.e_vmax, np.ones(cfg.n_evaders, bool))[0] for b in range(10)]
    assert res["exact"]["effectiveness"] == pytest.approx(float(np.mean(brute)))
    for name in ("learned (IMVEDQN)", "greedy", "random"):
        assert 0.0 < res[name]["ratio"] <= 1.0 + 1e-12
    table = allocation_table(res, "t")
    assert table.count("\n| ") == 5 and "greedy" in table


def test_cli_parses(tmp_path) -> None:
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command")
    add_cli(sub)
    args = parser.parse_args(["pretrain-upper", "--episodes", "5", "--out", str(tmp_path), "--ensemble"])
    assert args.episodes == 5 and args.ensemble and callable(args.func)
    with pytest.raises(ValueError, match="episodes"):
        pretrain_upper("V10", episodes=0, out_dir=None)

"""Evaluation over fixed instance sets: determinism, equivalence with the envs, statistics, tables, CLI."""

from __future__ import annotations

import argparse
import csv
import io
import math

import numpy as np
import pytest

from agents.cli.eval import add_cli
from agents.evaluation.evaluate import EVAL_SEED, build_policies, compare, evaluate, instance_seeds
from agents.evaluation.scripted import SCRIPTED, nearest_chase_policy, scripted_policy
from agents.evaluation.stats import mean_sem, paired_win_difference, wilson_interval
from agents.hrl.policy import HierarchicalPolicy
from swarm_gym.engine import SwarmEngine
from swarm_gym.envs import SwarmHRLEnv, SwarmPathEnv
from swarm_gym.observe import ALLOC_FEATURES
from swarm_gym.policies import StraightLinePursuit, greedy_allocation, nearest_chase
from swarm_gym.scenario import preset

GAIN = ALLOC_FEATURES.index("gain_ij")


class GainUpper:
    """Greedy on the eq.-44 gain column of the upper observation, with SB3's predict signature."""

    def predict(self, obs, state=None, episode_start=None, deterministic=True):  # noqa: ANN001, ANN201
        cand = np.asarray(obs["candidates"])
        mask = np.asarray(obs["action_mask"]).astype(bool)
        return np.argmax(np.where(mask, cand[..., GAIN], -np.inf), axis=-1), None


def test_deterministic_for_fixed_seeds():
    pol = HierarchicalPolicy(greedy_allocation, StraightLinePursuit(), 16)
    a = evaluate(pol, "V10", 6, seed=123)
    b = evaluate(pol, "V10", 6, seed=123)
    np.testing.assert_array_equal(a.returns, b.returns)
    np.testing.assert_array_equal(a.outcome, b.outcome)
    assert a.seeds == b.seeds == [123, 124, 125, 126, 127, 128]
    c = evaluate(pol, "V10", 6, seed=200)
    assert not np.array_equal(a.returns, c.returns)
    # instance k does not depend on the set's size: the first 3 of 6 are the set of 3
    d = evaluate(pol, "V10", 3, seed=123)
    np.testing.assert_array_equal(d.returns, a.returns[:3])


def test_batched_equals_per_instance_swarm_path_env():
    """One batched engine == SwarmPath-v0 reset(seed=s+k) per instance, same allocator and lower policy."""
    res = evaluate(HierarchicalPolicy(greedy_allocation, StraightLinePursuit(), 16), "V10", 5, seed=40)
    lower = StraightLinePursuit()
    for k, s in enumerate(res.seeds):
        env = SwarmPathEnv("V10", allocator=greedy_allocation, interaction_step=16)
        obs, _ = env.reset(seed=s)
        total, done = 0.0, False
        while not done:
            obs, r, term, trunc, info = env.step(lower(obs))
            total += r
            done = term or trunc
        assert total == pytest.approx(res.returns[k], rel=1e-12)
        assert (info["outcome"], info["captures"], info["arrivals"], info["collisions"]) == (
            res.outcome[k], res.captures[k], res.arrivals[k], res.collisions[k])
        assert env.engine.t[0] == res.steps[k]


def test_batched_equals_per_instance_swarm_hrl_env_and_unbatched():
    """A predict-based upper layer: the batched run == SwarmHRL-v0 stepped decision by decision."""
    pol = HierarchicalPolicy(GainUpper(), StraightLinePursuit(), 16)
    res = evaluate(pol, "V10", 5, seed=60)
    up = GainUpper()
    for k, s in enumerate(res.seeds):
        path: list[float] = []
        env = SwarmHRLEnv("V10", lower_policy=StraightLinePursuit(), interaction_step=16,
                          lower_step_callback=lambda d, p=path: p.append(float(d["agent_rewards"].sum())))
        obs, info = env.reset(seed=s)
        done = False
        while not done:
            a, _ = up.predict(obs)
            obs, _, term, trunc, info = env.step(int(a))
            done = term or trunc
        assert sum(path) == pytest.approx(res.returns[k], rel=1e-12)
        assert (info["outcome"], info["captures"], info["arrivals"], info["collisions"], info["t"]) == (
            res.outcome[k], res.captures[k], res.arrivals[k], res.collisions[k], res.steps[k])
    single = evaluate(pol, "V10", 5, seed=60, batched=False)
    np.testing.assert_array_equal(single.returns, res.returns)
    np.testing.assert_array_equal(single.outcome, res.outcome)
    assert single.decision_time.shape == (5,) and np.all(single.decision_time > 0)
    # batched: every instance carries the batch total / n
    assert np.all(res.decision_time == res.decision_time[0]) and res.decision_time[0] > 0


def test_scripted_nearest_chase_matches_the_engine_policy():
    res = evaluate(nearest_chase_policy(), "V10", 4, seed=7)
    eng = SwarmEngine(preset("V10"), n_worlds=4)
    eng.seed(instance_seeds(4, 7))
    eng.reset()
    while (eng.outcome == 0).any():
        eng.step(nearest_chase(eng))
    np.testing.assert_array_equal(eng.outcome, res.outcome)
    np.testing.assert_array_equal(eng.e_captured.sum(axis=1), res.captures)


def test_wilson_interval_against_hand_calculation():
    # 94 wins of 100, z = 1.96: p = 0.94, z^2/n = 0.038415, centre = (0.94 + 0.019207) / 1.038415 = 0.923723,
    # half = 1.96 * sqrt(0.94 * 0.06 / 100 + 3.841459 / 40000) / 1.038415 = 0.048491
    lo, hi = wilson_interval(94, 100)
    assert lo == pytest.approx(0.875232, abs=2e-6) and hi == pytest.approx(0.972214, abs=2e-6)
    lo, hi = wilson_interval(0, 10)          # (0, z^2 / (n + z^2)) = (0, 3.841459 / 13.841459)
    assert lo == 0.0 and hi == pytest.approx(0.277533, abs=2e-6)
    lo, hi = wilson_interval(5, 10)          # symmetric about 1/2
    assert lo + hi == pytest.approx(1.0) and lo == pytest.approx(0.236593, abs=2e-6)
    assert wilson_interval(10, 10)[1] == 1.0
    for bad in ((11, 10), (-1, 10), (1, 0), (1.5, 10)):
        with pytest.raises(ValueError):
            wilson_interval(*bad)


def test_paired_win_difference_against_hand_calculation():
    ours = np.array([[1, 1, 0, 0], [1, 0, 1, 0]])             # two seeds x four instances
    scripted = np.array([1, 0, 0, 0])                          # one game per instance, paired with both seeds
    mean, lo, hi = paired_win_difference(ours, scripted)
    # differences 0, 100, 0, 0 | 0, 0, 100, 0: mean 25, sd sqrt((2 * 75^2 + 6 * 25^2) / 7)
    half = 1.959964 * np.sqrt((2 * 75**2 + 6 * 25**2) / 7) / np.sqrt(8)
    assert mean == 25.0 and abs(lo - (25 - half)) < 1e-4 and abs(hi - (25 + half)) < 1e-4
    # a learned rival pairs seed by seed; the same policy differs by 0 with an interval of width 0
    assert paired_win_difference(ours, ours) == (0.0, 0.0, 0.0)
    assert paired_win_difference(ours, ours[::-1])[0] == 0.0
    for bad in (ours[0], np.ones((2, 3))):
        with pytest.raises(ValueError, match="paired wins"):
            paired_win_difference(ours, bad) if bad.ndim == 2 else paired_win_difference(bad, scripted)


def test_result_summary_statistics():
    res = evaluate(nearest_chase_policy(), "V10", 8, seed=EVAL_SEED)
    row = res.summary()
    assert row["wr"] == pytest.approx(100.0 * np.mean(res.outcome == 1))
    lo, hi = wilson_interval(res.wins, 8)
    assert (row["wr_ci_lo"], row["wr_ci_hi"]) == pytest.approx((100 * lo, 100 * hi))
    m = res.returns.mean()
    s = res.returns.std(ddof=1) / math.sqrt(8)
    assert row["re_mean"] == pytest.approx(m) and row["re_sem"] == pytest.approx(s)
    assert row["re_ci_lo"] == pytest.approx(m - 1.959964 * s, rel=1e-6)
    assert row["captures_mean"] == pytest.approx(res.captures.mean())
    assert mean_sem(np.array([2.0, 2.0, 2.0])) == (2.0, 0.0)
    with pytest.raises(ValueError, match="NaN"):
        mean_sem(np.array([1.0, np.nan]))


def test_compare_writes_markdown_and_csv(tmp_path):
    pols = {name: scripted_policy(name) for name in SCRIPTED}
    table = compare(pols, "V10", 4, seed=3, out=tmp_path / "v10")
    md = (tmp_path / "v10.md").read_text()
    rows = list(csv.DictReader(io.StringIO((tmp_path / "v10.csv").read_text())))
    assert [r["policy"] for r in rows] == list(SCRIPTED)
    for name in SCRIPTED:
        assert f"| {name} |" in md
    assert float(rows[0]["wr"]) == table.results[0].win_rate
    assert sorted(p.name for p in tmp_path.iterdir()) == ["v10.csv", "v10.md"]      # no temporary files left
    # stand still loses: the calibration floor of the scenario
    assert table.results[0].win_rate <= 25.0


def test_bad_inputs_raise():
    with pytest.raises(ValueError, match="n_instances"):
        evaluate(scripted_policy("stand_still"), "V10", 0)
    with pytest.raises(ValueError, match="seed"):
        evaluate(scripted_policy("stand_still"), "V10", 2, seed=-1)
    with pytest.raises(ValueError, match="unknown policy"):
        scripted_policy("random_walk")
    with pytest.raises(ValueError, match="policy must have"):
        evaluate(greedy_allocation, "V10", 2)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="unknown scenario"):
        evaluate(scripted_policy("stand_still"), "V11", 2)
    with pytest.raises(ValueError, match="does not exist"):
        build_policies(["uq_hrl"], lower="no/such/model.zip")
    with pytest.raises(ValueError, match="at least one"):
        compare({}, "V10", 2)


def test_eval_cli(tmp_path, capsys):
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command", required=True)
    add_cli(sub)
    args = parser.parse_args(["eval", "--scenario", "V10", "--n-instances", "3", "--policies",
                              "stand_still,greedy_pursuit", "--out", str(tmp_path / "t")])
    table = args.func(args)
    out = capsys.readouterr().out
    assert "torch threads: 1" in out and "| greedy_pursuit |" in out
    assert [r.policy for r in table.results] == ["stand_still", "greedy_pursuit"]
    assert (tmp_path / "t.md").exists() and (tmp_path / "t.csv").exists()
    args = parser.parse_args(["eval", "--n-instances", "2", "--policies", "uq_hrl"])
    with pytest.raises(ValueError, match="needs a trained model"):
        args.func(args)


def test_eval_cli_loads_saved_models_and_runs_them_on_another_size(tmp_path, capsys):
    """SB3 .zip files of both layers (untrained, built on V10) evaluated on V15 through the CLI."""
    import gymnasium as gym

    from agents.lower import MADDPG
    from agents.upper import IMVEDQN

    upper = IMVEDQN("SwarmQPolicy", gym.make("SwarmAlloc-v0"), policy_kwargs=dict(net_arch=[16]), seed=0)
    lower = MADDPG("MlpPolicy", SwarmPathEnv("V10"), policy_kwargs=dict(net_arch=[16], share_actor="level"),
                   buffer_size=100, seed=0)
    upper.save(tmp_path / "upper.zip")
    lower.save(tmp_path / "lower.zip")
    parser = argparse.ArgumentParser()
    add_cli(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["eval", "--scenario", "V15", "--n-instances", "2", "--policies", "stand_still",
                              "--upper", str(tmp_path / "upper.zip"), "--lower", str(tmp_path / "lower.zip")])
    table = args.func(args)
    assert [r.policy for r in table.results] == ["stand_still", "uq_hrl"]
    res = table.results[1]
    assert res.scenario == "V15" and np.all(res.outcome != 0) and np.all(np.isfinite(res.returns))
    assert "| uq_hrl |" in capsys.readouterr().out


def test_uq_hrl_is_evaluated_with_the_ensembles_h_unless_h_is_fixed(tmp_path):
    """`swarm-hrl eval` plays UQ-HRL as cross-training ran it: H from the ensemble (eq. 21) when the
    saved upper model has one; a fixed H only when asked for, or for a model without ensemble."""
    import gymnasium as gym

    from agents.evaluation.evaluate import build_policies
    from agents.upper import IMVEDQN

    env = gym.make("SwarmAlloc-v0", scenario="V10")
    paths = {}
    for name, ens in (("with", True), ("without", False)):
        IMVEDQN("SwarmQPolicy", env, use_ensemble=ens, seed=0, policy_kwargs=dict(net_arch=[8]),
                ensemble_kwargs=dict(n_members=2, hidden_sizes=(8,))).save(tmp_path / f"{name}.zip")
        paths[name] = str(tmp_path / f"{name}.zip")
    adaptive = build_policies(["uq_hrl"], upper=paths["with"])["uq_hrl"]
    fixed = build_policies(["uq_hrl"], upper=paths["with"], interaction_step=13)["uq_hrl"]
    plain = build_policies(["uq_hrl"], upper=paths["without"])["uq_hrl"]
    assert adaptive.h_fn is not None
    assert fixed.h_fn is None and fixed.interaction_step == 13
    assert plain.h_fn is None and plain.interaction_step == 16
    result = evaluate(adaptive, "V10", n_instances=4)
    assert result.n == 4 and np.all(np.isfinite(result.returns))

"""Integration training method (Algorithm 1): artefacts, resume, ablation switches, configuration errors."""

import json

import numpy as np
import pytest

from agents.itm.config import ABLATIONS, make_config
from agents.itm.generations import checkpoint_dir
from agents.itm.run import ITMRun, train_itm
from agents.upper.buffers import OptionDictReplayBuffer
from tests.test_tb_helpers import tensorboard_scalars

# one world: two short episodes of 8 worlds would end before the ensemble trains (batched runs:
# tests/test_itm_batched.py)
TINY = dict(lower_warm_start_steps=20, lower_warm_start_updates=20,
            e_pu=20, e_pl=1, e_c=2, lower_envs=2, checkpoint_every=1, n_instances=10, cross_train_upper=True,
            n_worlds=1, overrides=dict(max_steps=40),
            upper_kwargs=dict(learning_starts=20, batch_size=16, buffer_size=5000, imve_starts=2,
                              ensemble_gradient_steps=0, policy_kwargs=dict(net_arch=[16])),
            ensemble=dict(n_members=3, hidden_sizes=(16, 16)),
            imitation_iterations=1, imitation_games=2, imitation_updates=20, cross_guard_instances=0)


@pytest.fixture(scope="module")
def tiny_run(itm_trained):
    return itm_trained                          # one tiny run for the whole suite (tests/conftest.py)


def test_tiny_itm_writes_every_artifact(tiny_run):
    run, out = tiny_run
    assert run.state.phase == "done" and run.state.cross_episodes == 2
    for name in ("config.json", "state.json", "upper.zip", "lower.zip", "h_history.csv", "h_over_time.png",
                 "cross_curve.csv", "cross_curve.png", "upper_pretrain/model.zip", "upper_pretrain/learning_curve.png",
                 "lower_pretrain/model.zip", "lower_pretrain/learning_curve.png"):
        assert (out / name).is_file(), name
    gen = checkpoint_dir(out)           # the last checkpoint: one folder, the only one left
    assert sorted(p.name for p in (out / "cross").iterdir()) == [gen.name]
    for name in ("upper.zip", "lower.zip", "upper_buffer.npz", "lower_buffer.npz", "callback.json"):
        assert (gen / name).is_file(), name
    # "pretrain": the wall time of the two pre-trainings run at once (ITMConfig.parallel_pretrain)
    assert set(run.state.wall_seconds) == {"pretrain", "upper", "lower", "cross"}
    curve = (out / "cross_curve.csv").read_text().strip().splitlines()
    assert curve[0].startswith("episode") and len(curve) == 3
    tags = tensorboard_scalars(out / "tb" / "cross")
    assert "train/td_loss" in tags and "hrl/episode_return" in tags


def test_final_models_reload_equal_to_the_models_in_memory(tiny_run):
    from agents.deploy.model_files import load_layer

    run, out = tiny_run
    rng = np.random.default_rng(0)
    for kind, live in (("upper", run.upper), ("lower", run.lower)):
        saved = load_layer(out / f"{kind}.zip", kind)
        a, b = saved.policy.state_dict(), live.policy.state_dict()
        assert a.keys() == b.keys() and all(np.array_equal(a[k].numpy(), b[k].numpy()) for k in a), kind
        assert saved.num_timesteps == live.num_timesteps
        if kind == "upper":
            width = saved.observation_space["candidates"].shape[-1]
            obs = {"candidates": rng.normal(size=(5, 10, width)).astype(np.float32), "action_mask": np.ones((5, 10))}
            ea, eb = saved.upper_model.state_dict(), live.upper_model.state_dict()
            assert all(np.array_equal(ea[k].numpy(), eb[k].numpy()) for k in ea)
        else:
            obs = rng.normal(size=(5, 10, 16)).astype(np.float32)
        np.testing.assert_array_equal(saved.predict(obs, deterministic=True)[0],
                                      live.predict(obs, deterministic=True)[0])


def _branched(itm_run, out, **changes):
    """(the config, ``out``): a cross-training of ``changes`` from the suite's tiny pre-training
    (:func:`agents.itm.branch.branch`), for tests about cross-training alone."""
    from agents.itm.branch import branch

    config = make_config("quick", **{**TINY, **changes})
    return config, branch(itm_run, out, config)


def test_resume_continues_counters_and_buffers(tmp_path, itm_run):
    config, out = _branched(itm_run, tmp_path / "run")
    first = ITMRun(config, out, seed=1).run(resume=True, until_episodes=1)
    assert first.state.phase == "cross" and first.state.cross_episodes == 1
    steps_1 = first.upper.num_timesteps
    upper_buf_1, lower_buf_1 = first.upper.replay_buffer.size(), first.lower.replay_buffer.size()
    lower_steps_1 = first.lower_trainer.steps
    assert steps_1 > 0 and upper_buf_1 > 0 and lower_buf_1 > 0
    with pytest.raises(ValueError, match="holds a run already"):
        train_itm("V10", "quick", seed=1, out=out, **TINY)
    second = train_itm("V10", "quick", seed=1, out=out, resume=True, **TINY)
    assert second.state.phase == "done" and second.state.cross_episodes == 2
    # the resumed run started from the interrupted one's counters and buffers, then grew them
    assert second.upper.num_timesteps > steps_1
    assert second.upper.replay_buffer.size() > upper_buf_1
    assert second.lower.replay_buffer.size() > lower_buf_1
    assert second.lower_trainer.steps > lower_steps_1
    assert second.state.wall_seconds["upper"] == first.state.wall_seconds["upper"]  # not re-run
    steps = [s for s, _ in tensorboard_scalars(out / "tb" / "cross")["train/td_loss"]]
    assert steps == sorted(steps) and max(steps) > steps_1 >= min(steps)   # TensorBoard steps continue


def test_resume_with_another_configuration_is_refused(tmp_path, itm_run):
    config, out = _branched(itm_run, tmp_path / "run")
    ITMRun(config, out, seed=2).run(resume=True, until_episodes=1)
    with pytest.raises(ValueError, match="configuration differs"):
        train_itm("V10", "quick", seed=2, out=out, resume=True, **{**TINY, "e_c": 3})


def test_ablations_switch_phases_and_h(tmp_path):
    run = ITMRun(make_config("quick", "ITM/UL&LL", **{**TINY, "e_c": 1}), tmp_path / "ul", seed=3).run()
    assert not (tmp_path / "ul" / "upper_pretrain").exists() and not (tmp_path / "ul" / "lower_pretrain").exists()
    assert run.state.phase == "done"
    run = ITMRun(make_config("quick", "H13", **{**TINY, "e_c": 1}), tmp_path / "h13", seed=3).run()
    assert run.env.env_method("get_interaction_step") == [13]
    assert run.ens_cb.h_history == []
    assert set(ABLATIONS) >= {"ITM/UL", "ITM/LL", "ITM/UL&LL", "H13", "H16", "H19", "noIMVE"}


def test_itm_ll_trains_the_fresh_lower_actors(tmp_path):
    """Without lower pre-training there is no actor to keep: ITM/LL cross-trains the actors, which
    the default (critics only) would leave at their random initialisation."""
    import torch as th

    from agents.lower.maddpg import MADDPG
    from swarm_gym.envs.path import SwarmPathVecEnv

    assert make_config("paper", "ITM/LL").lower_cross_actor and not make_config("paper").lower_cross_actor
    with pytest.raises(ValueError, match="lower_cross_actor"):
        make_config("paper", pretrain_lower=False)
    run = ITMRun(make_config("quick", "ITM/LL", **{**TINY, "e_c": 1, "lower_batch_size": 32}), tmp_path, seed=3).run()
    fresh = MADDPG("MlpPolicy", SwarmPathVecEnv(1, "V10", seed=3), seed=3, policy_kwargs=dict(share_actor="level"))
    assert run.lower_trainer.updates > 0
    assert any(not th.equal(p, fresh.actor.state_dict()[k]) for k, p in run.lower.actor.state_dict().items())


@pytest.mark.parametrize("kwargs, field", [(dict(e_c=0), "e_c"), (dict(fixed_h=0), "fixed_h"),
                                           (dict(option_discount="x"), "option_discount"),
                                           (dict(upper_select_every=-1), "upper_select_every"),
                                           (dict(upper_select_instances=0), "upper_select_instances")])
def test_bad_config_names_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        make_config("quick", **kwargs)
    with pytest.raises(ValueError, match="unknown preset"):
        make_config("fast")


def test_option_buffer_discounts_are_gamma_to_option_fraction():
    import gymnasium as gym

    import swarm_gym  # noqa: F401

    env = gym.make("SwarmHRL-v0")
    buf = OptionDictReplayBuffer(100, env.observation_space, env.action_space, device="cpu", gamma=0.9, h_ref=16)
    obs, _ = env.reset(seed=0)
    ks = []
    for _ in range(25):
        a = int(np.flatnonzero(obs["action_mask"])[0])
        nxt, r, term, trunc, info = env.step(a)
        buf.add({k: v[None] for k, v in obs.items()}, {k: v[None] for k, v in nxt.items()}, np.array([[a]]),
                np.array([r]), np.array([term]), [info])
        ks.append(info["option_steps"])
        obs = nxt
    d = buf.discounts[: buf.size(), 0]
    np.testing.assert_allclose(d, 0.9 ** (np.array(ks) / 16.0), rtol=1e-6)
    assert set(np.unique(d)) == {1.0, np.float32(0.9)}          # within-round decisions and 16-step options
    sample = buf.sample(64)
    assert sample.discounts is not None and sample.discounts.shape == (64, 1)
    json.dumps(float(sample.discounts.mean()))
    # IMVE's per-decision discount: the geometric mean, over the stored rows as they wrap around
    assert buf.decision_discount() == pytest.approx(float(np.exp(np.log(d.astype(np.float64)).mean())), rel=1e-9)
    small = OptionDictReplayBuffer(7, env.observation_space, env.action_space, device="cpu", gamma=0.9, h_ref=16)
    assert small.decision_discount() == 0.9                     # empty: gamma
    for k in ks:
        small.add({k_: v[None] for k_, v in obs.items()}, {k_: v[None] for k_, v in obs.items()}, np.array([[0]]),
                  np.array([0.0]), np.array([False]), [{"option_steps": k}])
    kept = np.array(ks[-7:], dtype=np.float64)
    assert small.decision_discount() == pytest.approx(float(0.9 ** (kept / 16).mean()), rel=1e-6)


def test_imve_discounts_imagined_decisions_as_the_td_target_does():
    """IMVE's imagined discount: under option discounting IMVE's imagined steps use the buffer's
    per-decision discount, not gamma per decision."""
    import gymnasium as gym

    import swarm_gym  # noqa: F401
    from agents.upper import IMVEDQN

    env = gym.make("SwarmHRL-v0", max_steps=40)
    model = IMVEDQN("SwarmQPolicy", env, gamma=0.9, buffer_size=50, learning_starts=1000,
                    replay_buffer_class=OptionDictReplayBuffer, replay_buffer_kwargs=dict(gamma=0.9, h_ref=16.0))
    assert model.imagined_discount() == 0.9
    model.learn(30)
    want = model.replay_buffer.decision_discount()
    assert model.imagined_discount() == want and 0.9 < want < 1.0
    plain = IMVEDQN("SwarmQPolicy", env, gamma=0.9, buffer_size=50, learning_starts=1000)
    plain.learn(30)
    assert plain.imagined_discount() == 0.9


def test_demo_evaluates_the_trained_run_against_scripted_policies(tiny_run, capsys):
    from agents import cli

    _, out = tiny_run
    assert cli.main(["demo", "--out", str(out.parent), "--no-train", "--n-instances", "4", "--no-progress"]) == 0
    text = capsys.readouterr().out
    table = (out.parent / "results.md").read_text()
    from agents.cli.main import uq_hrl_name
    from agents.evaluation.scripted import DEFAULT_SCRIPTED

    ours = uq_hrl_name(out)                               # the row says what is on
    config = json.loads((out / "config.json").read_text())
    assert (ours == "UQ-HRL") == (config["cross_train_upper"] and config["use_imve"] and config["fixed_h"] is None)
    for name in (ours, *DEFAULT_SCRIPTED):               # ours and the paper's baselines
        assert f"| {name} |" in table
    assert "expert_system" in DEFAULT_SCRIPTED and "heuristic" in DEFAULT_SCRIPTED
    assert f"episode of {ours}" in text
    assert (out.parent / "episode.gif").is_file() and (out.parent / "trajectory.png").is_file()
    csv_rows = (out.parent / "results.csv").read_text().strip().splitlines()
    assert len(csv_rows) == 2 + len(DEFAULT_SCRIPTED) and csv_rows[0].startswith("policy")


def test_frozen_upper_in_cross_training_keeps_its_weights(tmp_path, itm_run):
    import torch as th

    config, out = _branched(itm_run, tmp_path / "frozen", cross_train_upper=False)
    run = ITMRun(config, out, seed=4).run(resume=True)
    from agents.upper import IMVEDQN

    pre = IMVEDQN.load(tmp_path / "frozen" / "upper_pretrain" / "model.zip", device="cpu").policy.state_dict()
    post = run.upper.policy.state_dict()
    assert all(th.equal(pre[k], post[k]) for k in pre if k.startswith("q_net."))
    assert run.upper.replay_buffer.size() > 0 and run.ens_cb.h_history     # data and H still flow


def test_cli_set_overrides_parse_and_reach_the_cross_training_env(tmp_path):
    from agents.itm.config import parse_overrides

    got = parse_overrides(["outcome_reward=20", "round_path_weight=0.01", "cross_train_upper=false",
                           "lower_warm_start=pursuit"])
    assert got == dict(outcome_reward=20, round_path_weight=0.01, cross_train_upper=False, lower_warm_start="pursuit")
    for bad, msg in (("nope=1", "not an ITMConfig field"), ("e_c", "KEY=VALUE"), ("scenario=V20", "scenario")):
        with pytest.raises(ValueError, match=msg):
            parse_overrides([bad])
    run = ITMRun(make_config("quick", **{**TINY, "outcome_reward": 5.0, "round_path_weight": 0.5}),
                 tmp_path / "x", seed=0)
    run.lower_trainer = None
    env = run._make_env().unwrapped
    assert (env.rewards.path_weight, env.rewards.outcome_reward) == (0.5, 5.0)


def test_cross_training_shares_the_pretraining_hyperparameters():
    """One definition: the upper layer's learning rate, gamma, batch, exploration and net come from
    the pre-training's defaults, and each config gets its own copy."""
    from agents.itm.config import SHARED_UPPER_HYPERPARAMETERS, ITMConfig
    from agents.upper.pretrain import PRETRAIN_DEFAULTS

    a, b = ITMConfig(), ITMConfig()
    for key in SHARED_UPPER_HYPERPARAMETERS:
        assert a.upper_kwargs[key] == PRETRAIN_DEFAULTS[key], key
    a.upper_kwargs["policy_kwargs"]["net_arch"].append(8)
    assert b.upper_kwargs["policy_kwargs"] == PRETRAIN_DEFAULTS["policy_kwargs"] == {"net_arch": [64, 64]}


def test_dotted_overrides_change_one_key_of_a_dict_field():
    from agents.itm.config import parse_overrides

    c = make_config("paper", **parse_overrides(["upper_kwargs.imve_form=paper", "truncation.h_min=10"]))
    default = make_config("paper")
    assert c.upper_kwargs == {**default.upper_kwargs, "imve_form": "paper"}
    assert c.truncation == {**default.truncation, "h_min": 10}
    with pytest.raises(ValueError, match="only the dict fields"):
        make_config("paper", **{"e_c.x": 1})
    with pytest.raises(ValueError, match="not an ITMConfig field"):
        parse_overrides(["nope.x=1"])


def test_the_demo_row_names_what_is_off(tmp_path):
    from agents.cli.main import uq_hrl_name

    for fields_, want in (({}, "UQ-HRL"), ({"cross_train_upper": False}, "UQ-HRL [upper not cross-trained]"),
                          ({"use_imve": False, "fixed_h": 13}, "UQ-HRL [no IMVE, H = 13]")):
        (tmp_path / "config.json").write_text(json.dumps(make_config("paper", **fields_).to_json()))
        assert uq_hrl_name(tmp_path) == want


def test_lower_cross_actor_false_trains_the_critics_only(tmp_path, itm_run):
    """ITMConfig(lower_cross_actor=False): cross-training leaves the lower actors as pre-trained."""
    import torch as th

    from agents.deploy.model_files import load_layer

    config, tmp_path = _branched(itm_run, tmp_path / "run", lower_cross_actor=False, lower_batch_size=32)
    run = ITMRun(config, tmp_path, seed=0).run(resume=True)
    pre = load_layer(tmp_path / "lower_pretrain" / "model.zip", "lower")
    assert run.lower_trainer.updates > 0
    for name, p in run.lower.actor.state_dict().items():
        assert th.equal(p, pre.actor.state_dict()[name]), name
    assert any(not th.equal(p, pre.critic.state_dict()[k]) for k, p in run.lower.critic.state_dict().items())


def test_cross_training_goes_on_when_its_bound_on_decisions_runs_out(tmp_path, monkeypatch, itm_run):
    """The upper budget is a bound on decisions per episode; re-allocations on a lost target can
    exceed it. A run whose bound runs out first goes on from its exact checkpoint to E_c episodes
    and writes its final models (the V20 reproduction's runs stopped at 57-59 of 60)."""
    import agents.itm.run as itm

    real = itm.decisions_per_episode
    monkeypatch.setattr(itm, "decisions_per_episode", lambda t, i, h: max(1, real(t, i, h) // 6))
    config, _ = _branched(itm_run, tmp_path / "short", e_c=3)
    run = ITMRun(config, tmp_path / "short", seed=0).run(resume=True)
    assert run.state.phase == "done" and run.state.cross_episodes == 3
    assert (tmp_path / "short" / "upper.zip").is_file() and (tmp_path / "short" / "lower.zip").is_file()
    curve = (tmp_path / "short" / "cross_curve.csv").read_text().strip().splitlines()
    assert len(curve) == 4                                   # three episodes, each once
    # more than one pass: the first bound (3 episodes' worth of the shrunk bound) was not enough
    first = 3 * itm.decisions_per_episode(40, 10, int(run.config.truncation.get("h_min", 1)))
    assert run.state.upper_timesteps > first

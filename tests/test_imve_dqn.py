"""IMVEDQN: masks, size-free prediction, IMVE targets (eq. 27) against a hand calculation, save/load."""

import glob

import gymnasium as gym
import numpy as np
import pytest
import torch as th

import swarm_gym  # noqa: F401  (registers the envs)
from agents.upper import IMVEDQN, SwarmQPolicy, masked_random_actions
from swarm_gym.observe import ALLOC_FEATURE_DIM

SMALL = dict(policy_kwargs=dict(net_arch=[16]), learning_starts=20, batch_size=16, seed=0)
ENS = dict(n_members=3, hidden_sizes=(16,))


def _random_obs(n: int, j: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    mask = (rng.random((n, j)) < rng.uniform(0.1, 0.9, (n, 1))).astype(np.int8)
    mask[np.arange(n), rng.integers(0, j, n)] = 1                      # at least one valid evader
    cand = rng.uniform(-2, 2, (n, j, ALLOC_FEATURE_DIM)).astype(np.float32) * mask[..., None]
    return {"candidates": cand, "action_mask": mask}


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> tuple[IMVEDQN, str]:
    log = str(tmp_path_factory.mktemp("tb"))
    model = IMVEDQN("SwarmQPolicy", gym.make("SwarmAlloc-v0"), use_ensemble=True, ensemble_kwargs=ENS,
                    imve_starts=5, tensorboard_log=log, **SMALL)
    model.learn(total_timesteps=80, log_interval=1)
    return model, log


def test_defaults_table_one() -> None:
    model = IMVEDQN("SwarmQPolicy", gym.make("SwarmAlloc-v0"))
    assert (model.learning_rate, model.gamma, model.tau, model.batch_size) == (1e-4, 0.95, 1e-2, 120)
    assert model.target_update_interval == 1 and isinstance(model.policy.optimizer, th.optim.Adam)
    assert model.ensemble is None and isinstance(model.policy, SwarmQPolicy)


def test_masked_actions_never_chosen() -> None:
    rng = np.random.default_rng(0)
    model = IMVEDQN("SwarmQPolicy", gym.make("SwarmAlloc-v0"), **SMALL)
    obs = _random_obs(10_000, 10, rng)
    valid = obs["action_mask"].astype(bool)
    rows = np.arange(10_000)
    greedy, _ = model.predict(obs, deterministic=True)
    assert valid[rows, greedy].all()
    model.exploration_rate = 1.0                                        # pure exploration
    explore = np.array([model.predict({k: v[i] for k, v in obs.items()})[0] for i in range(0, 10_000, 10)])
    assert valid[rows[::10], explore].all()
    assert len(np.unique(explore)) == 10                                # really random
    warm = masked_random_actions(obs["action_mask"], rng)               # the warm-up phase
    assert valid[rows, warm].all()
    # bootstrap targets: the double-DQN value uses only valid candidates, 0 where none is
    t_obs = {k: th.as_tensor(v[:500]).float() for k, v in obs.items()}
    q, mask = model.q_net.q_values(t_obs)
    assert th.isinf(q[~mask]).all() and mask.gather(1, q.argmax(1, keepdim=True)).all()
    t_obs["action_mask"][:5] = 0
    v = model._value(t_obs)
    assert th.isfinite(v).all() and (v[:5] == 0).all()


def test_warmup_and_learning_respect_masks() -> None:
    env = gym.make("SwarmAlloc-v0")
    model = IMVEDQN("SwarmQPolicy", env, **SMALL)
    model.learn(total_timesteps=60)                                     # env raises ValueError on a masked action
    buf = model.replay_buffer
    n = buf.pos
    acts = buf.actions[:n, 0, 0].astype(int)
    assert buf.observations["action_mask"][np.arange(n), 0, acts].all()


def test_size_free_prediction(trained: tuple[IMVEDQN, str]) -> None:
    model, _ = trained
    for scen in ("V20", "V35"):
        env = gym.make("SwarmAlloc-v0", scenario=scen)
        obs, _ = env.reset(seed=1)
        done = False
        while not done:
            a, _ = model.predict(obs, deterministic=True)
            obs, _, done, _, info = env.step(a)
        assert info["effectiveness"] > 0
        batch = _random_obs(7, int(scen[1:]), np.random.default_rng(2))
        acts, _ = model.predict(batch, deterministic=True)
        assert acts.shape == (7,)
    with pytest.raises(ValueError, match="candidates"):
        model.predict({"candidates": np.zeros((10, 5), np.float32), "action_mask": np.ones(10)})


def test_tensorboard_scalars(trained: tuple[IMVEDQN, str]) -> None:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    _, log = trained
    files = glob.glob(f"{log}/IMVEDQN_1/events.out.tfevents.*")
    assert files, "no IMVEDQN_1 run directory"
    acc = EventAccumulator(files[0])
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    assert {"train/td_loss", "train/imve_loss", "train/imve_N", "train/imve_w", "train/ensemble_nll"} <= tags
    n = [e.value for e in acc.Scalars("train/imve_N")]
    w = [e.value for e in acc.Scalars("train/imve_w")]
    assert all(1 <= x <= 4 for x in n) and all(0.1 <= x <= 1.0 for x in w)


def test_save_load_round_trip(trained: tuple[IMVEDQN, str], tmp_path) -> None:
    model, _ = trained
    path = tmp_path / "imve.zip"
    model.save(path)
    loaded = IMVEDQN.load(path)
    obs = _random_obs(32, 10, np.random.default_rng(3))
    t_obs = {k: th.as_tensor(v).float() for k, v in obs.items()}
    with th.no_grad():
        th.testing.assert_close(model.q_net(t_obs), loaded.q_net(t_obs), rtol=0, atol=0)
        th.testing.assert_close(model.q_net_target(t_obs), loaded.q_net_target(t_obs), rtol=0, atol=0)
    acts = th.as_tensor(obs["action_mask"].argmax(1))
    for a, b in zip(model.upper_model.step(t_obs["candidates"], t_obs["action_mask"], acts),
                    loaded.upper_model.step(t_obs["candidates"], t_obs["action_mask"], acts), strict=True):
        th.testing.assert_close(a, b, rtol=0, atol=0)
    x = np.random.default_rng(4).normal(size=(5, model.ensemble.input_dim)).astype(np.float32)
    np.testing.assert_array_equal(model.ensemble.predict(x)[1], loaded.ensemble.predict(x)[1])
    assert loaded.ensemble_updates == model.ensemble_updates
    # the ensemble lives in the zip's torch state dicts, not in the pickled data
    import zipfile
    with zipfile.ZipFile(path) as zf:
        assert "upper_model.pth" in zf.namelist()
        assert "upper_model" not in zf.read("data").decode()


class ShiftModel:
    """A hand-built deterministic upper model: s' = s + 0.1 on valid rows, r = first feature of the
    chosen row, done after ``done_at`` steps, constant V-hat."""

    def __init__(self, v_hat: float, done_at: int = 99) -> None:
        self.v_hat, self.done_at, self.calls = v_hat, done_at, 0

    def step(self, cand: th.Tensor, mask: th.Tensor, actions: th.Tensor):
        b = cand.shape[0]
        r = cand[th.arange(b), actions.long(), 0]
        nxt = (cand + 0.1) * mask.unsqueeze(-1)
        done = th.full((b,), float(self.calls + 1 >= self.done_at))
        self.calls += 1
        return nxt, r, done, th.full((b,), self.v_hat)


def test_imve_targets_match_hand_calculation() -> None:
    model = IMVEDQN("SwarmQPolicy", gym.make("SwarmAlloc-v0"), gamma=0.9, imve_coef=1.0,
                    truncation_kwargs=dict(omega4=1.0, n_base=2.5, n_max=3, omega5=1.0, w_base=1.0, w_min=0.1),
                    **SMALL)
    with th.no_grad():                                                  # target differs from online net
        for p in model.q_net_target.parameters():
            p.add_(0.3 * th.randn_like(p))
    model.upper_model = ShiftModel(v_hat=0.3)                           # N = floor(2.2) = 2, w = 0.7
    obs = _random_obs(4, 10, np.random.default_rng(5))
    t_obs = {k: th.as_tensor(v).float() for k, v in obs.items()}
    a0 = t_obs["action_mask"].argmax(1)
    roll = model.imve_rollout(t_obs, a0)
    g, b = 0.9, th.arange(4)
    s0, m = t_obs["candidates"], t_obs["action_mask"]
    s1 = (s0 + 0.1) * m[..., None]
    s2 = (s1 + 0.1) * m[..., None]
    with th.no_grad():
        a1 = model.q_net({"candidates": s1, "action_mask": m}).argmax(1)
        a2 = model.q_net({"candidates": s2, "action_mask": m}).argmax(1)
        v2 = model.q_net_target({"candidates": s2, "action_mask": m})[b, a2]
        r0, r1 = s0[b, a0, 0], s1[b, a1, 0]
        y0 = r0 + g * r1 + g**2 * v2                                   # eq. 27, n = 0, N = 2
        y1 = r1 + g * v2                                               # eq. 27, n = 1
        q0 = model.q_net({"candidates": s0, "action_mask": m})[b, a0]
        q1 = model.q_net({"candidates": s1, "action_mask": m})[b, a1]
    assert (roll["horizon"] == 2).all()
    th.testing.assert_close(roll["targets"][0], y0)
    th.testing.assert_close(roll["targets"][1], y1)
    th.testing.assert_close(roll["valid"], th.tensor([[1.0] * 4, [1.0] * 4, [0.0] * 4]))
    th.testing.assert_close(roll["weights"], th.full((3, 4), 0.7))
    model.upper_model = ShiftModel(v_hat=0.3)
    loss, _ = model.imve_loss(t_obs, a0)                               # eq. 26
    th.testing.assert_close(loss, (0.7 * (q0 - y0) ** 2 + 0.7 * (q1 - y1) ** 2).mean())
    # a predicted terminal at the first imagined step cuts the sum: y0 = r0, later terms invalid
    model.upper_model = ShiftModel(v_hat=0.3, done_at=1)
    roll = model.imve_rollout(t_obs, a0)
    th.testing.assert_close(roll["targets"][0], r0)
    assert (roll["valid"][1:] == 0).all()


def test_more_uncertainty_shorter_horizon() -> None:
    model = IMVEDQN("SwarmQPolicy", gym.make("SwarmAlloc-v0"), **SMALL)
    obs = _random_obs(3, 10, np.random.default_rng(6))
    t_obs = {k: th.as_tensor(v).float() for k, v in obs.items()}
    a0 = t_obs["action_mask"].argmax(1)
    res = []
    for v in (0.0, 0.5, 10.0):
        model.upper_model = ShiftModel(v_hat=v)
        roll = model.imve_rollout(t_obs, a0)
        res.append((roll["horizon"][0].item(), roll["weights"][0, 0].item()))
    assert res[0][0] > res[1][0] > res[2][0] == 1
    assert res[0][1] > res[1][1] > res[2][1]


def test_bad_arguments() -> None:
    env = gym.make("SwarmAlloc-v0")
    with pytest.raises(ValueError, match="loss"):
        IMVEDQN("SwarmQPolicy", env, loss="l1")
    with pytest.raises(ValueError, match="Dict"):
        IMVEDQN("SwarmQPolicy", gym.make("CartPole-v1"))


def test_buffer_discounts_are_used() -> None:
    """A semi-MDP buffer's per-sample discounts (gamma^k) replace gamma in the TD target."""
    from stable_baselines3.common.buffers import DictReplayBuffer

    class FixedDiscountBuffer(DictReplayBuffer):
        fixed = None

        def sample(self, batch_size, env=None):
            if FixedDiscountBuffer.fixed is None:
                s = super().sample(batch_size, env)
                FixedDiscountBuffer.fixed = s._replace(discounts=th.full_like(s.rewards, 0.5))
            return FixedDiscountBuffer.fixed

    model = IMVEDQN("SwarmQPolicy", gym.make("SwarmAlloc-v0"), replay_buffer_class=FixedDiscountBuffer,
                    learning_starts=1000, **{k: v for k, v in SMALL.items() if k != "learning_starts"})
    model.learn(total_timesteps=40)                                    # fills the buffer, no training yet
    d = model.replay_buffer.sample(16)
    with th.no_grad():
        q = model.q_net(d.observations).gather(1, d.actions.long())
        v = model._value(d.next_observations).reshape(-1, 1)
        y = d.rewards + (1 - d.dones) * 0.5 * v
        y_gamma = d.rewards + (1 - d.dones) * model.gamma * v
    model.train(gradient_steps=1, batch_size=16)
    logged = model.logger.name_to_value["train/td_loss"]
    assert logged == pytest.approx(((q - y) ** 2).mean().item(), rel=1e-5)
    assert not np.isclose(logged, ((q - y_gamma) ** 2).mean().item(), rtol=1e-3)


@pytest.mark.parametrize("form", ["added", "paper"])
def test_imve_form_sets_what_the_gradient_step_minimises(form: str) -> None:
    """The IMVE loss's forms: ``"added"`` steps on eq. 5 + eq. 26, ``"paper"`` on eq. 26 alone (it replaces eq. 5)."""
    model = IMVEDQN("SwarmQPolicy", gym.make("SwarmAlloc-v0"), use_ensemble=True, ensemble_kwargs=ENS,
                    imve_starts=0, imve_form=form, **SMALL)
    model.learn(total_timesteps=60)
    model.train(gradient_steps=1, batch_size=16)
    values = model.logger.name_to_value
    td, imve, total = values["train/td_loss"], values["train/imve_loss"], values["train/loss"]
    assert total == pytest.approx(imve if form == "paper" else td + imve, rel=1e-6)
    assert not np.isclose(td, imve)
    with pytest.raises(ValueError, match="imve_form"):
        IMVEDQN("SwarmQPolicy", gym.make("SwarmAlloc-v0"), imve_form="replace")


def test_large_margin_anchor_is_zero_only_when_the_reference_leads_by_the_margin() -> None:
    from agents.upper.anchor import large_margin_loss

    q = th.tensor([[1.0, 0.2, -th.inf], [0.0, 1.0, 0.7], [0.0, 0.0, 0.0]])
    mask = th.tensor([[True, True, False], [True, True, True], [False, False, False]])
    ref = th.tensor([0, 0, 0])
    # row 0: the reference leads by 0.8 >= 0.5 -> 0; row 1: max(0, 1.5, 1.2) - 0 = 1.5; row 2: no candidate
    assert large_margin_loss(q, mask, ref, 0.5).item() == pytest.approx(1.5 / 3)


def test_the_anchor_pulls_the_greedy_allocation_towards_the_reference() -> None:
    """With a large anchor weight a fresh network learns the reference network's greedy actions."""
    env = gym.make("SwarmAlloc-v0")
    small = {k: v for k, v in SMALL.items() if k != "seed"}
    reference = IMVEDQN("SwarmQPolicy", env, seed=1, **small)
    model = IMVEDQN("SwarmQPolicy", env, seed=2, anchor_coef=50.0, anchor_margin=0.5, **small)
    model.set_anchor(reference.q_net)
    model.learn(total_timesteps=60)
    n = model.replay_buffer.size()
    obs = {k: v[:n, 0] for k, v in model.replay_buffer.observations.items()}    # the states it trains on
    agree = lambda: float(np.mean(model.predict(obs)[0] == reference.predict(obs)[0]))  # noqa: E731
    before = agree()
    model.train(gradient_steps=300, batch_size=32)
    assert model.logger.name_to_value["train/anchor_loss"] >= 0.0
    assert agree() > before + 0.4                 # 0.02 -> 0.65 at this commit, lr 1e-4
    assert "anchor_net" not in model.get_parameters()
    with pytest.raises(ValueError, match="anchor_coef"):
        IMVEDQN("SwarmQPolicy", env, anchor_coef=-1.0)

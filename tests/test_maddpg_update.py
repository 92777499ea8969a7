"""MADDPG's batched update: equal to a per-agent loop, per-agent clipping, mixed precision."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.logger import Logger

from agents.lower import MADDPG
from agents.lower.nn import clip_grad_norm_per_group, native_bf16_matmul, resolve_train_dtype
from bench.reference.maddpg_loop import LoopMADDPG, check_same_update, fill_buffer
from swarm_gym.envs.path import SwarmPathVecEnv


def _model(train_dtype: str = "float32", n: int = 4, batch: int = 64, max_grad_norm: float = 1.0) -> MADDPG:
    env = SwarmPathVecEnv(1, scenario="V10", n_pursuers=n, n_evaders=n, n_obstacles=0)
    model = MADDPG("MlpPolicy", env, batch_size=batch, buffer_size=4 * batch, seed=0, max_grad_norm=max_grad_norm,
                   policy_kwargs=dict(net_arch=[16, 16], share_actor="per_agent", train_dtype=train_dtype))
    model.set_logger(Logger(folder=None, output_formats=[]))
    return model


@pytest.mark.parametrize("max_grad_norm", [1e9, 0.05])
def test_batched_update_equals_the_per_agent_loop(max_grad_norm: float) -> None:
    """One update from the same weights and batch: the stacked-weight update (simultaneous actor and
    critic steps, per-agent clipping) and the bench's per-agent loop agree to float32 rounding; with
    max_grad_norm 0.05 the clipping binds for every agent, so a joint clip would differ."""
    model = _model(max_grad_norm=max_grad_norm)
    fill_buffer(model, 128, np.random.default_rng(0))
    ref = LoopMADDPG(4, model.observation_space.shape[1], 2, [16, 16], lr=model.learning_rate,
                           gamma=model.gamma, tau=model.tau, max_grad_norm=max_grad_norm)
    before = [p.detach().clone() for p in model.critic.parameters()]
    gap = check_same_update(model, ref, 64)
    moved = max(float((p.detach() - b).abs().max()) for p, b in zip(model.critic.parameters(), before, strict=True))
    assert moved > 1e-4  # the update did something
    assert gap < 1e-5


def test_clip_grad_norm_per_group_matches_one_clip_per_agent() -> None:
    gen = th.Generator().manual_seed(0)
    stacked = [th.nn.Parameter(th.zeros(3, 5, 4)), th.nn.Parameter(th.zeros(3, 4))]
    for p, scale in zip(stacked, (1.0, 3.0), strict=True):
        p.grad = scale * th.randn(p.shape, generator=gen)
    stacked[0].grad[1] *= 1e-3  # agent 1 is under the limit and must stay as it is
    stacked[1].grad[1] *= 1e-3
    per_agent = []
    for g in range(3):
        ps = [th.nn.Parameter(th.zeros_like(p[g])) for p in stacked]
        for q, p in zip(ps, stacked, strict=True):
            q.grad = p.grad[g].clone()
        th.nn.utils.clip_grad_norm_(ps, 0.5)
        per_agent.append(ps)
    norms = clip_grad_norm_per_group(stacked, 0.5)
    assert norms.shape == (3,)
    assert norms[1] < 0.5 < min(norms[0], norms[2])
    for g in range(3):
        for q, p in zip(per_agent[g], stacked, strict=True):
            th.testing.assert_close(p.grad[g], q.grad, rtol=1e-6, atol=1e-7)


def test_train_dtype_resolution_and_bad_value() -> None:
    assert resolve_train_dtype("float32") == th.float32
    assert resolve_train_dtype("bfloat16") == th.bfloat16
    assert resolve_train_dtype("auto") == (th.bfloat16 if native_bf16_matmul("cpu") else th.float32)
    assert resolve_train_dtype("auto", "meta") == th.float32
    with pytest.raises(ValueError, match="train_dtype"):
        resolve_train_dtype("float16")
    with pytest.raises(ValueError, match="train_dtype"):
        _model(train_dtype="half")


def test_bfloat16_update_is_mixed_precision_and_close_to_float32() -> None:
    """bfloat16 matmuls inside the update only: Q outputs and weights stay float32 and near the
    float32 model's; acting is float32 and identical; training stays finite."""
    m32, m16 = _model("float32"), _model("bfloat16")
    m16.policy.load_state_dict(m32.policy.state_dict())
    assert m16.critic.compute_dtype == th.bfloat16
    rng = np.random.default_rng(1)
    obs = th.as_tensor(rng.uniform(-1, 1, (256, 4, 16)), dtype=th.float32)
    act = th.as_tensor(rng.uniform(-1, 1, (256, 4, 2)), dtype=th.float32)
    with th.no_grad():
        q32, q16 = m32.critic(obs, act), m16.critic(obs, act)
    assert q16.dtype == th.float32
    rel = float((q16 - q32).abs().max() / q32.abs().max())
    assert 0.0 < rel < 2e-2  # bfloat16 rounding, not a different function
    np.testing.assert_array_equal(m16.predict(obs[0].numpy(), deterministic=True)[0],
                                  m32.predict(obs[0].numpy(), deterministic=True)[0])
    fill_buffer(m16, 128, np.random.default_rng(0))
    m16.train(gradient_steps=5, batch_size=64)
    assert all(p.dtype == th.float32 and th.isfinite(p).all() for p in m16.policy.parameters())


def test_q_own_action_with_given_base_equals_recomputed() -> None:
    model = _model()
    rng = np.random.default_rng(2)
    obs = th.as_tensor(rng.uniform(-1, 1, (32, 4, 16)), dtype=th.float32)
    act = th.as_tensor(rng.uniform(-1, 1, (32, 4, 2)), dtype=th.float32)
    own = th.as_tensor(rng.uniform(-1, 1, (32, 4, 2)), dtype=th.float32)
    critic = model.critic
    with th.no_grad():
        base = critic._first(obs, act)
        th.testing.assert_close(critic.q_own_action(obs, act, own, base=base), critic.q_own_action(obs, act, own))


def test_scalar_head_gradients() -> None:
    """The critics' custom last layer: exact gradients in float64 (gradcheck); in bfloat16 a float32
    output within bfloat16 rounding of the float32 sum (weights and the weighted sum rounded,
    bias not), and the same gradients as autograd through a cast and a matmul, to bfloat16 rounding."""
    from agents.lower.nn import ScalarHead

    gen = th.Generator().manual_seed(0)
    h = th.randn(3, 8, 50, dtype=th.double, generator=gen, requires_grad=True)
    w = th.randn(3, 8, 1, dtype=th.double, generator=gen, requires_grad=True)
    b = th.randn(3, 1, dtype=th.double, generator=gen, requires_grad=True)
    assert th.autograd.gradcheck(ScalarHead.apply, (h, w, b))
    hb = th.randn(4, 64, 300, generator=gen).bfloat16().requires_grad_()
    w32 = th.randn(4, 64, 1, generator=gen, requires_grad=True)
    b32 = th.randn(4, 1, generator=gen, requires_grad=True)
    g = th.randn(4, 1, 300, generator=gen)
    out = ScalarHead.apply(hb, w32, b32)
    assert out.dtype == th.float32
    grads = th.autograd.grad(out, (hb, w32, b32), g)
    ref_out = th.baddbmm(b32.unsqueeze(-1), w32.transpose(1, 2), hb.float())
    ref = th.autograd.grad(ref_out, (hb, w32, b32), g)
    bound = 2.0 ** -8 * th.bmm(w32.abs().transpose(1, 2), hb.float().abs())
    assert bool(((out - ref_out).detach().abs() <= bound.detach() + 1e-6).all())
    assert float((out - ref_out).detach().abs().max()) > 0  # the rounding is there: the bound is what is tested
    assert th.equal(ScalarHead.apply(th.zeros_like(hb), w32, b32), b32.unsqueeze(-1).expand(4, 1, 300))
    for got, want in zip(grads, ref, strict=True):
        assert got.dtype == want.dtype
        th.testing.assert_close(got.float(), want.float(), rtol=2e-2, atol=2e-2 * float(want.abs().max()))


@pytest.mark.parametrize("dtype", [th.bfloat16, th.float16])
def test_sign_bit_relu_equals_relu(dtype: th.dtype) -> None:
    """The integer-view ReLU: the same values as torch.relu (special values but NaN included) on a fresh
    tensor (in place) and on a view (a new tensor, the view untouched), and the same gradient."""
    from agents.lower.nn import SignBitReLU, activate

    gen = th.Generator().manual_seed(0)
    special = th.tensor([0.0, -0.0, 1e-40, -1e-40, float("inf"), -float("inf"), 3.0, -3.0])
    base = th.cat([th.randn(1000, generator=gen), special])
    for as_view in (False, True):
        leaf = base.clone().requires_grad_()
        x = leaf.to(dtype)
        if as_view:
            x = x.view(2, -1)[1]
        want = th.relu(x.detach().clone())
        y = activate(th.nn.ReLU(), x)
        assert y.grad_fn is not None and "SignBitReLU" in type(y.grad_fn).__name__
        assert th.equal(y, want)  # -0.0 gives +0.0 here (torch.relu keeps -0.0): equal values
        assert not bool((y.view(th.int16) < 0).any())  # no sign bit left
        g = th.randn(y.shape, generator=gen).to(dtype)
        (got,) = th.autograd.grad(y, leaf, g)
        ref_leaf = base.clone().requires_grad_()
        ref_x = ref_leaf.to(dtype).view(2, -1)[1] if as_view else ref_leaf.to(dtype)
        (ref,) = th.autograd.grad(th.relu(ref_x), ref_leaf, g)
        assert th.equal(got, ref)
    view = base.to(dtype).view(2, -1)[1]
    before = view.clone()
    SignBitReLU.apply(view)
    assert th.equal(view.view(th.int16), before.view(th.int16))  # a view is not overwritten


@pytest.mark.parametrize("activation", [th.nn.ReLU, th.nn.Tanh])
def test_stacked_critics_and_actors_equal_one_linear_stack_per_agent(activation: type[th.nn.Module]) -> None:
    """Critics (forward and q_own_action) and actors (shared by group) compute the same function as
    one nn.functional.linear stack per agent."""
    from torch.nn import functional as F

    from agents.lower.policies import CentralCritic, MultiAgentActor

    n, d = 3, 5
    gen = th.Generator().manual_seed(3)
    critic = CentralCritic(n, d, 2, [8, 6], activation_fn=activation)
    actor = MultiAgentActor(d, 2, [7, 4], n_groups=2, groups=np.array([0, 1, 0]), activation_fn=activation)
    with th.no_grad():
        for p in [*critic.parameters(), *actor.parameters()]:
            p.copy_(th.randn(p.shape, generator=gen))
    obs = th.randn(11, n, d, generator=gen)
    act = th.randn(11, n, 2, generator=gen)
    own = th.randn(11, n, 2, generator=gen)
    act_fn = activation()

    def stack(x: th.Tensor, layers: th.nn.ModuleList, g: int) -> th.Tensor:
        for k, layer in enumerate(layers):
            x = F.linear(x, layer.weight[g].t(), layer.bias[g])
            x = act_fn(x) if k < len(layers) - 1 else x
        return x

    with th.no_grad():
        x = th.cat([obs.flatten(1), act.flatten(1)], dim=1)
        want_q = th.stack([stack(x, critic.layers, i)[:, 0] for i in range(n)], dim=1)
        th.testing.assert_close(critic(obs, act), want_q, rtol=1e-5, atol=1e-5)
        mixed = [act.clone() for _ in range(n)]
        for i in range(n):
            mixed[i][:, i] = own[:, i]
        want_own = th.stack([stack(th.cat([obs.flatten(1), mixed[i].flatten(1)], 1), critic.layers, i)[:, 0]
                             for i in range(n)], dim=1)
        th.testing.assert_close(critic.q_own_action(obs, act, own), want_own, rtol=1e-5, atol=1e-5)
        want_raw = th.stack([stack(obs[:, i], actor.layers, int(actor.groups[i])) for i in range(n)], dim=1)
        th.testing.assert_close(actor.raw(obs), want_raw, rtol=1e-5, atol=1e-5)


def test_polyak_update_equals_sb3s() -> None:
    from stable_baselines3.common.utils import polyak_update as sb3_polyak

    from agents.lower.nn import polyak_update

    gen = th.Generator().manual_seed(5)
    src = [th.randn(4, 3, generator=gen), th.randn(7, generator=gen)]
    a = [th.randn(4, 3, generator=gen), th.randn(7, generator=gen)]
    b = [t.clone() for t in a]
    polyak_update(src, a, 0.01)
    sb3_polyak(src, b, 0.01)
    for x, y in zip(a, b, strict=True):
        th.testing.assert_close(x, y, rtol=1e-6, atol=1e-7)
    with pytest.raises(ValueError, match="targets"):
        polyak_update(src, a[:1], 0.01)


def test_relative_critic_features_by_hand_and_in_the_actor_loss() -> None:
    from agents.lower.heads import relative_polar_features
    from agents.lower.policies import CentralCritic

    obs = th.zeros(1, 2, 16)
    obs[0, 0, 2:4] = th.tensor([0.0, 0.5])     # agent 0's target straight up: bearing pi/2
    act = th.tensor([[[0.3, 0.5], [1.0, -1.0]]])  # agent 0 heads up (psi = pi/2); agent 1 has no target
    f = relative_polar_features(act, obs)
    th.testing.assert_close(f[0, 0], th.tensor([0.3, 1.0, 0.0]), atol=1e-6, rtol=0)
    th.testing.assert_close(f[0, 1], th.tensor([1.0, -1.0, 0.0]), atol=1e-6, rtol=0)   # psi = -pi, bearing 0
    critic = CentralCritic(2, 16, 2, [8], action_features="relative")
    gen = th.Generator().manual_seed(0)
    o = th.randn(5, 2, 16, generator=gen)
    a = th.rand(5, 2, 2, generator=gen) * 2 - 1
    own = th.rand(5, 2, 2, generator=gen) * 2 - 1
    with th.no_grad():
        mixed0, mixed1 = a.clone(), a.clone()
        mixed0[:, 0], mixed1[:, 1] = own[:, 0], own[:, 1]
        want = th.stack([critic(o, mixed0)[:, 0], critic(o, mixed1)[:, 1]], dim=1)
        th.testing.assert_close(critic.q_own_action(o, a, own), want, rtol=1e-5, atol=1e-5)
    with pytest.raises(ValueError, match="critic_features"):
        _model().policy.__class__(_model().observation_space, _model().action_space, lambda _: 1e-3,
                                  critic_features="angles")

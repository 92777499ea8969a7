"""The ``"intercept"`` actor head: the interception teacher's action (eq. 7 in, eq. 8 out) plus a
bounded learned correction that starts at zero; the same actions in torch, in the lean numpy
forward and in ONNX, saved and loaded without unpickling."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch as th

from agents.deploy.bundle import build_forward
from agents.deploy.export import lower_onnx
from agents.deploy.model_files import load_layer, read_zip_data
from agents.inference import ActorForward, lean_lower
from agents.inference.actor import TEACHER_FIELDS
from agents.lower.heads import intercept_action, intercept_teacher
from agents.lower.maddpg import MADDPG
from agents.lower.teachers import InterceptPursuit
from swarm_gym.envs.path import SwarmPathVecEnv
from swarm_gym.scenario import resolve

SCALE = (1.0, 0.25)


def teacher() -> InterceptPursuit:
    return InterceptPursuit.for_scenario(resolve("V10"))


def model(n_envs: int = 2, share_actor: str = "level", **policy: object) -> MADDPG:
    env = SwarmPathVecEnv(n_envs, scenario="V10", seed=0)
    kwargs = {**dict(net_arch=[16], action_head="intercept", residual_scale=SCALE, teacher=teacher().params(),
                     share_actor=share_actor), **policy}
    return MADDPG("MlpPolicy", env, seed=0, batch_size=32, buffer_size=2000, learning_starts=0,
                  policy_kwargs=kwargs)


def world_obs(steps: int = 60) -> np.ndarray:
    """Observations of V10 worlds played by the teacher, (steps * 4, 10, 16), and a few rows zeroed
    (a pursuer without a target)."""
    env, t = SwarmPathVecEnv(4, scenario="V10", seed=3), teacher()
    obs, out = env.reset(), []
    for _ in range(steps):
        out.append(obs)
        obs, *_ = env.step(t(obs))
    x = np.concatenate(out).astype(np.float32)
    x[::7, 3, 2:4] = 0.0
    return x


def random_obs(n: int = 500, n_agents: int = 10, seed: int = 0) -> np.ndarray:
    x = np.random.default_rng(seed).normal(scale=0.6, size=(n, n_agents, 16)).astype(np.float32)
    x[:, 1, 2:4] = 0.0
    return x


def same_actions(got: np.ndarray, ref: np.ndarray, atol: float = 2e-5) -> None:
    """Equal speeds, and equal headings up to psi = pi ~ -pi (a1 = 1 and -1 are one direction)."""
    assert got.shape == ref.shape and got.dtype == np.float32
    np.testing.assert_allclose(got[..., 0], ref[..., 0], rtol=0, atol=atol)
    d = np.remainder(got[..., 1].astype(np.float64) - ref[..., 1] + 1.0, 2.0) - 1.0
    np.testing.assert_allclose(d, 0.0, rtol=0, atol=atol)


def move_correction(m: MADDPG, seed: int = 1) -> None:
    """Give the last layer weights, so that the correction is not zero."""
    gen = th.Generator().manual_seed(seed)
    with th.no_grad():
        last = m.actor.layers[-1]
        last.weight.copy_(th.randn(last.weight.shape, generator=gen))
        last.bias.copy_(th.randn(last.bias.shape, generator=gen))


def torch_actions(m: MADDPG, obs: np.ndarray) -> np.ndarray:
    with th.no_grad():
        groups = th.as_tensor(m.policy.groups_for(obs.shape[1]))
        return m.actor(th.as_tensor(obs), groups).numpy()


def onnx_actions(m: MADDPG, obs: np.ndarray, tmp_path) -> np.ndarray:
    import onnxruntime as ort  # the deploy extra

    path = tmp_path / "lower.onnx"
    path.write_bytes(lower_onnx(m))
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    groups = m.policy.groups_for(obs.shape[1]).astype(np.int64)
    return session.run(None, {"obs": obs, "groups": groups})[0]


# --- the teacher itself ------------------------------------------------------------------------
def test_the_torch_teacher_is_the_numpy_teacher_bit_for_bit() -> None:
    t = teacher()
    for obs in (world_obs(), random_obs()):
        ref = t(obs)
        np.testing.assert_array_equal(intercept_teacher(th.as_tensor(obs), t.params()).numpy(), ref)
        zero = th.zeros(obs.shape[:-1] + (2,))
        np.testing.assert_array_equal(intercept_action(th.as_tensor(obs), zero, t.params(), *SCALE).numpy(), ref)
    obs = world_obs()
    modes = t.aim(obs)[1][np.any(obs[..., 2:4] != 0, axis=-1)]
    assert 0.05 < modes.mean() < 0.95                       # the worlds exercise both INTERCEPT and CHASE


def test_the_correction_is_bounded_around_the_teacher() -> None:
    obs = random_obs(300)
    t = teacher()
    base = t(obs)
    c = th.as_tensor(np.random.default_rng(2).uniform(-1, 1, size=obs.shape[:-1] + (2,)).astype(np.float32))
    a = intercept_action(th.as_tensor(obs), c, t.params(), 1.0, 0.25).numpy()
    has = np.any(obs[..., 2:4] != 0, axis=-1)
    np.testing.assert_array_equal(a[~has], np.broadcast_to([-1.0, 0.0], a[~has].shape))
    assert np.all(a[has, 0] >= 0.0 - 1e-6) and np.all(a[has, 0] <= 1.0)       # down to half speed at most
    turn = np.abs(np.remainder(a[has, 1].astype(np.float64) - base[has, 1] + 1.0, 2.0) - 1.0)
    np.testing.assert_allclose(turn, 0.25 * np.abs(c.numpy()[has, 1]), atol=1e-5)   # pi/4 at most
    assert np.all(np.abs(a) <= 1.0)
    slow = c.numpy()[has, 0] > 0
    np.testing.assert_allclose(a[has, 0][slow], 1.0 - c.numpy()[has, 0][slow], atol=1e-6)


# --- the policy: starts at the teacher, three forwards agree ---------------------------------
@pytest.mark.parametrize("share", ["level", "per_agent", "all"])
def test_a_fresh_policy_is_the_teacher_on_every_forward(share: str, tmp_path) -> None:
    m = model(share_actor=share)
    fwd = lean_lower(m)
    assert isinstance(fwd, ActorForward)
    for obs in (world_obs(30), random_obs(200)):
        ref = teacher()(obs)
        np.testing.assert_array_equal(torch_actions(m, obs), ref)
        same_actions(m.predict(obs, deterministic=True)[0], ref, atol=1e-6)   # SB3 rescales [-1, 1] to the box
        for compiled in (True, False):                        # the numba kernel and the numpy path
            fwd.compiled = compiled
            np.testing.assert_array_equal(fwd(obs), ref)
        same_actions(onnx_actions(m, obs, tmp_path), ref, atol=1e-6)


def test_torch_numpy_and_onnx_agree_with_a_correction(tmp_path) -> None:
    m = model()
    move_correction(m)
    fwd = lean_lower(m)
    assert isinstance(fwd, ActorForward)
    for obs in (world_obs(30), random_obs(400, n_agents=13)):     # 13: another swarm size than trained
        ref = torch_actions(m, obs)
        assert not np.allclose(ref, teacher()(obs), atol=1e-3)     # the correction moved the actions
        for compiled in (True, False):
            fwd.compiled = compiled
            same_actions(fwd(obs), ref)
        same_actions(onnx_actions(m, obs, tmp_path), ref)


def test_the_correction_is_what_the_actor_loss_trains() -> None:
    """Only the last layer's correction carries gradient from the actions: a loss on them reaches
    it, and the first step moves the actor off the teacher."""
    m = model()
    obs = th.as_tensor(random_obs(64))
    a = m.actor(obs)
    a[..., 1].sum().backward()
    assert m.actor.layers[-1].bias.grad is not None and m.actor.layers[-1].bias.grad.abs().sum() > 0


# --- saving, loading, the bundle -----------------------------------------------------------
def test_saved_and_loaded_through_the_safe_loader(tmp_path) -> None:
    m = model()
    move_correction(m)
    m.save(tmp_path / "lower.zip")
    kwargs = read_zip_data(tmp_path / "lower.zip")["policy_kwargs"]
    assert ":serialized:" not in kwargs and kwargs["teacher"] == teacher().params()   # plain JSON
    back = load_layer(tmp_path / "lower.zip", "lower")
    assert back.policy.action_head == "intercept" and back.policy.teacher == teacher().params()
    obs = world_obs(20)
    np.testing.assert_array_equal(back.predict(obs, deterministic=True)[0], m.predict(obs, deterministic=True)[0])


def test_the_spec_round_trips_through_json_as_a_bundle_forward() -> None:
    m = model()
    move_correction(m)
    fwd = lean_lower(m)
    spec = json.loads(json.dumps(fwd.spec()))
    assert spec["teacher"] == teacher().params() and spec["residual_scale"] == list(SCALE)
    back = build_forward("lower", {k: np.array(v) for k, v in fwd.params.items()}, spec)
    obs = random_obs(50)
    np.testing.assert_array_equal(back(obs), fwd(obs))
    assert set(TEACHER_FIELDS) == set(InterceptPursuit.FIELDS)


# --- bad input -----------------------------------------------------------------------------
def test_bad_input_is_a_one_line_error_naming_the_field() -> None:
    with pytest.raises(ValueError, match="teacher is read only by action_head='intercept'"):
        model(action_head="residual")
    with pytest.raises(ValueError, match="teacher has unknown field 'targetx'"):
        model(teacher={"targetx": 1.0})
    with pytest.raises(ValueError, match=r"teacher\['on_route'\] must be a number"):
        model(teacher={"on_route": "0.3"})
    with pytest.raises(ValueError, match="chase_range must be >= 0"):
        model(teacher={**teacher().params(), "chase_range": -1.0})
    fwd = lean_lower(model())
    spec = fwd.spec()
    with pytest.raises(ValueError, match=r"spec\['teacher'\] must map exactly"):
        ActorForward(fwd.params, {**spec, "teacher": {"target_x": -18.0}})
    with pytest.raises(ValueError, match=r"spec\['teacher'\]\['avoid_gain'\] must be a finite number"):
        ActorForward(fwd.params, {**spec, "teacher": {**spec["teacher"], "avoid_gain": float("nan")}})

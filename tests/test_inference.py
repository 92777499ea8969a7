"""Lean inference (agents.inference): numpy forwards equal SB3's deterministic predict; the faster
observation builders of swarm_gym.observe give the same bytes as the straightforward ones."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from torch import nn

from agents.hrl.policy import HierarchicalPolicy, ensemble_h_fn
from agents.inference import (
    ActorForward,
    QNetForward,
    TorchActorForward,
    TorchQForward,
    lean_lower,
    lean_upper,
)
from agents.lower.policies import MADDPGPolicy
from agents.upper.policies import SwarmQPolicy
from swarm_gym import observe
from swarm_gym.engine import SwarmEngine
from swarm_gym.envs.alloc import alloc_spaces
from swarm_gym.geometry import pairwise_distance
from swarm_gym.rewards import capture_probability, joint_capture_probability
from swarm_gym.scenario import preset


def q_policy(seed: int = 0, **kwargs) -> SwarmQPolicy:  # noqa: ANN003
    th.manual_seed(seed)
    obs_space, act_space = alloc_spaces(preset("V10"))
    return SwarmQPolicy(obs_space, act_space, lambda _: 1e-3, **kwargs)


def actor_policy(seed: int = 0, n_agents: int = 10, obs_dim: int = 16, **kwargs) -> MADDPGPolicy:  # noqa: ANN003
    th.manual_seed(seed)
    return MADDPGPolicy(spaces.Box(-10, 10, (n_agents, obs_dim), np.float32),
                        spaces.Box(-1, 1, (n_agents, 2), np.float32), lambda _: 1e-3, **kwargs)


def alloc_obs(rng: np.random.Generator, n: int, n_j: int, n_f: int = 19) -> tuple[np.ndarray, np.ndarray]:
    cand = rng.normal(size=(n, n_j, n_f)).astype(np.float32)
    mask = (rng.uniform(size=(n, n_j)) > 0.3).astype(np.int8)
    mask[0] = 0                                                  # a world with nothing left to choose
    mask[1] = 0
    mask[1, n_j - 1] = 1                                         # one with a single valid candidate
    return cand, mask


# --- upper layer ----------------------------------------------------------------------------
@pytest.mark.parametrize("pooling", ["meanmax", "none"])
@pytest.mark.parametrize("n_j", [10, 35])
def test_qnet_forward_equals_sb3_predict(pooling: str, n_j: int) -> None:
    pol = q_policy(pooling=pooling, net_arch=[64, 64])
    fwd = lean_upper(pol)
    assert isinstance(fwd, QNetForward)
    cand, mask = alloc_obs(np.random.default_rng(n_j), 16, n_j)
    with th.no_grad():
        ref_q = pol.q_net({"candidates": th.as_tensor(cand), "action_mask": th.as_tensor(mask.astype(np.float32))})
    ref_q = ref_q.numpy()
    ref_a, _ = pol.predict({"candidates": cand, "action_mask": mask}, deterministic=True)
    assert fwd.compiled                                          # numba is a dependency
    for compiled in (True, False):                               # the numba kernel and the numpy path
        fwd.compiled = compiled
        q = fwd.q_values(cand, mask)
        assert q.dtype == np.float32
        assert np.array_equal(np.isinf(q), np.isinf(ref_q)) and np.array_equal(np.isinf(q), mask == 0)
        np.testing.assert_allclose(q[mask > 0], ref_q[mask > 0], rtol=1e-5, atol=1e-5)
        np.testing.assert_array_equal(fwd.act(cand, mask), ref_a)
    a1, _ = fwd.predict({"candidates": cand[3], "action_mask": mask[3]})
    assert int(a1) == int(ref_a[3])


def test_qnet_views_follow_in_place_updates() -> None:
    pol, other = q_policy(0), q_policy(1)
    fwd = lean_upper(pol)
    cand, mask = alloc_obs(np.random.default_rng(0), 8, 10)
    before = fwd.q_values(cand, mask)
    pol.load_state_dict(other.state_dict())                     # in place, as SB3's set_parameters
    after = fwd.q_values(cand, mask)
    assert not np.allclose(before[mask > 0], after[mask > 0])
    np.testing.assert_array_equal(fwd.act(cand, mask), other.predict({"candidates": cand, "action_mask": mask},
                                                                     deterministic=True)[0])


def test_qnet_unknown_activation_falls_back_to_the_module() -> None:
    pol = q_policy(activation_fn=nn.ELU)
    fwd = lean_upper(pol)
    assert isinstance(fwd, TorchQForward)
    cand, mask = alloc_obs(np.random.default_rng(2), 6, 10)
    np.testing.assert_array_equal(fwd.act(cand, mask),
                                  pol.predict({"candidates": cand, "action_mask": mask}, deterministic=True)[0])


def test_qnet_bad_input() -> None:
    fwd = lean_upper(q_policy())
    cand, mask = alloc_obs(np.random.default_rng(0), 4, 10)
    with pytest.raises(ValueError, match="candidates must have shape"):
        fwd.q_values(cand[..., :5], mask)
    with pytest.raises(ValueError, match="action_mask must have shape"):
        fwd.q_values(cand, mask[:, :3])
    cand[2, 1, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        fwd.q_values(cand, mask)
    with pytest.raises(ValueError, match="Q-values contain NaN"):
        fwd.q_values(cand, mask, check=False)
    with pytest.raises(ValueError, match="deterministic"):
        fwd.predict({"candidates": cand, "action_mask": mask}, deterministic=False)
    with pytest.raises(ValueError, match="kind"):
        QNetForward(fwd.params, {"kind": "maddpg_actor"})
    with pytest.raises(ValueError, match="unexpected parameter"):
        QNetForward({**fwd.params, "extra.0.weight": np.zeros((2, 2), np.float32)}, fwd.spec())
    assert lean_upper(object()) is None


# --- lower layer ----------------------------------------------------------------------------
@pytest.mark.parametrize("share", ["per_agent", "level", "all"])
@pytest.mark.parametrize("head", ["tanh", "polar", "residual"])
def test_actor_forward_equals_sb3_predict(share: str, head: str) -> None:
    pol = actor_policy(share_actor=share, action_head=head, obs_dim=18 if share == "all" else 16)
    with th.no_grad():                                           # the residual head starts at zero: move it
        pol.actor.layers[-1].weight.normal_()
        pol.actor.layers[-1].bias.normal_()
    fwd = lean_lower(pol)
    assert isinstance(fwd, ActorForward)
    rng = np.random.default_rng(3)
    sizes = [10] if share == "per_agent" else [10, 35, 3]
    for n_i in sizes:
        obs = rng.normal(size=(5, n_i, pol.obs_dim)).astype(np.float32)
        obs[:, 1, 2:4] = 0.0                                     # a pursuer without a target
        ref, _ = pol.predict(obs, deterministic=True)
        for compiled in (True, False):                           # the numba kernel and the numpy path
            fwd.compiled = compiled
            got = fwd(obs)
            assert got.shape == ref.shape == (5, n_i, 2) and got.dtype == np.float32
            np.testing.assert_allclose(got, ref, rtol=1e-5, atol=1e-5)
            np.testing.assert_allclose(fwd(obs[0]), ref[0], rtol=1e-5, atol=1e-5)
    n_g = 10 if share == "per_agent" else 12
    np.testing.assert_array_equal(fwd.groups_for(n_g), pol.groups_for(n_g))


def test_actor_views_follow_training_updates() -> None:
    pol = actor_policy(0)
    fwd = lean_lower(pol)
    obs = np.random.default_rng(0).normal(size=(4, 10, 16)).astype(np.float32)
    before = fwd(obs)
    loss = pol.actor(th.as_tensor(obs)).pow(2).sum()
    pol.actor.optimizer.zero_grad()
    loss.backward()
    pol.actor.optimizer.step()                                  # Adam updates the parameters in place
    after = fwd(obs)
    assert not np.allclose(before, after)
    np.testing.assert_allclose(after, pol.predict(obs, deterministic=True)[0], rtol=1e-5, atol=1e-6)


def test_actor_bad_input_and_per_agent_size() -> None:
    fwd = lean_lower(actor_policy(share_actor="per_agent"))
    with pytest.raises(ValueError, match="per_agent"):
        fwd(np.zeros((1, 7, 16), np.float32))
    with pytest.raises(ValueError, match="observation must have shape"):
        fwd(np.zeros((1, 10, 5), np.float32))
    obs = np.zeros((1, 10, 16), np.float32)
    obs[0, 0, 0] = np.inf
    with pytest.raises(ValueError, match="NaN or inf"):
        fwd(obs)
    with pytest.raises(ValueError, match="weight sets"):
        ActorForward(fwd.params, {**fwd.spec(), "share_actor": "all"})
    assert lean_lower(object()) is None


def test_torch_actor_fallback_equals_predict() -> None:
    pol = actor_policy(share_actor="level")
    fwd = TorchActorForward(pol.actor, pol.groups_for)
    obs = np.random.default_rng(5).normal(size=(3, 20, 16)).astype(np.float32)
    np.testing.assert_allclose(fwd(obs), pol.predict(obs, deterministic=True)[0], rtol=1e-6, atol=1e-7)


def test_safetensors_and_json_round_trip(tmp_path) -> None:  # noqa: ANN001
    """The pieces of a pickle-free deployment format: arrays by state-dict name + a JSON spec."""
    from safetensors.numpy import load_file, save_file

    q_pol, a_pol = q_policy(4), actor_policy(4, share_actor="level", action_head="residual")
    for fwd, cls in ((lean_upper(q_pol), QNetForward), (lean_lower(a_pol), ActorForward)):
        save_file({k: np.ascontiguousarray(v) for k, v in fwd.params.items()}, str(tmp_path / "w.safetensors"))
        (tmp_path / "spec.json").write_text(json.dumps(fwd.spec()))
        back = cls(load_file(str(tmp_path / "w.safetensors")), json.loads((tmp_path / "spec.json").read_text()))
        assert back.spec() == fwd.spec()
        if cls is QNetForward:
            cand, mask = alloc_obs(np.random.default_rng(1), 6, 20)
            np.testing.assert_array_equal(back.q_values(cand, mask), fwd.q_values(cand, mask))
        else:
            obs = np.random.default_rng(1).normal(size=(2, 20, 16)).astype(np.float32)
            np.testing.assert_array_equal(back(obs), fwd(obs))


# --- the hierarchical policy on the lean path ----------------------------------------------
def test_hierarchical_policy_lean_matches_sb3_path() -> None:
    """Same allocations and velocities through the lean forwards as through SB3's predict."""
    import gymnasium as gym

    from agents.upper import IMVEDQN

    th.manual_seed(0)
    upper = IMVEDQN("SwarmQPolicy", gym.make("SwarmAlloc-v0", scenario="V10"), use_ensemble=True, seed=0,
                    ensemble_kwargs=dict(n_members=3, hidden_sizes=(32, 32)), device="cpu")
    lower = actor_policy(1)
    cfg = preset("V10", max_steps=40)
    lean = HierarchicalPolicy(upper, lower, h_fn=ensemble_h_fn(upper))
    slow = HierarchicalPolicy(upper, lower, h_fn=ensemble_h_fn(upper), lean=False)
    assert isinstance(lean._upper_fwd, QNetForward) and isinstance(lean._lower_fwd, ActorForward)
    assert slow._upper_fwd is None and slow._lower_fwd is None
    engines = [SwarmEngine(cfg, 3, seed=11) for _ in range(2)]
    for e in engines:
        e.reset()
    for pol in (lean, slow):
        pol.reset(engines[0])
    for _ in range(cfg.max_steps):
        (v1, a1), (v2, a2) = lean.step(engines[0]), slow.step(engines[1])
        np.testing.assert_array_equal(a1, a2)
        np.testing.assert_allclose(v1, v2, rtol=1e-5, atol=1e-5)
        engines[0].step(v1)
        engines[1].step(v1)
    np.testing.assert_array_equal(lean.horizon, slow.horizon)
    assert lean.decision_seconds > 0


# --- observation builders: same bytes as the straightforward versions -----------------------
def _take_ref(arr: np.ndarray, idx: np.ndarray) -> np.ndarray:
    out = np.take_along_axis(arr, np.maximum(idx, 0)[..., None], axis=1)
    return out * (idx >= 0)[..., None]


def _nearest_neighbour_ref(engine: SwarmEngine) -> tuple[np.ndarray, np.ndarray]:
    d = pairwise_distance(engine.p_pos, engine.p_pos)
    valid = engine.p_active[:, None, :] & ~np.eye(engine.n_pursuers, dtype=bool)[None]
    dd = np.where(valid, d, np.inf)
    idx = np.where(np.isfinite(np.min(dd, axis=-1)), np.argmin(dd, axis=-1), -1)
    dist = np.where(idx >= 0, np.take_along_axis(d, np.maximum(idx, 0)[..., None], axis=2)[..., 0], np.inf)
    return idx, dist


def _lower_observation_ref(engine: SwarmEngine, allocation: np.ndarray, ability: bool) -> np.ndarray:
    nn_idx, _ = _nearest_neighbour_ref(engine)
    d = pairwise_distance(engine.p_pos, engine.o_pos)
    no_idx = np.argmin(d, axis=2) if engine.n_obstacles else None
    alloc = np.where(allocation >= 0, allocation, -1)
    has = (alloc >= 0) & np.take_along_axis(engine.e_active, np.maximum(alloc, 0), axis=1)
    alloc = np.where(has, alloc, -1)
    p = engine.p_pos
    rel = lambda x, idx: (_take_ref(x, idx) - p) * (idx >= 0)[..., None] / observe.POS_SCALE  # noqa: E731
    parts = [p / engine.half_extent, rel(engine.e_pos, alloc), rel(engine.p_pos, nn_idx),
             rel(engine.o_pos, no_idx) if engine.n_obstacles else np.zeros_like(p), engine.p_vel,
             _take_ref(engine.e_vel, alloc), _take_ref(engine.p_vel, nn_idx),
             _take_ref(engine.o_vel, no_idx) if engine.n_obstacles else np.zeros_like(p)]
    if ability:
        parts.append(np.broadcast_to(np.stack([engine.capture_radius, engine.p_vmax], axis=-1), p.shape[:2] + (2,)))
    return (np.concatenate(parts, axis=-1) * engine.p_active[..., None]).astype(np.float32)


def _alloc_features_ref(engine: SwarmEngine, pursuer: np.ndarray, allocation: np.ndarray) -> np.ndarray:
    q = capture_probability(engine.capture_radius[None, :, None], pairwise_distance(engine.p_pos, engine.e_pos))
    b = np.arange(engine.n_worlds)
    n_j = engine.n_evaders
    p_i, v_i = engine.p_pos[b, pursuer], engine.p_vel[b, pursuer]
    rel = engine.e_pos - p_i[:, None, :]
    dist = np.sqrt(np.sum(rel * rel, axis=-1))
    q_i = q[b, pursuer]
    qbar = joint_capture_probability(q, allocation)
    rep = lambda x: np.broadcast_to(x[:, None], (engine.n_worlds, n_j) + x.shape[1:])  # noqa: E731
    cols = [rep(p_i / engine.half_extent), rep(v_i), rep(engine.capture_radius[pursuer])[..., None],
            rep(engine.p_vmax[pursuer])[..., None], engine.e_pos / engine.half_extent, engine.e_vel,
            np.broadcast_to(engine.e_vmax, (engine.n_worlds, n_j))[..., None], rel / observe.POS_SCALE,
            (dist / observe.POS_SCALE)[..., None], q_i[..., None], qbar[..., None],
            (allocation.sum(axis=1) / engine.n_pursuers)[..., None],
            ((1.0 - qbar) * q_i * engine.e_vmax[None])[..., None],
            rep(allocation.any(axis=2).sum(axis=1) / engine.n_pursuers)[..., None]]
    feats = np.concatenate([np.asarray(x, dtype=np.float64) for x in cols], axis=-1)
    return (feats * engine.e_active.astype(np.int8)[..., None]).astype(np.float32)


@pytest.mark.parametrize("scenario,n_worlds,n_obstacles", [("V10", 1, 4), ("V35", 3, 8), ("V20", 4, 0)])
def test_observations_are_byte_identical_to_the_reference(scenario: str, n_worlds: int, n_obstacles: int) -> None:
    rng = np.random.default_rng(7)
    cfg = preset(scenario, n_obstacles=n_obstacles)
    eng = SwarmEngine(cfg, n_worlds, seed=3)
    eng.reset()
    for _ in range(25):
        eng.step(rng.normal(size=(n_worlds, cfg.n_pursuers, 2)))
    eng.p_active[0, 1] = False
    eng.e_active[0, 2] = False
    alloc = rng.integers(-1, cfg.n_evaders, (n_worlds, cfg.n_pursuers))
    nn_idx, no_idx = observe.nearest_neighbour(eng)[0], observe.nearest_obstacle(eng)[0]
    for ability in (False, True):
        ref = _lower_observation_ref(eng, alloc, ability).tobytes()
        for compiled in (True, False):
            got = observe.lower_observation(eng, alloc, ability=ability, compiled=compiled)
            assert got.dtype == np.float32 and got.tobytes() == ref, (compiled, ability)
            got = observe.lower_observation(eng, alloc, ability=ability, nn_idx=nn_idx, no_idx=no_idx,
                                            compiled=compiled)
            assert got.tobytes() == ref, (compiled, ability, "given indices")
    with pytest.raises(ValueError, match="allocation"):
        observe.lower_observation(eng, np.full_like(alloc, cfg.n_evaders))
    for got, ref in zip(observe.nearest_neighbour(eng), _nearest_neighbour_ref(eng), strict=True):
        assert got.tobytes() == ref.tobytes()
    x = rng.uniform(size=(n_worlds, cfg.n_pursuers, cfg.n_evaders)) < 0.15
    pursuer = rng.integers(0, cfg.n_pursuers, n_worlds)
    ref = _alloc_features_ref(eng, pursuer, x).tobytes()
    for compiled in (True, False):
        feats, mask = observe.alloc_features(eng, pursuer, x, compiled=compiled)
        assert feats.dtype == np.float32 and feats.tobytes() == ref, compiled
        np.testing.assert_array_equal(mask, eng.e_active.astype(np.int8))
    with pytest.raises(ValueError, match="pursuer"):
        observe.alloc_features(eng, np.full(n_worlds, cfg.n_pursuers), x)
    # the running product of eq. 42 kept by HierarchicalPolicy, pursuer by pursuer, gives the same bytes
    q = observe.capture_matrix(eng)
    miss = np.ones((n_worlds, cfg.n_evaders))
    xs = np.zeros_like(x)
    for i in range(cfg.n_pursuers):
        j = rng.integers(0, cfg.n_evaders, n_worlds)
        xs[np.arange(n_worlds), i, j] = True
        miss[np.arange(n_worlds), j] *= 1.0 - q[np.arange(n_worlds), i, j]
    assert (1.0 - miss).tobytes() == joint_capture_probability(q, xs).tobytes()
    for compiled in (True, False):
        f1, _ = observe.alloc_features(eng, pursuer, xs, q, qbar=1.0 - miss, compiled=compiled)
        assert f1.tobytes() == _alloc_features_ref(eng, pursuer, xs).tobytes(), compiled


# --- the ensemble's V-hat (eq. 20) behind the adaptive H (eq. 21) ----------------------------
def test_ensemble_vhat_equals_the_module_and_follows_its_statistics() -> None:
    import gymnasium as gym

    from agents.inference import EnsembleVHat, lean_vhat
    from agents.upper import IMVEDQN

    th.manual_seed(0)
    model = IMVEDQN("SwarmQPolicy", gym.make("SwarmAlloc-v0", scenario="V10"), use_ensemble=True, seed=0,
                    ensemble_kwargs=dict(n_members=5, hidden_sizes=(64, 64)), device="cpu")
    fwd = lean_vhat(model.upper_model)
    assert isinstance(fwd, EnsembleVHat)
    rng = np.random.default_rng(0)
    ens = model.upper_model.ensemble
    ens.update_normalizer(rng.normal(1.0, 3.0, (300, ens.input_dim)).astype(np.float32),
                          rng.normal(size=(300, ens.output_dim)).astype(np.float32))   # in place: the views see it
    cand, mask = alloc_obs(rng, 8, 35)
    mask[0, 3] = 1
    act = np.array([int(np.nonzero(m)[0][0]) for m in mask])
    with th.no_grad():
        ref = model.upper_model.uncertainty(th.as_tensor(cand), th.as_tensor(mask.astype(np.float32)),
                                            th.as_tensor(act)).numpy()
    np.testing.assert_allclose(fwd(cand, mask, act), ref, rtol=1e-4, atol=1e-7)
    h_lean, h_ref = ensemble_h_fn(model), ensemble_h_fn(model, lean=False)
    obs = {"candidates": cand, "action_mask": mask}
    np.testing.assert_array_equal(h_lean(obs, act), h_ref(obs, act))
    with pytest.raises(ValueError, match="features"):
        fwd(cand[..., :7], mask, act)
    with pytest.raises(ValueError, match="missing"):
        EnsembleVHat({k: v for k, v in fwd.params.items() if k != "count"}, fwd.spec())

"""An early-stopped cross-training resumes exactly: the resumed run's replay buffers, models,
counters, curves and TensorBoard steps are those of the run that was never stopped
(agents/itm/resume.py); the worlds' state between two steps round-trips."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch as th

from agents.common.errors import UnsafeModelError
from agents.itm.config import PAPER_METHOD
from agents.itm.generations import checkpoint_dir
from swarm_gym.envs.hrl_vec import SwarmHRLVecEnv
from tests.test_itm import TINY
from tests.test_tb_helpers import tensorboard_scalars

ENV = dict(scenario="V10", max_steps=60, instance_seeds=[4, 5, 6], seed=1)


def _random_steps(env, rng, steps):
    """``steps`` random valid decisions; (observations, rewards, dones) of each."""
    out = []
    obs = env._observe()
    for _ in range(steps):
        actions = np.array([rng.choice(np.flatnonzero(m)) for m in obs["action_mask"]])
        obs, r, d, _ = env.step(actions)
        out.append((obs["candidates"].copy(), r.copy(), d.copy()))
    return out


def test_worlds_state_round_trips_mid_episode():
    """Snapshot 3 worlds mid-episode; a fresh env put in that state plays on exactly as the original."""
    env = SwarmHRLVecEnv(3, **ENV)
    env.reset()
    rng = np.random.default_rng(0)
    _random_steps(env, rng, 23)
    arrays, rest = env.get_state()
    assert (env.engine.t > 0).all() and json.loads(json.dumps(rest)) == rest     # mid-episode; JSON as it is
    arrays = {k: v.copy() for k, v in arrays.items()}
    ahead = _random_steps(env, np.random.default_rng(7), 150)
    assert sum(int(d.sum()) for _, _, d in ahead) >= 3                    # episodes ended and the pool drew again
    fresh = SwarmHRLVecEnv(3, **{**ENV, "seed": 99})
    fresh.reset()                                                          # another state, then the saved one
    fresh.set_state(arrays, json.loads(json.dumps(rest)))
    again = _random_steps(fresh, np.random.default_rng(7), 150)
    for k, (a, b) in enumerate(zip(ahead, again, strict=True)):
        for x, y in zip(a, b, strict=True):
            np.testing.assert_array_equal(x, y, err_msg=f"step {k}")


def test_worlds_state_of_another_shape_is_refused_naming_the_entry():
    env = SwarmHRLVecEnv(3, **ENV)
    env.reset()
    arrays, rest = env.get_state()
    with pytest.raises(ValueError, match="engine.p_pos"):
        SwarmHRLVecEnv(2, **ENV).set_state(arrays, rest)
    with pytest.raises(ValueError, match="bit_generator"):
        env.set_state(arrays, {**rest, "pool_rng": {"bit_generator": "os.system"}})


def _buffers(model) -> dict[str, np.ndarray]:
    rb, n = model.replay_buffer, model.replay_buffer.size()
    out = {"pos": np.array([rb.pos]), "full": np.array([rb.full])}
    for name, value in vars(rb).items():
        for key, array in (value.items() if isinstance(value, dict) else [("", value)]):
            if isinstance(array, np.ndarray) and array.shape[:1] == (rb.buffer_size,):
                out[f"{name}.{key}"] = array[:n]
    return out


def _params(model) -> dict[str, th.Tensor]:
    out = {f"policy.{k}": v for k, v in model.policy.state_dict().items()}
    if getattr(model, "upper_model", None) is not None:
        out.update({f"upper_model.{k}": v for k, v in model.upper_model.state_dict().items()})
    return out


def _assert_same_runs(whole, parts, folders, e_c: int, killed: bool = False) -> None:
    """The resumed run ``parts`` ended as the run ``whole`` that never stopped. ``killed``: a process
    died after its last checkpoint, so the TensorBoard points it wrote after that are written again
    on resume (the same steps and values, twice): compare each tag's distinct points."""
    drop = ("wall_seconds", "buffer_sha256", "cross_generation")   # times, files' bytes, checkpoints written
    assert {k: v for k, v in parts.state.to_json().items() if k not in drop} == \
        {k: v for k, v in whole.state.to_json().items() if k not in drop}
    assert parts.state.phase == "done" and parts.state.cross_episodes == e_c
    for layer in ("upper", "lower"):
        a, b = _buffers(getattr(whole, layer)), _buffers(getattr(parts, layer))
        assert a.keys() == b.keys() and int(a["pos"][0]) > 0
        for key in a:
            np.testing.assert_array_equal(a[key], b[key], err_msg=f"{layer} replay buffer {key}")
        pa, pb = _params(getattr(whole, layer)), _params(getattr(parts, layer))
        assert pa.keys() == pb.keys()
        for key in pa:
            assert th.equal(pa[key], pb[key]), f"{layer} {key}"
        for name in ("num_timesteps", "_n_updates", "_episode_num"):
            assert getattr(getattr(whole, layer), name) == getattr(getattr(parts, layer), name), (layer, name)
    assert parts.lower_trainer.updates == whole.lower_trainer.updates > 0
    assert parts.curve == whole.curve and parts.ens_cb.h_history == whole.ens_cb.h_history
    for sub in ("cross", "lower_cross"):      # every TensorBoard scalar, steps and values (time/fps: its steps)
        scalars = [tensorboard_scalars(p / "tb" / sub) for p in folders]
        for tb in scalars:
            tb.update({tag: [s for s, _ in pts] for tag, pts in tb.items() if tag.startswith("time/")})
            if killed:
                tb.update({tag: sorted(set(pts)) for tag, pts in tb.items()})
        assert scalars[0] and scalars[0] == scalars[1], sub


def _stop_and_resume(tmp_path, until: int, **cfg):
    """(the uninterrupted run, the run stopped at ``until`` episodes, what its resume.json holds,
    the resumed run)."""
    from agents.itm.run import train_itm

    whole = train_itm("V10", "quick", seed=5, out=tmp_path / "whole", **cfg)
    first = train_itm("V10", "quick", seed=5, out=tmp_path / "parts", until_episodes=until, **cfg)
    assert first.state.cross_episodes == until and first.state.phase == "cross"
    assert first.state.resume_sha256                                     # a checkpoint to resume exactly
    saved = json.loads((checkpoint_dir(tmp_path / "parts") / "resume.json").read_text())
    parts = train_itm("V10", "quick", seed=5, out=tmp_path / "parts", resume=True, **cfg)
    return whole, first, saved, parts


@pytest.mark.slow
@pytest.mark.parametrize(("n_worlds", "train_freq"), [(1, 1), (3, 4)])
def test_stopped_then_resumed_run_equals_the_uninterrupted_run(tmp_path, n_worlds, train_freq):
    """Every phase; with three worlds and ``train_freq`` 4 the stop falls inside a window of the
    upper model's updates, which the resumed run completes, and in a step where two episodes end."""
    cfg = {**TINY, "e_c": 6, "e_pu": 10, "n_worlds": n_worlds, "lower_batch_size": 32,   # both layers train
           "upper_kwargs": {**TINY["upper_kwargs"], "train_freq": train_freq}}
    whole, _, saved, parts = _stop_and_resume(tmp_path, 2, **cfg)
    # (3, 4): the stop fell 2 steps before an update, and another world's episode ended in its step
    assert (saved["window_left"] > 0) == (train_freq > 1) and bool(saved["pending"]) == (n_worlds > 1)
    _assert_same_runs(whole, parts, (tmp_path / "whole", tmp_path / "parts"), cfg["e_c"])


#: cross-training alone (no pre-training): a few seconds
FAST = {**TINY, "ablation": "ITM/UL&LL", "lower_batch_size": 32}


def test_three_worlds_stopped_mid_episode_resume_exactly(tmp_path):
    """Episodes long enough to end at different times: at the stop two worlds are far into theirs."""
    # eq. 22, fixed-length options, a cross-trained lower actor, the paper's method (rows, residual
    # pursuit head, H in [13, 19]) and the exploration of IMVEDQN's default then (0.05, now 0.02):
    # episode lengths (and so where the stop falls) as when the test was written
    eq22 = dict(round_path_weight=1.0, round_allo_weight=1.0, arrival_penalty=0.0, outcome_reward=0.0,
                end_on_loss=False, option_discount="decision", lower_cross_actor=True)
    cfg = {**FAST, **PAPER_METHOD, **eq22, "e_c": 6, "n_worlds": 3, "overrides": {"max_steps": 150},
           "upper_kwargs": {**TINY["upper_kwargs"], "train_freq": 3, "exploration_final_eps": 0.05}}
    whole, first, saved, parts = _stop_and_resume(tmp_path, 4, **cfg)
    assert (first.env.unwrapped.engine.t > 100).sum() == 2 and saved["window_left"] > 0
    _assert_same_runs(whole, parts, (tmp_path / "whole", tmp_path / "parts"), cfg["e_c"])


def test_a_stop_whose_step_ends_the_run_resumes_to_its_end(tmp_path):
    """Eight worlds end their first episodes in one step; a stop after the first of them leaves
    the others to count, which end the run: the resumed run counts them and stops, as the run
    that never stopped did in that step."""
    cfg = {**FAST, "e_c": 3, "n_worlds": 8}
    whole, first, saved, parts = _stop_and_resume(tmp_path, 1, **cfg)
    assert saved["step_unfinished"] and len(saved["pending"]) >= 2
    _assert_same_runs(whole, parts, (tmp_path / "whole", tmp_path / "parts"), cfg["e_c"])


def test_resume_state_of_another_checkpoint_is_not_read(tmp_path):
    from agents.itm import resume

    sha = resume.write(tmp_path, {"x": np.arange(3)}, {"y": 1})
    arrays, rest = resume.read(tmp_path, sha)
    assert rest == {"y": 1} and np.array_equal(arrays["x"], np.arange(3))
    (tmp_path / "resume.json").write_text('{"y": 2}')
    with pytest.raises(UnsafeModelError, match=r"resume\.json"):
        resume.read(tmp_path, sha)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["resume.json", "resume.npz"]    # no temporary files

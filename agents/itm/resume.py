"""The exact resume of a stopped cross-training (docs/guarantees.md).

A cross-training that stops early (Ctrl-C, ``until_episodes``) stops at the end of an environment
step: the step is finished as SB3 would finish it (:meth:`CrossTrainingCallback.finish_step`), and
the checkpoint written then holds, besides the models and replay buffers, everything else that the
rest of the run depends on:

- the generators: numpy's global one (SB3's exploration and replay sampling), torch's, Python's,
  the upper model's action space's, the lower layer's exploration noise
  (:class:`~agents.itm.cross.LowerCrossTrainer`), every world's and the instance pool's;
- the worlds as they are between two steps, mid-episode included (``SwarmHRLVecEnv.get_state``),
  with the episode counters of ``VecMonitor`` and of the callbacks, the model's last observation
  and episode-info deques, where the step lies in the upper model's ``train_freq`` window, the
  episodes that ended in the same step after the one that stopped the run (counted first on
  resume) and the loggers' values not yet written;
- the decision budget of the first ``learn`` call, so that the exploration schedule
  (``exploration_fraction`` of it) goes on unchanged.

They are written into the checkpoint's folder (:mod:`agents.itm.generations`) as ``resume.npz``
(arrays, read with ``allow_pickle=False``) and ``resume.json`` (the rest), and read back only into
the run that wrote them (their sha256 are in ``state.json``). A resumed run then gives the replay
buffers, models, counters and TensorBoard steps of the run that was never stopped
(``tests/test_resume_exact.py``). Checkpoints written in the middle of a step (every
``checkpoint_every`` episodes, for a crash) carry no such state: resuming from one continues
with fresh draws, as SB3 does.
"""

from __future__ import annotations

import io
import json
import random
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch as th
from stable_baselines3.common.vec_env import VecEnvWrapper, VecMonitor

from agents.common.errors import UnsafeModelError
from agents.deploy.model_files import file_sha256
from swarm_gym.envs.batched import generator_from_state

if TYPE_CHECKING:
    from agents.itm.cross import CrossTrainingCallback, CrossTrainingRun

FILES = ("resume.npz", "resume.json")


# ---- the process's generators ------------------------------------------------------------------
def global_rng_state() -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """numpy's global (legacy) generator, torch's CPU generator and Python's ``random``."""
    np_state = np.random.get_state(legacy=False)  # noqa: NPY002 (SB3 draws from it)
    arrays = {"rng.numpy_key": np.asarray(np_state["state"]["key"], dtype=np.uint32),
              "rng.torch": th.get_rng_state().numpy().copy()}
    version, internal, gauss = random.getstate()
    rest = {"numpy": {"pos": int(np_state["state"]["pos"]), "has_gauss": int(np_state["has_gauss"]),
                      "gauss": float(np_state["gauss"])},
            "python": [version, list(internal), gauss]}
    return arrays, rest


def set_global_rng_state(arrays: dict[str, np.ndarray], rest: dict[str, Any]) -> None:
    key = np.asarray(arrays["rng.numpy_key"])
    if key.shape != (624,) or key.dtype != np.uint32:
        raise ValueError(f"rng.numpy_key: expected uint32 (624,), got {key.dtype} {key.shape}")
    n = rest["numpy"]
    np.random.set_state(("MT19937", key, int(n["pos"]), int(n["has_gauss"]), float(n["gauss"])))  # noqa: NPY002
    th.set_rng_state(th.from_numpy(np.asarray(arrays["rng.torch"], dtype=np.uint8).copy()))
    version, internal, gauss = rest["python"]
    random.setstate((int(version), tuple(int(x) for x in internal), gauss))


def _monitor(env: Any) -> VecMonitor | None:
    while isinstance(env, VecEnvWrapper):
        if isinstance(env, VecMonitor):
            return env
        env = env.venv
    return None


def _episode_info(info: dict[str, Any]) -> dict[str, float]:
    return {k: float(v) for k, v in info.items()}


# ---- capture and restore -----------------------------------------------------------------------
def capture(run: CrossTrainingRun, cb: CrossTrainingCallback) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Everything a stopped cross-training's rest depends on beyond its models and buffers."""
    upper, env, trainer, ens = run.upper, run.env, run.lower_trainer, run.ens_cb
    assert upper is not None and env is not None and trainer is not None and ens is not None
    arrays, rest = global_rng_state()
    env_arrays, env_rest = env.unwrapped.get_state()
    arrays.update({f"env.{k}": v for k, v in env_arrays.items()})
    arrays.update({f"last_obs.{k}": np.asarray(v).copy() for k, v in upper._last_obs.items()})
    monitor = _monitor(env)
    if monitor is not None:
        arrays["monitor.returns"] = np.asarray(monitor.episode_returns, dtype=np.float32)
        arrays["monitor.lengths"] = np.asarray(monitor.episode_lengths, dtype=np.int64)
    arrays["cross.ep_return"] = np.asarray(cb.ep_return(env.num_envs), dtype=np.float64)
    rest.update({
        "env": env_rest,
        "action_space_rng": upper.action_space.np_random.bit_generator.state,
        "lower_noise_rng": trainer.rng.bit_generator.state, "lower_updates": int(trainer.updates),
        "monitor_episodes": int(monitor.episode_count) if monitor is not None else 0,
        "ep_info_buffer": [_episode_info(i) for i in upper.ep_info_buffer],
        "ep_success_buffer": [bool(x) for x in upper.ep_success_buffer],
        "total_timesteps": int(upper._total_timesteps), "window_left": int(cb.window_left),
        "closing": [int(i) for i in ens._closing], "pending": cb.pending, "step_unfinished": cb.step_unfinished,
        "logs": {"upper": _logger_state(upper.logger), "lower": _logger_state(run.lower.logger)},
        "nonfinite_vhat": int(getattr(ens, "nonfinite_vhat", 0)),
    })
    return arrays, rest


def restore(run: CrossTrainingRun, cb: CrossTrainingCallback, arrays: dict[str, np.ndarray],
            rest: dict[str, Any]) -> None:
    """Put a freshly built run (models and buffers loaded) back where :func:`capture` saw it."""
    upper, env, trainer, ens = run.upper, run.env, run.lower_trainer, run.ens_cb
    assert upper is not None and env is not None and trainer is not None and ens is not None
    env.unwrapped.set_state({k[4:]: v for k, v in arrays.items() if k.startswith("env.")}, rest["env"])
    upper._last_obs = {k[9:]: np.array(v) for k, v in arrays.items() if k.startswith("last_obs.")}
    upper._last_original_obs = upper._last_obs
    monitor = _monitor(env)
    if monitor is not None:
        monitor.episode_returns = np.array(arrays["monitor.returns"], dtype=np.float32)
        monitor.episode_lengths = np.array(arrays["monitor.lengths"], dtype=np.int64)
        monitor.episode_count = int(rest["monitor_episodes"])
    upper.ep_info_buffer.extend(rest["ep_info_buffer"])
    upper.ep_success_buffer.extend(rest["ep_success_buffer"])
    upper.action_space._np_random = generator_from_state(rest["action_space_rng"])
    trainer.rng = generator_from_state(rest["lower_noise_rng"])
    trainer.updates = int(rest["lower_updates"])
    ens._closing = [int(i) for i in rest["closing"]]
    if rest["nonfinite_vhat"]:
        ens.nonfinite_vhat = int(rest["nonfinite_vhat"])
    cb.set_ep_return(np.array(arrays["cross.ep_return"], dtype=np.float64))
    cb.window_left = int(rest["window_left"])
    cb.pending = [list(e) for e in rest["pending"]]
    cb.step_unfinished = bool(rest["step_unfinished"])
    upper._total_timesteps = int(rest["total_timesteps"])
    set_global_rng_state(arrays, rest)           # last: loading the models above seeded them


def restore_logs(run: CrossTrainingRun, rest: dict[str, Any]) -> None:
    """The values the two loggers held, not yet written, at the stop (after :meth:`count_pending`:
    the run never stopped wrote them at a later dump)."""
    for logger, entries in ((run.upper.logger, rest["logs"]["upper"]), (run.lower.logger, rest["logs"]["lower"])):
        for key, value, count, excluded in entries:
            logger.name_to_value[key] = value
            if count:
                logger.name_to_count[key] = int(count)
            logger.name_to_excluded[key] = tuple(excluded)


def _logger_state(logger: Any) -> list[list[Any]]:
    """An SB3 logger's values not yet dumped, as [key, number, count, excluded formats] (numbers only)."""
    out = []
    for key, value in logger.name_to_value.items():
        v = value.item() if isinstance(value, np.generic) else value
        if isinstance(v, bool | int | float):
            out.append([key, v, int(logger.name_to_count.get(key, 0)), list(logger.name_to_excluded.get(key, ("",)))])
    return out


# ---- files -------------------------------------------------------------------------------------
def write(cross: Path, arrays: dict[str, np.ndarray], rest: dict[str, Any]) -> dict[str, str]:
    """Write ``resume.npz`` and ``resume.json`` into ``cross``, a checkpoint folder that
    :func:`~agents.itm.generations.write_generation` flushes and renames whole; their sha256 by name."""
    with open(cross / FILES[0], "wb") as fh:
        np.savez(fh, **arrays)
    (cross / FILES[1]).write_text(json.dumps(rest), encoding="utf-8")
    return {name: file_sha256(cross / name) for name in FILES}


def read(cross: Path, expected: dict[str, str]) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The files :func:`write` wrote for this checkpoint (UnsafeModelError if their sha256 differ)."""
    for name in FILES:
        if expected.get(name) is None or file_sha256(cross / name) != expected[name]:
            raise UnsafeModelError(f"{cross / name} is not the one this run wrote (its sha256 is not the one in "
                                   "state.json); it is not read")
    with np.load(io.BytesIO((cross / FILES[0]).read_bytes()), allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files}
    return arrays, json.loads((cross / FILES[1]).read_text())

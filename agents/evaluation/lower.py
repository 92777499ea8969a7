"""Evaluation of the lower layer alone: any lower policy on fixed instances under the greedy
allocator, and the learned policy against straight-line pursuit and its teacher, paired by instance
(the pre-training table of docs/notebook/2026-12-13-lower-pretraining.md)."""

from __future__ import annotations

from typing import Any

import numpy as np

from agents.evaluation.stats import paired_difference
from agents.evaluation.table import markdown_table
from agents.lower.pretrain import as_policy, make_vec_env
from swarm_gym.constants import EVAL_SEED, MAX_INSTANCES
from swarm_gym.policies import LeadPursuit, StraightLinePursuit
from swarm_gym.validation import check_int


def evaluate_lower(policy: Any, scenario: str = "V10", n_instances: int = 100, seed: int = EVAL_SEED,
                   ability_obs: bool = False, per_instance: bool = False, **overrides: Any) -> dict[str, Any]:
    """Run ``policy`` on ``n_instances`` fixed instances (instance b seeded ``seed + b``), one
    episode each, all worlds batched in one engine.

    :return: ``path_reward`` (mean over episodes of the episode's summed eq. 13 over pursuers and
        steps), ``path_reward_step`` (mean eq. 13 per active pursuer-step), ``collisions``,
        ``captures``, ``arrivals`` (per episode), ``win_rate`` and ``steps`` (mean length); with
        ``per_instance`` also ``instance_path_reward`` and ``instance_collisions`` arrays (n,) for
        paired comparisons on the same instances.
    """
    check_int("n_instances", n_instances, maximum=MAX_INSTANCES)
    act = as_policy(policy)
    env = make_vec_env(scenario, n_instances, seed, ability_obs, **overrides)
    obs = env.reset()
    n = n_instances
    running = np.ones(n, dtype=bool)
    ret = np.zeros(n)
    agent_steps = np.zeros(n)
    length = np.zeros(n)
    final: dict[str, np.ndarray] = {k: np.zeros(n) for k in ("collisions", "captures", "arrivals", "win")}
    while running.any():
        active = np.any(obs != 0.0, axis=-1)  # frozen pursuers' rows are zeros
        action = np.asarray(act(obs), dtype=np.float32).reshape(env.num_envs, *env.action_space.shape)
        obs, rewards, dones, infos = env.step(action)
        ret += rewards * running
        agent_steps += active.sum(axis=1) * running
        length += running
        for b in np.nonzero(dones & running)[0]:  # loop over finished worlds, not agents
            info = infos[b]
            final["collisions"][b] = info["collisions"]
            final["captures"][b] = info["captures"]
            final["arrivals"][b] = info["arrivals"]
            final["win"][b] = float(info.get("is_success", False))
        running &= ~dones
    env.close()
    if not np.all(np.isfinite(ret)):
        raise ValueError("evaluation returned a non-finite path reward")
    out: dict[str, Any] = {
        "path_reward": float(ret.mean()),
        "path_reward_std": float(ret.std()),
        "path_reward_step": float(ret.sum() / max(agent_steps.sum(), 1.0)),
        "collisions": float(final["collisions"].mean()),
        "captures": float(final["captures"].mean()),
        "arrivals": float(final["arrivals"].mean()),
        "win_rate": float(final["win"].mean()),
        "steps": float(length.mean()),
    }
    if per_instance:
        out["instance_path_reward"] = ret.copy()
        out["instance_collisions"] = final["collisions"].copy()
    return out


def comparison_table(results: dict[str, dict[str, float]], n_instances: int, scenario: str) -> str:
    """A Markdown table of :func:`evaluate_lower` results, one row per policy."""
    headers = ["policy", "path reward (eq. 13, sum)", "path reward / pursuer-step", "collisions", "captures",
               "arrivals", "win rate"]
    rows = [[name, f"{r['path_reward']:.1f} +- {r['path_reward_std']:.1f}", f"{r['path_reward_step']:.3f}",
             f"{r['collisions']:.2f}", f"{r['captures']:.2f}", f"{r['arrivals']:.2f}", f"{r['win_rate']:.2f}"]
            for name, r in results.items()]
    title = f"Lower policies on {n_instances} fixed {scenario} instances (greedy allocator), per episode:"
    return "\n".join([title, "", *markdown_table(headers, rows)])


def compare_with_pursuit(model: Any, scenario: str = "V10", n_instances: int = 100, seed: int = EVAL_SEED,
                         ability_obs: bool = False, return_results: bool = False,
                         **overrides: Any) -> str | tuple[str, dict[str, Any]]:
    """The table of docs/notebook/2026-12-13-lower-pretraining.md: the learned lower policy against
    straight-line pursuit (and the lead-pursuit teacher of the default warm start) on fixed
    instances, followed by the paired differences (learned minus pursuit, and learned minus the
    teacher, same instances) of the path reward (eq. 13, sum per episode; higher is better) and of
    the collisions per episode (lower is better), each as mean +- standard error with its
    z = mean / se.

    :param return_results: also return the :func:`evaluate_lower` results and the differences
        against pursuit (``"differences"``) and against the teacher (``"differences_teacher"``).
    """
    results = {
        "straight-line pursuit": evaluate_lower(StraightLinePursuit(), scenario, n_instances, seed, ability_obs,
                                                per_instance=True, **overrides),
        "lead pursuit (scripted teacher)": evaluate_lower(LeadPursuit(), scenario, n_instances, seed, ability_obs,
                                                          per_instance=True, **overrides),
        "MADDPG (pre-trained)": evaluate_lower(model, scenario, n_instances, seed, ability_obs, per_instance=True,
                                               **overrides),
    }
    learned = results["MADDPG (pre-trained)"]
    out: dict[str, Any] = {"results": results}
    lines = [comparison_table(results, n_instances, scenario)]
    for key, ref, name in (("differences", "straight-line pursuit", "pursuit"),
                           ("differences_teacher", "lead pursuit (scripted teacher)", "the lead-pursuit teacher")):
        diffs = {k: paired_difference(learned[f"instance_{k}"], results[ref][f"instance_{k}"])
                 for k in ("path_reward", "collisions")}
        out[key] = diffs
        lines += ["", f"Paired difference, MADDPG minus {name} on the same {n_instances} instances (mean +- s.e.):", ""]
        for k, label in (("path_reward", "path reward (sum, higher is better)"),
                         ("collisions", "collisions per episode (lower is better)")):
            m, se = diffs[k]
            lines.append(f"- {label}: {m:+.1f} +- {se:.1f} (z = {m / max(se, 1e-12):+.1f})")
    text = "\n".join(lines)
    if return_results:
        return text, out
    return text

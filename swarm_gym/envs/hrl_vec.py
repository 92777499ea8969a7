"""SwarmHRLVecEnv: the options wrapper (SwarmHRL-v0) for B worlds at once, as an SB3 ``VecEnv``.

B worlds share one batched engine, and each sits at its own point of its own allocation round.
A ``step`` takes one upper decision per world (eqs. 2-4). The worlds whose round that decision
completes run their options together: H lower steps of the embedded lower policy (eq. 22), where
the policy acts on all of them in one call and the other worlds are paused
(:meth:`SwarmEngine.step` with ``worlds=``). H is per world (``env_method("set_interaction_step",
h, indices=...)``). The lower-step hook receives batched transitions. With B = 1 it follows
SwarmHRL-v0 step for step: same seed, same actions, equal observations, rewards and infos
(``tests/test_hrl_vec.py``). As there, the decision whose option reaches T_l is terminal (rule 5
decides the game): ``done`` with ``info["TimeLimit.truncated"] = False``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvObs, VecEnvStepReturn

from swarm_gym import rewards as R
from swarm_gym.envs.alloc import BatchedRounds, alloc_spaces
from swarm_gym.envs.batched import BatchedVecEnv, check_like
from swarm_gym.envs.hrl import call_lower_policy, target_lost
from swarm_gym.envs.lower import LowerCore, validate_box_action
from swarm_gym.observe import alloc_features
from swarm_gym.observe_ext import ThreatContext, check_features, extended_features
from swarm_gym.scenario import ScenarioConfig, resolve
from swarm_gym.validation import check_int

BatchHook = Callable[[dict[str, Any]], None]


class SwarmHRLVecEnv(BatchedVecEnv):
    """SwarmHRL-v0 for ``n_envs`` worlds in one batched engine, with SB3's auto-reset.

    :param n_envs: B.
    :param scenario: preset name or ScenarioConfig.
    :param lower_policy: as SwarmHRL-v0's, called on a batch ``(W, I, D)`` of observations (SB3
        models and the scripted lower policies accept one); default straight-line pursuit.
    :param interaction_step: initial H of every world (default: the scenario's).
    :param lower_step_callback: called after every batched lower step with ``obs``, ``action``,
        ``agent_rewards``, ``next_obs``, ``terminated``, ``truncated``, ``agent_active`` (after the
        step), ``agent_active_before`` (each with a leading axis over the W worlds that stepped) and
        ``worlds`` (their indices).
    :param ability_obs, path_weight, outcome_reward, allo_weight, arrival_penalty, end_on_loss: as
        SwarmHRL-v0's.
    :param features: the upper layer's candidate rows, ``"paper"`` (eqs. 2-3) or ``"extended"``
        (ours, :mod:`swarm_gym.observe_ext`; the previous tasks are the last round's allocation).
    :param seed: world b is seeded with ``seed + b`` at the first reset (DummyVecEnv's convention).
    :param instance_seeds: a pool of instances that every world reset draws from (see
        :class:`~swarm_gym.envs.batched.BatchedVecEnv`); None: fresh random worlds.
    :param overrides: ScenarioConfig fields.
    """

    def __init__(self, n_envs: int = 8, scenario: str | ScenarioConfig | None = "V10", lower_policy: Any = None,
                 interaction_step: int | None = None, lower_step_callback: BatchHook | None = None,
                 ability_obs: bool = False, path_weight: float = R.OptionRewards.path_weight,
                 outcome_reward: float = R.OptionRewards.outcome_reward, seed: int | None = None,
                 instance_seeds: Sequence[int] | None = None, allo_weight: float = R.OptionRewards.allo_weight,
                 arrival_penalty: float = R.OptionRewards.arrival_penalty, end_on_loss: bool = False,
                 features: str = "paper", **overrides: Any) -> None:
        self.config = resolve(scenario, **overrides)
        self.features = check_features(features)
        self.rewards = R.OptionRewards(path_weight, outcome_reward, allo_weight, arrival_penalty)
        self.end_on_loss = bool(end_on_loss)
        if lower_policy is None:
            from swarm_gym.policies import StraightLinePursuit

            lower_policy = StraightLinePursuit()
        self.lower_policy = lower_policy
        self.lower_step_callback = lower_step_callback
        # the allocation is set per option; no refresh in between (H is tracked per world here)
        core = LowerCore(self.config, check_int("n_envs", n_envs), allocator=lambda engine: core.allocation,
                         interaction_step=2**62, ability_obs=ability_obs)
        super().__init__(core, *alloc_spaces(self.config, self.features), seed=seed, instance_seeds=instance_seeds)
        self.prev = np.full((n_envs, self.config.n_pursuers), -1, dtype=np.int64)    # last round's tasks
        h = self.config.interaction_step if interaction_step is None else interaction_step
        self.h = np.full(n_envs, check_int("interaction_step H", h), dtype=np.int64)
        self.rounds = BatchedRounds(self.core.engine)
        self._actions: np.ndarray | None = None

    # --- per-world H and lower policy, through env_method --------------------------------------
    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        idx = list(self._get_indices(indices))
        if method_name == "set_interaction_step":
            h = check_int("interaction_step H", method_args[0] if method_args else method_kwargs["h"])
            self.h[idx] = h
            return [None] * len(idx)
        if method_name == "get_interaction_step":
            return [int(self.h[b]) for b in idx]
        return super().env_method(method_name, *method_args, indices=indices, **method_kwargs)

    def set_lower_policy(self, policy: Any) -> None:
        self.lower_policy = policy

    def action_masks(self) -> np.ndarray:
        """(B, J) bool, the evaders still in play per world (sb3-contrib's convention)."""
        return self.engine.e_active.copy()

    # --- state between two steps (exact resume) ------------------------------------------------
    ROUND_ARRAYS = ("q", "allocation", "order", "n", "k", "value")

    def get_state(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """As :meth:`BatchedVecEnv.get_state`, with every world's allocation round and H."""
        arrays, rest = super().get_state()
        arrays.update({f"rounds.{k}": getattr(self.rounds, k).copy() for k in self.ROUND_ARRAYS})
        arrays["h"] = self.h.copy()
        arrays["prev"] = self.prev.copy()
        return arrays, rest

    def set_state(self, arrays: dict[str, np.ndarray], rest: dict[str, Any]) -> None:
        super().set_state(arrays, rest)
        for k in self.ROUND_ARRAYS:
            check_like(f"rounds.{k}", arrays[f"rounds.{k}"], getattr(self.rounds, k))
            setattr(self.rounds, k, np.array(arrays[f"rounds.{k}"]))
        check_like("h", arrays["h"], self.h)
        self.h = np.array(arrays["h"])
        if "prev" in arrays:                    # states written before the extended rows have none
            check_like("prev", arrays["prev"], self.prev)
            self.prev = np.array(arrays["prev"])
        self._actions = None

    # --- reset and step -----------------------------------------------------------------------
    def _observe(self) -> dict[str, np.ndarray]:
        rnd = self.rounds
        if self.features == "extended":
            # decisions take no time: every world's engine is at its round's starting state
            seen = np.where(rnd.allocation.any(axis=2), rnd.vectors(np.arange(self.num_envs)), self.prev)
            feats, mask = extended_features(self.engine, rnd.pursuer, rnd.allocation, seen, self.prev, rnd.q,
                                            ctx=ThreatContext(self.engine, q=rnd.q))
        else:
            feats, mask = alloc_features(self.engine, rnd.pursuer, rnd.allocation, rnd.q)
        return {"candidates": feats, "action_mask": mask}

    def _reset_worlds(self, worlds: np.ndarray) -> None:
        self._draw_instances(worlds)
        self.core.reset(worlds)
        self.core.allocation[worlds] = -1
        self.prev[worlds] = -1
        self.rounds.start(worlds)

    def reset(self) -> VecEnvObs:
        self._seed_worlds()
        self._reset_worlds(np.arange(self.num_envs))
        self.reset_infos = self._infos()
        return self._observe()

    def _infos(self) -> list[dict[str, Any]]:
        eng, rnd = self.engine, self.rounds
        pursuer = rnd.pursuer.tolist()
        value, left = rnd.value.tolist(), (rnd.n - rnd.k).tolist()
        captures, arrivals = eng.e_captured.sum(axis=1).tolist(), eng.e_arrived.sum(axis=1).tolist()
        collisions, outcome, t, h = eng.collisions.tolist(), eng.outcome.tolist(), eng.t.tolist(), self.h.tolist()
        allocation = rnd.allocation.copy()
        return [{"effectiveness": value[b], "allocation": allocation[b], "pursuer": pursuer[b],
                 "decisions_left": left[b], "interaction_step": h[b], "captures": captures[b],
                 "arrivals": arrivals[b], "collisions": collisions[b], "outcome": outcome[b], "t": t[b]}
                for b in range(self.num_envs)]

    def step_async(self, actions: np.ndarray) -> None:
        a = np.asarray(actions)
        if a.shape != (self.num_envs,) or not (np.issubdtype(a.dtype, np.integer) or
                                               (np.issubdtype(a.dtype, np.floating) and np.all(a == np.round(a)))):
            raise ValueError(f"actions must be {self.num_envs} integer evader indices, got {a.dtype} {a.shape}")
        a = a.astype(np.int64)
        n_j = self.config.n_evaders
        bad = np.flatnonzero((a < 0) | (a >= n_j))
        if bad.size:
            raise ValueError(f"action {a[bad[0]]} of world {bad[0]} is out of range for Discrete({n_j})")
        masked = np.flatnonzero(~self.engine.e_active[np.arange(self.num_envs), a])
        if masked.size:
            b = masked[0]
            raise ValueError(f"action {a[b]} of world {b} selects an evader that is no longer in play "
                             f"(action_mask[{a[b]}] == 0)")
        self._actions = a

    def run_options(self, worlds: np.ndarray) -> tuple[np.ndarray, ...]:
        """Run the lower policy for up to H[b] steps in the worlds of the bool mask, together.

        With ``end_on_loss`` a world's option also ends after the step in which one of its
        allocated evaders left play (captured or arrived).

        :return: (path reward sum, captures, arrivals, steps run, terminated, truncated), (B,) each.
        """
        core, b_all = self.core, self.num_envs
        path, captures, steps = np.zeros(b_all), np.zeros(b_all, dtype=np.int64), np.zeros(b_all, dtype=np.int64)
        arrivals = np.zeros(b_all, dtype=np.int64)
        terminated, truncated = np.zeros(b_all, dtype=bool), np.zeros(b_all, dtype=bool)
        running = worlds.copy()
        obs = core.observe()
        n_i = self.config.n_pursuers
        while running.any():
            idx = np.flatnonzero(running)
            sub = validate_box_action(call_lower_policy(self.lower_policy, obs[idx]), (len(idx), n_i, 2),
                                      "lower policy action")
            action = np.zeros((b_all, n_i, 2))
            action[idx] = sub
            r, events, active_before = core.step(action, worlds=running)
            next_obs = core.observe()
            steps[idx] += 1
            path[idx] += r[idx].sum(axis=1)
            captures[idx] += events.new_captures[idx].sum(axis=1)
            arrivals[idx] += events.new_arrivals[idx].sum(axis=1)
            terminated[idx], truncated[idx] = events.terminated[idx], events.truncated[idx]
            if self.lower_step_callback is not None:
                self.lower_step_callback({"obs": obs[idx], "action": sub.astype(np.float32),
                                          "agent_rewards": r[idx], "next_obs": next_obs[idx],
                                          "terminated": terminated[idx], "truncated": truncated[idx],
                                          "agent_active": core.engine.p_active[idx],
                                          "agent_active_before": active_before[idx], "worlds": idx})
            obs = next_obs
            running &= (steps < self.h) & ~terminated & ~truncated
            if self.end_on_loss:
                running &= ~target_lost(core.engine, core.allocation)
        return path, captures, arrivals, steps, terminated, truncated

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        a, self._actions = self._actions, None
        rnd, b_all = self.rounds, self.num_envs
        r_local, r_allo, last = rnd.assign(a, np.ones(b_all, dtype=bool))
        reward = self.rewards.decision(r_allo)
        info_extra: dict[int, dict[str, Any]] = {}
        terminated, truncated = np.zeros(b_all, dtype=bool), np.zeros(b_all, dtype=bool)
        if last.any():
            opt = np.flatnonzero(last)
            self.core.allocation[opt] = rnd.vectors(opt)
            self.prev[opt] = self.core.allocation[opt]
            path, captures, arrivals, steps, terminated, truncated = self.run_options(last)
            reward = np.where(last, self.rewards.option(steps, r_allo, path, captures, arrivals), reward)
            rnd.start(opt)
            # rounds with no pursuer left to allocate: the lower world runs on until the end
            extra = last & ~(terminated | truncated) & (rnd.n == 0)
            while extra.any():
                e_path, e_capt, e_arr, e_steps, e_term, e_trunc = self.run_options(extra)
                reward = np.where(extra, reward + self.rewards.tail(e_path, e_capt, e_arr), reward)
                steps = steps + e_steps
                terminated, truncated = np.where(extra, e_term, terminated), np.where(extra, e_trunc, truncated)
                rnd.start(np.flatnonzero(extra))
                extra &= ~(terminated | truncated) & (rnd.n == 0)
            for b in opt.tolist():
                info_extra[b] = {"option_steps": int(steps[b]), "round_path_reward": float(path[b]),
                                 "round_captures": int(captures[b]), "round_r_allo": float(r_allo[b])}
        dones = terminated | truncated
        obs = self._observe()
        infos = self._infos()
        r_local_list, time_limit = r_local.tolist(), (truncated & ~terminated).tolist()
        for b in range(b_all):     # "TimeLimit.truncated" on every step, as SB3's DummyVecEnv gives it
            infos[b].update(info_extra.get(b, {"option_steps": 0}), r_allo_local=r_local_list[b])
            infos[b]["TimeLimit.truncated"] = time_limit[b]
        finished = np.flatnonzero(dones)
        if finished.size:
            won = self.engine.outcome[finished] == 1
            reward[finished] += self.rewards.outcome(won)
            for k, b in enumerate(finished.tolist()):
                infos[b]["is_success"] = bool(won[k])
                infos[b]["terminal_observation"] = {key: value[b].copy() for key, value in obs.items()}
            self._reset_worlds(finished)
            obs = self._observe()
        return obs, reward.astype(np.float32), dones, infos

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None] * self.num_envs

"""SwarmHRL-v0: the options wrapper joining the two layers (paper Sec. IV-C, eq. 22, Algorithm 1).

The agent is the upper layer: each step allocates the current active pursuer, as in
SwarmAlloc-v0. Once every active pursuer of the round is allocated, the embedded lower policy
plans paths for H lower steps (the option), then a new round starts from the state reached.

Rewards: an earlier decision of a round gets its static part ``w1 * r_allo,1`` (eq. 44); the
round's last decision gets eq. 22, ``H * r_allo + sum_{1..H} r_path + r_capt``, with r_allo that
decision's static reward (eq. 4, including the global part), r_path the team path reward summed
over the pursuers and r_capt the captures during the option. ``info["option_steps"]`` says how
many lower steps the decision ran (fewer than H when the episode ended), for SMDP discounting.

Episode end: the decision whose option reaches the end of the game (rules 4-5) is terminal; a game
still open at the time limit T_l is decided there by rule 5, so that decision is terminal too
(``terminated=True``, ``truncated=False``, ``info["outcome"]`` the rule-5 outcome).

H is read from the env at the start of every option; ``set_interaction_step(H)`` changes it and
is reachable through ``VecEnv.env_method`` (unlike ``set_attr``, which stops at the outermost
wrapper).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from swarm_gym import rewards as R
from swarm_gym.envs.alloc import AllocationEnv, AllocationRound, validate_discrete_action
from swarm_gym.envs.lower import LowerCore, validate_box_action
from swarm_gym.scenario import ScenarioConfig, resolve

LowerPolicy = Callable[[np.ndarray], np.ndarray]
LowerHook = Callable[[dict[str, Any]], None]


def target_lost(engine: Any, allocation: np.ndarray) -> np.ndarray:
    """(B,) bool: an active pursuer of the world is allocated to an evader no longer in play."""
    alloc = np.asarray(allocation)
    live = np.take_along_axis(engine.e_active, np.maximum(alloc, 0), axis=1)
    return ((alloc >= 0) & ~live & engine.p_active).any(axis=1)


def call_lower_policy(policy: Any, obs: np.ndarray) -> np.ndarray:
    """Actions of a lower policy: an object with SB3's ``predict`` or a callable ``obs -> action``."""
    if hasattr(policy, "predict"):
        action, _ = policy.predict(obs, deterministic=True)
        return np.asarray(action)
    return np.asarray(policy(obs))


class SwarmHRLEnv(AllocationEnv):
    """Upper-layer allocation with an embedded lower policy run for H steps per round
    (``gym.make("SwarmHRL-v0")``).

    ## Description
    The options wrapper of Sec. IV-C: the agent is the upper layer. Each step allocates the
    current active pursuer, as in SwarmAlloc-v0; once the round is complete the embedded lower
    policy plans paths for H lower steps (the option), then a new round starts from the state
    reached. H is read at the start of every option (``set_interaction_step``, eq. 21's hook).

    ## Action Space
    ``Discrete(J)``, as SwarmAlloc-v0 (masked or out-of-range actions raise ``ValueError``).

    ## Observation Space
    SwarmAlloc-v0's: ``Dict(candidates=Box(-10, 10, (J, F), float32), action_mask=MultiBinary(J))``,
    F = 19 (``features="paper"``) or 28 (``"extended"``).

    ## Rewards
    An earlier decision of a round: ``w1 * r_allo,1`` (eq. 44). The round's last decision: eq. 22,
    ``H r_allo + path_weight * sum r_path + r_capt``, plus ``+-outcome_reward`` on the episode's
    last decision; the weights below default to the paper's eq. 22.

    ## Starting State
    A random instance; the first round starts at t = 0.

    ## Episode End
    The decision whose option reaches the end of the game (rules 4-5) is terminal, the one whose
    option reaches T_l included (rule 5 decides the game there); ``truncated`` is always False.
    That decision's ``info`` has ``outcome`` and ``is_success``.

    ## Info
    ``effectiveness``, ``allocation``, ``pursuer``, ``decisions_left``, ``option_steps`` (lower
    steps run by this decision, for SMDP discounting) and, on a round's last decision,
    ``round_path_reward``, ``round_captures``, ``round_r_allo`` (docs/interfaces.md).

    ## Arguments
    :param scenario: preset name or ScenarioConfig.
    :param lower_policy: callable ``obs (I, 16) -> action (I, 2)`` or an SB3 model; default
        straight-line pursuit of the allocated evader.
    :param interaction_step: initial H (default: the scenario's).
    :param lower_step_callback: called after every lower step with a dict (``obs``, ``action``,
        ``agent_rewards``, ``next_obs``, ``terminated``, ``truncated``, ``info``): the hook for
        cross-training the lower layer (Algorithm 1 lines 15-17).
    :param ability_obs: lower observations with rho_c and v_max appended.
    :param render_mode: ``"rgb_array"`` or ``"human"``.
    :param path_weight, outcome_reward, allo_weight, arrival_penalty: the reward's weights,
        :class:`~swarm_gym.rewards.OptionRewards` (defaults: the paper's eq. 22; the others are ours,
        with their reasons there).
    :param end_on_loss: an option also ends after the step in which an allocated evader left play,
        so the upper layer re-allocates (the evaluation's ``refresh_on_loss``; ours).
    :param features: the upper layer's candidate rows, ``"paper"`` (eqs. 2-3) or ``"extended"``
        (ours, :mod:`swarm_gym.observe_ext`; the previous tasks are the last round's allocation).
    :param overrides: ScenarioConfig fields.

    ## Version History
    * v0: the first version; ``outcome_reward``, ``allo_weight``, ``arrival_penalty``,
      ``end_on_loss`` and ``features="extended"`` added, each off by default (the paper's eq. 22 and rows).
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 8}

    def __init__(self, scenario: str | ScenarioConfig | None = "V10", lower_policy: Any = None,
                 interaction_step: int | None = None, lower_step_callback: LowerHook | None = None,
                 ability_obs: bool = False, render_mode: str | None = None,
                 path_weight: float = R.OptionRewards.path_weight,
                 outcome_reward: float = R.OptionRewards.outcome_reward,
                 allo_weight: float = R.OptionRewards.allo_weight,
                 arrival_penalty: float = R.OptionRewards.arrival_penalty, end_on_loss: bool = False,
                 features: str = "paper", **overrides: Any) -> None:
        self.config = resolve(scenario, **overrides)
        self.rewards = R.OptionRewards(path_weight, outcome_reward, allo_weight, arrival_penalty)
        self.end_on_loss = bool(end_on_loss)
        self._init_allocation(self.config, render_mode, features)
        if lower_policy is None:
            from swarm_gym.policies import StraightLinePursuit

            lower_policy = StraightLinePursuit()
        self.lower_policy = lower_policy
        self.lower_step_callback = lower_step_callback
        self._alloc = np.full((1, self.config.n_pursuers), -1, dtype=np.int64)
        self.core = LowerCore(self.config, 1, allocator=lambda _engine: self._alloc,
                              interaction_step=interaction_step, ability_obs=ability_obs)
        self._done = True
        self.frames: list[np.ndarray] | None = None

    @property
    def engine(self):  # noqa: ANN201
        return self.core.engine

    def set_interaction_step(self, h: int) -> None:
        """Set H for the options that start from now on."""
        self.core.set_interaction_step(h)

    def get_interaction_step(self) -> int:
        return self.core.interaction_step

    def set_lower_policy(self, policy: Any) -> None:
        self.lower_policy = policy

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        self._seed_world(seed)
        self._alloc[:] = -1
        self.core.reset()
        self.round = AllocationRound(self.engine, self.features)
        self._done = False
        return self.round.observation(), self._info()

    def _info(self) -> dict[str, Any]:
        eng = self.engine
        return {
            **self._round_info(),
            "decisions_left": len(self.round.order) - self.round.k,
            "interaction_step": self.core.interaction_step,
            "captures": int(eng.e_captured[0].sum()),
            "arrivals": int(eng.e_arrived[0].sum()),
            "collisions": int(eng.collisions[0]),
            "outcome": int(eng.outcome[0]),
            "t": int(eng.t[0]),
        }

    def run_option(self, h: int) -> tuple[float, int, int, bool, bool]:
        """Run the lower policy for up to h steps with the current allocation.

        With ``end_on_loss`` the option also ends after the step in which an allocated evader left
        play (captured or arrived).

        :return: (sum of team path rewards, captures, arrivals, steps run, terminated, truncated).
        """
        core = self.core
        path_sum, captures, arrivals, steps = 0.0, 0, 0, 0
        terminated = truncated = False
        obs = core.observe()[0]
        for _ in range(h):
            action = validate_box_action(call_lower_policy(self.lower_policy, obs), (self.config.n_pursuers, 2),
                                         "lower policy action")
            r, events, _ = core.step(action[None])
            next_obs = core.observe()[0]
            steps += 1
            path_sum += float(r[0].sum())
            captures += int(events.new_captures[0].sum())
            arrivals += int(events.new_arrivals[0].sum())
            terminated, truncated = bool(events.terminated[0]), bool(events.truncated[0])
            if self.lower_step_callback is not None:
                self.lower_step_callback({"obs": obs, "action": action.astype(np.float32),
                                          "agent_rewards": r[0].copy(), "next_obs": next_obs,
                                          "terminated": terminated, "truncated": truncated,
                                          "agent_active": core.engine.p_active[0].copy()})
            if self.frames is not None:
                from swarm_gym import render

                self.frames.append(render.render_frame(self.engine, world=0, allocation=self._alloc[0]))
            obs = next_obs
            if terminated or truncated or self.end_on_loss and target_lost(core.engine, core.allocation)[0]:
                break
        return path_sum, captures, arrivals, steps, terminated, truncated

    def step(self, action: Any):
        if self._done or self.round is None:
            raise RuntimeError("step() called on a finished episode; call reset() first")
        j = validate_discrete_action(action, self.round.mask())
        r_local, r_allo, last = self.round.assign(j)
        if not last:
            info = self._info()
            info.update(option_steps=0, r_allo_local=r_local)
            return self.round.observation(), float(self.rewards.decision(r_allo)), False, False, info
        # the round is complete: run the option (eq. 22)
        h = self.core.interaction_step
        self._alloc[0] = self.round.vector()
        self.core.allocation[0] = self._alloc[0]
        self.round.prev = self._alloc.copy()                   # the next round's previous tasks
        path_sum, captures, arrivals, steps, terminated, truncated = self.run_option(h)
        reward = float(self.rewards.option(steps, r_allo, path_sum, captures, arrivals))
        option_info = {"option_steps": steps, "round_path_reward": path_sum, "round_captures": captures,
                       "round_r_allo": r_allo, "r_allo_local": r_local}
        # rounds with no pursuer left to allocate: the lower world runs on until the end
        self.round.start()
        while not (terminated or truncated) and self.round.done:
            extra = self.run_option(h)
            reward += float(self.rewards.tail(extra[0], extra[1], extra[2]))
            option_info["option_steps"] += extra[3]
            terminated, truncated = extra[4], extra[5]
            self.round.start()
        self._done = terminated or truncated
        info = self._info()
        info.update(option_info)
        if self._done:
            info["is_success"] = bool(self.engine.outcome[0] == 1)
            reward += float(self.rewards.outcome(info["is_success"]))
        return self.round.observation(), reward, terminated, truncated, info

    def _render_allocation(self) -> np.ndarray | None:
        return self._alloc[0]

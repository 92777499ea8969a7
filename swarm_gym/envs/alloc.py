"""SwarmAlloc-v0: the upper layer's allocation MDP (paper Sec. IV-A, eqs. 2-4, 41-45).

One episode is one allocation round on a random instance: each step allocates the current
active pursuer (in index order) to one active evader. The observation has one feature row per
candidate evader (``swarm_gym.observe.ALLOC_FEATURES``) and an action mask; a Q-network scoring
each row with shared weights therefore serves every swarm size.

Reward: ``w1 * r_allo,1`` (eq. 44) at every decision, plus ``(1 - w1) * r_allo,2`` (eq. 45) at the
round's last decision, so that the round's return is the static reward of eq. 4 summed over it.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from swarm_gym import rewards as R
from swarm_gym.engine import SwarmEngine
from swarm_gym.observe import alloc_features, capture_matrix
from swarm_gym.observe_ext import ThreatContext, check_features, extended_features, feature_dim
from swarm_gym.scenario import ScenarioConfig, resolve
from swarm_gym.validation import check_int

OBS_BOUND = 10.0


def alloc_spaces(config: ScenarioConfig, features: str = "paper") -> tuple[spaces.Dict, spaces.Discrete]:
    """The allocation envs' spaces: candidate rows of the named set (:mod:`swarm_gym.observe_ext`)."""
    obs = spaces.Dict({
        "candidates": spaces.Box(-OBS_BOUND, OBS_BOUND, shape=(config.n_evaders, feature_dim(features)),
                                 dtype=np.float32),
        "action_mask": spaces.MultiBinary(config.n_evaders),
    })
    return obs, spaces.Discrete(config.n_evaders)


def validate_discrete_action(action: Any, mask: np.ndarray) -> int:
    """An int action within range whose evader is still in play, else ValueError."""
    a = np.asarray(action)
    if a.size != 1 or not np.issubdtype(a.dtype, np.integer) and not (np.issubdtype(a.dtype, np.floating)
                                                                     and float(a.reshape(-1)[0]).is_integer()):
        raise ValueError(f"action must be a single integer evader index, got {action!r}")
    j = int(a.reshape(-1)[0])
    if not 0 <= j < mask.shape[0]:
        raise ValueError(f"action {j} is out of range for Discrete({mask.shape[0]})")
    if not mask[j]:
        raise ValueError(f"action {j} selects an evader that is no longer in play (action_mask[{j}] == 0)")
    return j


class BatchedRounds:
    """Sequential allocation rounds of the active pursuers, one per world (eqs. 2-4, 44-45).

    World b allocates its active pursuers in index order, ``order[b, :n[b]]``, decision ``k[b]``
    of them being next. :class:`AllocationRound` is its one-world view.
    """

    def __init__(self, engine: SwarmEngine) -> None:
        self.engine = engine
        eng = engine
        b, i, j = eng.n_worlds, eng.n_pursuers, eng.n_evaders
        self.q = np.zeros((b, i, j))
        self.allocation = np.zeros((b, i, j), dtype=bool)
        self.order = np.zeros((b, i), dtype=np.int64)
        self.n = np.zeros(b, dtype=np.int64)
        self.k = np.zeros(b, dtype=np.int64)
        self.value = np.zeros(b)

    def start(self, worlds: np.ndarray) -> None:
        """New rounds in the given worlds (indices) from their current state."""
        if len(worlds) == 0:
            return
        eng = self.engine
        self.q[worlds] = capture_matrix(eng)[worlds]                     # eq. 41
        self.allocation[worlds] = False
        active = eng.p_active[worlds]
        self.order[worlds] = np.argsort(~active, axis=1, kind="stable")  # active pursuers first, in order
        self.n[worlds] = active.sum(axis=1)
        self.k[worlds] = 0
        self.value[worlds] = 0.0

    @property
    def pursuer(self) -> np.ndarray:
        """(B,) the pursuer each world allocates next (its last one once the round is done; 0 if none)."""
        pos = np.clip(np.minimum(self.k, self.n - 1), 0, None)
        return np.where(self.n > 0, self.order[np.arange(len(self.n)), pos], 0)

    def assign(self, j: np.ndarray, worlds: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Allocate each world's current pursuer to evader ``j[b]`` where ``worlds``.

        :return: (r_allo,1 (eq. 44), r_allo (eq. 4 on a round's last decision, w1 r_allo,1 before),
            last decision of the round) per world, (B,) each; zeros elsewhere.
        """
        eng = self.engine
        idx = np.flatnonzero(worlds)
        self.allocation[idx, self.pursuer[idx], j[idx]] = True
        before = self.value.copy()
        value = R.effectiveness(self.q, self.allocation, eng.e_vmax)             # eq. 43
        self.value = np.where(worlds, value, self.value)
        r_local = np.where(worlds, R.local_allocation_reward(self.value, before), 0.0)
        self.k += worlds
        last = worlds & (self.k >= self.n)
        w1 = eng.config.w1
        r_global = R.global_allocation_reward(self.value, eng.n_pursuers)        # eq. 45
        r_allo = np.where(last, R.static_allocation_reward(r_local, r_global, w1), w1 * r_local)
        return r_local, r_allo, last

    def vectors(self, worlds: np.ndarray) -> np.ndarray:
        """The allocations of the given worlds as one evader index per pursuer, (W, I), -1 where none."""
        a = self.allocation[worlds]
        return np.where(a.any(axis=2), np.argmax(a, axis=2), -1)


class AllocationRound:
    """The allocation round of world 0 of an engine (eqs. 2-4, 44-45): :class:`BatchedRounds` for
    one world, with Python scalars."""

    def __init__(self, engine: SwarmEngine, features: str = "paper", prev: np.ndarray | None = None) -> None:
        self.engine = engine
        self.features = check_features(features)
        self.prev = np.full((1, engine.n_pursuers), -1, dtype=np.int64) if prev is None else (
            np.asarray(prev, dtype=np.int64).reshape(1, engine.n_pursuers))
        self._rounds = BatchedRounds(engine)
        self.start()

    def start(self) -> None:
        self._rounds.start(np.zeros(1, dtype=np.int64))
        self._ctx = ThreatContext(self.engine, q=self.q) if self.features == "extended" else None

    @property
    def q(self) -> np.ndarray:
        return self._rounds.q

    @property
    def allocation(self) -> np.ndarray:
        """(1, I, J) bool, the allocation so far."""
        return self._rounds.allocation

    @property
    def order(self) -> np.ndarray:
        """The active pursuers of the round, in the order they are allocated."""
        return self._rounds.order[0, :self._rounds.n[0]]

    @property
    def k(self) -> int:
        return int(self._rounds.k[0])

    @property
    def value(self) -> float:
        """Eq. 43 of the allocation so far."""
        return float(self._rounds.value[0])

    @property
    def done(self) -> bool:
        return self.k >= len(self.order)

    @property
    def pursuer(self) -> int:
        return int(self._rounds.pursuer[0])

    def observation(self) -> dict[str, np.ndarray]:
        pursuer = np.array([self.pursuer])
        if self._ctx is not None:
            chosen = self.vector()[None]
            seen = np.where(self.allocation.any(axis=2), chosen, self.prev)
            feats, mask = extended_features(self.engine, pursuer, self.allocation, seen, self.prev, self.q,
                                            ctx=self._ctx)
        else:
            feats, mask = alloc_features(self.engine, pursuer, self.allocation, self.q)
        return {"candidates": feats[0], "action_mask": mask[0]}

    def mask(self) -> np.ndarray:
        return self.engine.e_active[0].copy()

    def assign(self, j: int) -> tuple[float, float, bool]:
        """Allocate the current pursuer to evader j: (r_allo,1 (eq. 44), r_allo (eq. 4), last)."""
        r_local, r_allo, last = self._rounds.assign(np.array([j]), np.ones(1, dtype=bool))
        return float(r_local[0]), float(r_allo[0]), bool(last[0])

    def vector(self) -> np.ndarray:
        """The allocation as one evader index per pursuer (I,), -1 where unallocated."""
        return self._rounds.vectors(np.zeros(1, dtype=np.int64))[0]


class AllocationEnv(gym.Env):
    """What the two allocation envs share: one world, an :class:`AllocationRound` over it, the
    allocation spaces, the action mask, the render modes and the reset preamble.

    Subclasses set ``self.engine`` (or a property of that name), call :meth:`_init_allocation`
    in ``__init__`` and :meth:`_seed_world` first in ``reset``, and say which allocation to draw
    with :meth:`_render_allocation`.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 4}

    def _init_allocation(self, config: ScenarioConfig, render_mode: str | None, features: str = "paper") -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.render_mode = render_mode
        self.features = check_features(features)
        self.observation_space, self.action_space = alloc_spaces(config, self.features)
        self.round: AllocationRound | None = None

    def _seed_world(self, seed: int | None) -> None:
        """Gymnasium's seeding, and the world drawn from the env's generator."""
        super().reset(seed=seed)
        self.engine.rngs = [self.np_random]

    def _round_info(self) -> dict[str, Any]:
        rnd = self.round
        return {"effectiveness": rnd.value, "allocation": rnd.allocation[0].copy(), "pursuer": rnd.pursuer}

    def action_masks(self) -> np.ndarray:
        """Valid actions (sb3-contrib's convention), bool (J,)."""
        if self.round is None:
            raise RuntimeError("call reset() first")
        return self.round.mask()

    def _render_allocation(self) -> np.ndarray | None:
        """The allocation (I,) drawn on the frame, -1 where none (None: no allocation yet)."""
        raise NotImplementedError

    def render(self):
        from swarm_gym import render

        alloc = self._render_allocation()
        if self.render_mode == "rgb_array":
            return render.render_frame(self.engine, world=0, allocation=alloc)
        if self.render_mode == "human":
            render.render_human(self.engine, world=0, allocation=alloc)
        return None


class SwarmAllocEnv(AllocationEnv):
    """Upper-layer target allocation on random instances (``gym.make("SwarmAlloc-v0")``).

    ## Description
    I pursuers defend a target point against J faster evaders among moving obstacles (Sec. II).
    This env is the upper layer's MDP of Sec. IV-A: one allocation round, in which the active
    pursuers are allocated in index order, one evader each. The world does not move during the
    round; :class:`~swarm_gym.envs.hrl.SwarmHRLEnv` joins rounds and the lower layer's motion.

    ## Action Space
    ``Discrete(J)``: the evader for the current pursuer. Masked actions (evaders out of play) and
    out-of-range ones raise ``ValueError``; :meth:`action_masks` gives the mask (sb3-contrib).

    ## Observation Space
    ``Dict(candidates=Box(-10, 10, (J, F), float32), action_mask=MultiBinary(J))``: one row per
    candidate evader j for the pursuer being allocated. ``features="paper"``: F = 19, eqs. 2-3
    (:data:`swarm_gym.observe.ALLOC_FEATURES`); ``features="extended"``: F = 28, those plus the
    stimulus, crowding, response, previous task, time to the target, clock and score
    (:data:`swarm_gym.observe_ext.EXTENDED_FEATURES`). Rows of evaders out of play are zeros. The
    shape of a row does not depend on (I, J), so one Q-network serves every swarm size.

    ## Rewards
    ``w1 * r_allo,1`` (eq. 44) at every decision, plus ``(1 - w1) * r_allo,2`` (eq. 45) at the
    round's last one, so that the round's return is eq. 4's static reward.

    ## Starting State
    A random instance (:meth:`~swarm_gym.engine.SwarmEngine.reset`): pursuers in a band near the
    target, evaders in a band across the arena, obstacles on their schedules. With
    ``random_start`` > 0 the world is first advanced a random number of steps under greedy pursuit.

    ## Episode End
    The round ends (``terminated=True``) when every active pursuer is allocated; ``truncated`` is
    always False.

    ## Info
    ``effectiveness`` (eq. 43 of the allocation so far), ``allocation (I, J) bool``, ``pursuer``
    (the next one to allocate) and, after a step, ``r_allo_local`` (eq. 44).

    ## Arguments
    :param scenario: preset name (``"V10"`` .. ``"V35"``, ``"-O8"``, ``"-paper"``) or ScenarioConfig.
    :param random_start: before each round, advance the world by a uniformly random number of
        steps in [0, random_start] under greedy pursuit (ours). At t = 0 the two sides stand ~30 m
        apart, every q_ij is small and eq. 43 is nearly additive, so rounds drawn only there teach
        little about the mid-game allocations that the options wrapper asks for.
    :param render_mode: ``"rgb_array"`` or ``"human"``.
    :param features: candidate rows, ``"paper"`` (eqs. 2-3) or ``"extended"`` (ours,
        :mod:`swarm_gym.observe_ext`; the previous tasks are those of the greedy pursuit that
        advanced the world, none at t = 0).
    :param overrides: ScenarioConfig fields.

    ## Version History
    * v0: the first version; ``features="extended"`` added beside the paper's rows
      (docs/notebook/2026-12-21-extended-rows.md).
    """

    def __init__(self, scenario: str | ScenarioConfig | None = "V10", random_start: int = 0,
                 render_mode: str | None = None, features: str = "paper", **overrides: Any) -> None:
        self.config = resolve(scenario, **overrides)
        self.random_start = check_int("random_start", random_start, minimum=0)
        self._init_allocation(self.config, render_mode, features)
        self.engine = SwarmEngine(self.config, 1)
        self._prev: np.ndarray | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        self._seed_world(seed)
        self.engine.reset()
        self._prev = None
        if self.random_start:
            self._advance(int(self.np_random.integers(0, self.random_start + 1)))
        self.round = AllocationRound(self.engine, self.features, self._prev)
        return self.round.observation(), self._info()

    def _advance(self, steps: int) -> None:
        """Play greedy pursuit for up to ``steps`` steps, stopping early so that the round starts
        with the outcome still open."""
        from swarm_gym.policies import GreedyPursuit

        policy = GreedyPursuit()
        for _ in range(steps):
            saved = self.engine.state_dict()
            vel = policy(self.engine)
            saved_prev, self._prev = self._prev, policy.allocation.copy()
            self.engine.step(vel)
            if self.engine.outcome[0] != 0:
                for key, value in saved.items():
                    setattr(self.engine, key, value)
                self._prev = saved_prev
                break

    def _info(self) -> dict[str, Any]:
        return self._round_info()

    def step(self, action: Any):
        if self.round is None or self.round.done:
            raise RuntimeError("step() called on a finished episode; call reset() first")
        j = validate_discrete_action(action, self.round.mask())
        r_local, r, last = self.round.assign(j)
        info = self._info()
        info["r_allo_local"] = r_local
        if self.render_mode == "human":
            self.render()
        return self.round.observation(), float(r), last, False, info

    def _render_allocation(self) -> np.ndarray | None:
        return self.round.vector() if self.round is not None else None

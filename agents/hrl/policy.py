"""The two layers of UQ-HRL run together for evaluation and deployment (paper Sec. IV, Fig. 1).

:class:`HierarchicalPolicy` joins an upper (allocation) policy and a lower (path-planning) policy
on a batched :class:`~swarm_gym.engine.SwarmEngine`: allocate every active pursuer, plan paths for
H steps with that allocation, re-allocate, and so on until the episode ends. H is fixed or comes
from the ensemble through the adaptive truncation of eq. 21 (``h_fn``).

- Upper: anything with SB3's ``predict`` on SwarmAlloc-v0's Dict observation
  (``candidates`` (n, J, 19), ``action_mask`` (n, J)), e.g. an ``IMVEDQN`` model or its policy,
  or a callable allocator ``engine -> (B, I) int`` such as
  :func:`swarm_gym.policies.greedy_allocation`. The allocation is sequential, pursuer by pursuer
  in index order (eqs. 2-4, as in SwarmAlloc-v0), and batched over worlds: one ``predict`` call
  per pursuer index for all the worlds that need a decision, never one per world.
- Lower: anything with SB3's ``predict`` on SwarmPath-v0 observations (n, I, 16) (or (n, I, 18)
  with ability features), e.g. a ``MADDPG`` model, or a callable ``obs -> action``
  (:class:`swarm_gym.policies.StraightLinePursuit`). One call per step for all worlds.

Nothing here depends on the swarm size the models were trained on: observations are built for
the engine's (I, J), and whether a model accepts them is the model's business (the size-free
Q-network and the shared actors do).

Models trained here (an ``IMVEDQN`` or its ``SwarmQPolicy``, a ``MADDPG`` or its policy) are called
through :mod:`agents.inference` by default (``lean=True``): their networks' forward passes without
SB3's ``predict`` wrapper, checked against the modules when the policy is built; the actions are
SB3's deterministic ones to float32 rounding.

Decision time (the paper's Ti.): the wall seconds spent building the pursuers' observations and
calling the two layers' models are accumulated in :attr:`HierarchicalPolicy.decision_seconds`;
the simulator (engine step, rewards) is excluded. In a batch of B worlds these seconds serve all B
worlds at once.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from agents.hrl.episode import EpisodeStats, run_episode
from agents.inference import lean_lower, lean_upper
from swarm_gym.constants import H_FIXED
from swarm_gym.engine import SwarmEngine
from swarm_gym.envs.hrl import target_lost
from swarm_gym.observe import alloc_features, capture_matrix, lower_observation
from swarm_gym.observe_ext import EXTENDED_FEATURE_DIM, ThreatContext, check_features, extended_features
from swarm_gym.policies import action_to_velocity
from swarm_gym.validation import check_int

#: H from the round's last allocation decision: ``h_fn(observation, action) -> (n,) int``, with
#: ``observation`` the upper Dict observation of that decision (``candidates`` (n, J, F),
#: ``action_mask`` (n, J)) and ``action`` (n,) the evader chosen (-1, with an all-zero
#: observation, in a world that had no pursuer left to allocate); the H of eq. 21.
HFn = Callable[[dict[str, np.ndarray], np.ndarray], np.ndarray]
Allocator = Callable[[SwarmEngine], np.ndarray]


def _predict(model: Any, obs: Any) -> np.ndarray:
    """SB3's ``predict(obs, deterministic=True)`` or a plain callable, as an array."""
    if hasattr(model, "predict"):
        action, _ = model.predict(obs, deterministic=True)
        return np.asarray(action)
    return np.asarray(model(obs))


def _check_h(h: Any, n: int, where: str) -> np.ndarray:
    arr = np.asarray(h)
    if arr.ndim == 0:
        arr = np.full(n, arr)
    arr = arr.reshape(-1)
    if arr.shape != (n,):
        raise ValueError(f"{where} must return one H per world, shape ({n},), got {np.asarray(h).shape}")
    if not np.all(np.isfinite(arr.astype(np.float64))):
        raise ValueError(f"{where} returned NaN or inf")
    if not np.all(arr.astype(np.float64) == np.round(arr.astype(np.float64))) or np.any(arr < 1):
        raise ValueError(f"{where} must return integers H >= 1, got {arr}")
    return arr.astype(np.int64)


def upper_features(upper: Any) -> str:
    """The candidate-row set an upper layer reads, from the width of its rows: its observation
    space's (an SB3 model or policy) or its forward's (a bundle's ``QNetForward``); ``"paper"``
    for a callable allocator or an object that says nothing."""
    space = getattr(upper, "observation_space", None)
    width = None
    try:
        width = int(space["candidates"].shape[-1])                # type: ignore[index]
    except (TypeError, KeyError, AttributeError, IndexError):
        width = getattr(upper, "n_features", None)
    return "extended" if width == EXTENDED_FEATURE_DIM else "paper"


def _positive_int(name: str, value: Any) -> int:
    return check_int(name, value)


class HierarchicalPolicy:
    """Allocate, plan for H steps, re-allocate: both layers of UQ-HRL on B worlds at once.

    :param upper: the allocation layer: an object with SB3's ``predict`` on the upper Dict
        observation (masked evaders must never be chosen: a masked action raises ``ValueError``),
        or a callable allocator ``engine -> (B, I) int`` (-1: none).
    :param lower: the path-planning layer: an object with SB3's ``predict`` on lower
        observations (n, I, D), or a callable ``obs -> action``; actions (n, I, 2) in [-1, 1]
        (eq. 8; out-of-range values are clipped, NaN raises).
    :param interaction_step: H, lower steps between two allocations: a positive int, or a callable
        ``h_fn`` (see :data:`HFn`) for the ensemble-driven H of eq. 21.
    :param h_fn: the same callable given by keyword (then ``interaction_step`` must be an int; it
        is not used).
    :param ability_obs: give the lower layer (I, 18) observations with rho_c and v_max; ``None``
        reads it from ``lower.observation_space`` when the lower policy has one (else False).
    :param refresh_on_loss: also re-allocate a world as soon as an allocated evader leaves play
        (captured or arrived); off by default (the paper's fixed rounds of H steps).
    :param lean: call an IMVEDQN's Q-network and a MADDPG's actors through :mod:`agents.inference`
        (their forward passes in numpy, checked against the modules on a probe) instead of SB3's
        ``predict``: the same greedy / deterministic actions to float32 rounding, a fraction of the
        decision time. Other models and callables are called as given either way.
    :param features: the upper layer's candidate rows: ``"paper"`` (eqs. 2-3,
        :func:`swarm_gym.observe.alloc_features`) or ``"extended"`` (ours, with the threat-weighted
        stimulus, crowding, the previous task, the clock and the score:
        :mod:`swarm_gym.observe_ext`); the previous tasks are the allocation in force. ``None``
        (default) reads it from the width of the upper model's rows (paper for a callable).
    """

    def __init__(self, upper: Any, lower: Any, interaction_step: int | HFn = H_FIXED, h_fn: HFn | None = None,
                 ability_obs: bool | None = None, refresh_on_loss: bool = False, lean: bool = True,
                 features: str | None = None) -> None:
        if not (hasattr(upper, "predict") or callable(upper)):
            raise ValueError(f"upper must have predict() or be a callable allocator, got {type(upper).__name__}")
        if not (hasattr(lower, "predict") or callable(lower)):
            raise ValueError(f"lower must have predict() or be callable, got {type(lower).__name__}")
        if callable(interaction_step):
            if h_fn is not None:
                raise ValueError("give H either as a callable interaction_step or as h_fn, not both")
            h_fn, interaction_step = interaction_step, H_FIXED
        self.interaction_step = _positive_int("interaction_step", interaction_step)
        self.h_fn = h_fn
        self.upper = upper
        self.lower = lower
        if ability_obs is None:
            space = getattr(lower, "observation_space", None)
            ability_obs = bool(space is not None and getattr(space, "shape", None) and space.shape[-1] == 18)
            ability_obs = ability_obs or getattr(lower, "obs_dim", None) == 18     # a bundle's ActorForward
        self.ability_obs = bool(ability_obs)
        self.refresh_on_loss = bool(refresh_on_loss)
        self.lean = bool(lean)
        self.features = check_features(upper_features(upper) if features is None else features)
        self._upper_fwd = lean_upper(upper) if self.lean and self.upper_is_model else None
        self._lower_fwd = lean_lower(lower) if self.lean and hasattr(lower, "predict") else None
        self.decision_seconds = 0.0
        self.allocation: np.ndarray | None = None
        self.horizon: np.ndarray | None = None
        self.since_alloc: np.ndarray | None = None

    # ----------------------------------------------------------------------------------------
    @property
    def upper_is_model(self) -> bool:
        return hasattr(self.upper, "predict")

    def reset(self, engine: SwarmEngine) -> None:
        """Forget the allocation schedule (new episodes in every world); the timer keeps running."""
        b, i = engine.n_worlds, engine.n_pursuers
        self.allocation = np.full((b, i), -1, dtype=np.int64)
        self.horizon = np.full(b, self.interaction_step, dtype=np.int64)
        self.since_alloc = np.zeros(b, dtype=np.int64)
        self._due_all = True

    def reset_timer(self) -> float:
        """Zero :attr:`decision_seconds` and return what it held."""
        s, self.decision_seconds = self.decision_seconds, 0.0
        return s

    # ----------------------------------------------------------------------------------------
    def allocate(self, engine: SwarmEngine, worlds: np.ndarray | None = None) -> np.ndarray:
        """A fresh allocation of every active pursuer in the given worlds (default: all), (n, I).

        With a model upper layer the decisions are sequential in pursuer index order, as in
        SwarmAlloc-v0: for pursuer i the observation (eqs. 2-3: :func:`swarm_gym.observe.alloc_features`
        with the allocation made so far) of every world where i is active goes to ``upper.predict``
        in one call. Frozen pursuers, and worlds without an active evader, get -1.

        :param worlds: indices of the worlds to allocate.
        :return: (len(worlds), I) int.
        """
        alloc, _, _ = self._allocate(engine, worlds)
        return alloc

    def _allocate(self, engine: SwarmEngine, worlds: np.ndarray | None
                  ) -> tuple[np.ndarray, dict[str, np.ndarray] | None, np.ndarray | None]:
        """(allocation (n, I), last decision's observation, last decision's action) per world."""
        b_all = np.arange(engine.n_worlds)
        w = b_all if worlds is None else np.asarray(worlds, dtype=np.int64).reshape(-1)
        n_i, n_j = engine.n_pursuers, engine.n_evaders
        if not self.upper_is_model:
            full = np.asarray(self.upper(engine))
            if full.shape != (engine.n_worlds, n_i):
                raise ValueError(f"the upper allocator must return shape {(engine.n_worlds, n_i)}, got {full.shape}")
            if not np.issubdtype(full.dtype, np.integer):
                raise ValueError(f"the upper allocator must return integers, got dtype {full.dtype}")
            alloc = full[w].astype(np.int64)
            self._check_allocation(engine, w, alloc)
            if self.h_fn is None:
                return alloc, None, None
            return (alloc, *self._last_decision(engine, w, alloc))
        p_active = engine.p_active[w]
        e_active = engine.e_active[w]
        decide = p_active & e_active.any(axis=1)[:, None]                  # (n, I)
        alloc = np.full((len(w), n_i), -1, dtype=np.int64)
        x = np.zeros((engine.n_worlds, n_i, n_j), dtype=bool)               # allocation so far, eq. 2
        q = capture_matrix(engine)                                          # eq. 41, at the round's start
        miss = np.ones((engine.n_worlds, n_j))                              # prod_i (1 - q_ij x_ij), eq. 42
        last_cand = np.zeros((len(w), n_j, 0), dtype=np.float32)
        last_obs: dict[str, np.ndarray] | None = None
        last_act = np.full(len(w), -1, dtype=np.int64)
        pursuer = np.zeros(engine.n_worlds, dtype=np.int64)
        n_all = engine.n_worlds if len(w) == engine.n_worlds and np.array_equal(w, b_all) else -1
        extended = self.features == "extended"
        if extended:                                # the rule's view: this round's choices, then previous tasks
            ctx = ThreatContext(engine, q=q)
            held = self.allocation
            prev = held.copy() if held is not None and held.shape == (engine.n_worlds, n_i) else np.full(
                (engine.n_worlds, n_i), -1, dtype=np.int64)
            seen = prev.copy()
        for i in range(n_i):                                 # sequential decisions, batched over worlds
            rows = np.nonzero(decide[:, i])[0]
            if rows.size == 0:
                continue
            pursuer[:] = i
            if extended:
                feats, mask = extended_features(engine, pursuer, x, seen, prev, q, qbar=1.0 - miss, ctx=ctx)
            else:
                feats, mask = alloc_features(engine, pursuer, x, q, qbar=1.0 - miss)
            if rows.size == n_all:                         # every world decides: no gather
                cand, msk = feats, mask
            else:
                cand, msk = feats[w[rows]], mask[w[rows]]
            act = self._upper_actions(cand, msk, i)
            alloc[rows, i] = act
            wr = b_all if rows.size == n_all else w[rows]
            x[wr, i, act] = True
            miss[wr, act] *= 1.0 - q[wr, i, act]              # in pursuer order, as np.prod in eq. 42
            if extended:
                seen[wr, i] = act
            if self.h_fn is not None:
                if rows.size == n_all:                     # every world's last decision is this one
                    last_cand, last_mask, last_act = cand, msk, act
                    continue
                if last_cand.shape[-1] == 0:
                    last_cand = np.zeros((len(w), n_j, feats.shape[-1]), dtype=np.float32)
                    last_mask = np.zeros((len(w), n_j), dtype=mask.dtype)
                else:                                      # may be a previous decision's arrays: copy
                    last_cand, last_mask, last_act = last_cand.copy(), last_mask.copy(), last_act.copy()
                last_cand[rows], last_mask[rows], last_act[rows] = cand, msk, act
        if self.h_fn is not None and last_cand.shape[-1]:
            last_obs = {"candidates": last_cand, "action_mask": last_mask}
        return alloc, last_obs, last_act

    def _upper_actions(self, cand: np.ndarray, mask: np.ndarray, i: int) -> np.ndarray:
        n = cand.shape[0]
        if self._upper_fwd is not None:
            # rows from alloc_features (finite); the greedy masked argmax is int64, in range, and
            # on a valid candidate whenever the world has one (decide requires an active evader)
            act = self._upper_fwd.act(cand, mask, check=False)
            if n == 1 and mask[0, act[0]] or mask[np.arange(n), act].all():
                return act
        else:
            act = _predict(self.upper, {"candidates": cand, "action_mask": mask})
        if act.size != n:
            raise ValueError(f"upper.predict must return one action per observation, {n} for pursuer {i}, "
                             f"got shape {act.shape}")
        act = act.reshape(n)
        if not np.issubdtype(act.dtype, np.integer):
            if not np.all(np.isfinite(act)) or not np.all(act == np.round(act)):
                raise ValueError(f"upper.predict must return integer evader indices, got {act}")
            act = act.astype(np.int64)
        n_j = mask.shape[1]
        if np.any((act < 0) | (act >= n_j)):
            raise ValueError(f"upper.predict returned evader indices out of range for Discrete({n_j}): {act}")
        chosen = mask[np.arange(n), act]
        if not np.all(chosen):
            bad = int(np.nonzero(~chosen.astype(bool))[0][0])
            raise ValueError(f"upper.predict chose a masked evader for pursuer {i}: action {int(act[bad])} "
                             f"has action_mask == 0 (the evader is no longer in play)")
        return act.astype(np.int64)

    @staticmethod
    def _check_allocation(engine: SwarmEngine, w: np.ndarray, alloc: np.ndarray) -> None:
        if np.any((alloc < -1) | (alloc >= engine.n_evaders)):
            raise ValueError(f"the upper allocator returned entries outside [-1, {engine.n_evaders - 1}]")
        has = alloc >= 0
        live = np.take_along_axis(engine.e_active[w], np.maximum(alloc, 0), axis=1)
        if np.any(has & engine.p_active[w] & ~live):
            raise ValueError("the upper allocator allocated a pursuer to an evader that is no longer in play")

    @staticmethod
    def _last_decision(engine: SwarmEngine, w: np.ndarray, alloc: np.ndarray
                       ) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """For a callable allocator: the observation and action of each world's last decision
        (its highest-index allocated pursuer), as if it had been made sequentially."""
        n_i, n_j = engine.n_pursuers, engine.n_evaders
        has = alloc >= 0
        last = np.where(has.any(axis=1), n_i - 1 - np.argmax(has[:, ::-1], axis=1), 0)
        x = np.zeros((engine.n_worlds, n_i, n_j), dtype=bool)
        rows, cols = np.nonzero(has)
        x[w[rows], cols, alloc[rows, cols]] = True
        r = np.arange(len(w))
        x[w, last, :] = False
        pursuer = np.zeros(engine.n_worlds, dtype=np.int64)
        pursuer[w] = last
        feats, mask = alloc_features(engine, pursuer, x)
        return {"candidates": feats[w], "action_mask": mask[w]}, alloc[r, last]

    # ----------------------------------------------------------------------------------------
    def observe(self, engine: SwarmEngine, allocation: np.ndarray) -> np.ndarray:
        """Lower observations (eq. 7) of every pursuer, (B, I, 16) or (B, I, 18)."""
        return lower_observation(engine, allocation, ability=self.ability_obs)

    def act(self, engine: SwarmEngine, allocation: np.ndarray) -> np.ndarray:
        """Lower actions (B, I, 2) in [-1, 1] (eq. 8) for the given allocation, one lower call."""
        b, i = engine.n_worlds, engine.n_pursuers
        alloc = np.asarray(allocation)
        if alloc.shape != (b, i):
            raise ValueError(f"allocation must have shape {(b, i)}, got {alloc.shape}")
        obs = self.observe(engine, alloc)
        a = self._lower_fwd(obs, check=False) if self._lower_fwd is not None else _predict(self.lower, obs)
        if a.size != b * i * 2:
            raise ValueError(f"the lower policy must return actions of shape {(b, i, 2)}, got {a.shape}")
        a = a.reshape(b, i, 2).astype(np.float64)
        if not np.all(np.isfinite(a)):
            raise ValueError("the lower policy returned NaN or inf actions")
        return np.clip(a, -1.0, 1.0)

    def _due(self, engine: SwarmEngine) -> np.ndarray:
        live = engine.outcome == 0
        if self._due_all:
            self._due_all = False
            return np.nonzero(live)[0]
        due = self.since_alloc >= self.horizon
        if self.refresh_on_loss:
            due |= target_lost(engine, self.allocation)
        return np.nonzero(due & live)[0]

    def step(self, engine: SwarmEngine) -> tuple[np.ndarray, np.ndarray]:
        """One lower step's decisions: re-allocate the worlds that are due, then plan.

        :return: (velocities (B, I, 2) for :meth:`SwarmEngine.step`, the allocation (B, I) in force).
        """
        if self.allocation is None or self.allocation.shape != (engine.n_worlds, engine.n_pursuers):
            self.reset(engine)
        t0 = time.perf_counter()
        due = self._due(engine)
        if due.size:
            alloc, obs, act = self._allocate(engine, due)
            self.allocation[due] = alloc
            self.since_alloc[due] = 0
            if self.h_fn is not None and obs is not None:
                self.horizon[due] = _check_h(self.h_fn(obs, act), due.size, "h_fn")
            else:
                self.horizon[due] = self.interaction_step
        if self._lower_fwd is not None:
            # lean path: the forward's actions are float32 in [-1, 1]; action_to_velocity (eq. 8)
            # checks them for NaN and clips, so act()'s own checks would only repeat that
            obs = self.observe(engine, self.allocation)
            vel = action_to_velocity(self._lower_fwd(obs, check=False), engine.p_vmax)
        else:
            vel = action_to_velocity(self.act(engine, self.allocation), engine.p_vmax)
        self.decision_seconds += time.perf_counter() - t0
        self.since_alloc += 1
        return vel, self.allocation.copy()

    def __call__(self, engine: SwarmEngine) -> np.ndarray:
        """Velocities only: the scripted-policy signature ``engine -> (B, I, 2)``."""
        return self.step(engine)[0]

    def run_episode(self, engine: SwarmEngine, reset: bool = True) -> EpisodeStats:
        """Run every world of ``engine`` to its episode's end with this policy (see :func:`run_episode`)."""
        return run_episode(self, engine, reset=reset)


def ensemble_h_fn(model: Any, lean: bool = True) -> HFn:
    """H from an IMVEDQN's ensemble: eq. 21 applied to V-hat (eq. 20) of the round's last decision.

    :param model: an IMVEDQN built with ``use_ensemble=True`` (its ``upper_model`` and ``truncation``).
    :param lean: compute V-hat with :class:`agents.inference.EnsembleVHat` (numpy, checked against
        the module on a probe; the module's own ``uncertainty`` where it does not match).
    """
    import torch as th

    from agents.inference import lean_vhat

    if getattr(model, "upper_model", None) is None:
        raise ValueError("ensemble_h_fn needs an IMVEDQN with an ensemble (use_ensemble=True)")
    vhat = lean_vhat(model.upper_model) if lean else None
    if vhat is not None:
        def lean_h_fn(obs: dict[str, np.ndarray], action: np.ndarray) -> np.ndarray:
            v = vhat(obs["candidates"], obs["action_mask"], action).astype(np.float64)
            return np.asarray(model.truncation.h(v), dtype=np.int64)

        return lean_h_fn

    def h_fn(obs: dict[str, np.ndarray], action: np.ndarray) -> np.ndarray:
        cand = th.as_tensor(np.asarray(obs["candidates"]), dtype=th.float32)
        mask = th.as_tensor(np.asarray(obs["action_mask"]), dtype=th.float32)
        act = th.as_tensor(np.asarray(action).reshape(-1), dtype=th.long)
        with th.no_grad():
            v_hat = model.upper_model.uncertainty(cand, mask, act)
        return np.asarray(model.truncation.h(v_hat.cpu().numpy().astype(np.float64)), dtype=np.int64)

    return h_fn

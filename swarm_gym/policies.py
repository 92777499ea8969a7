"""Scripted reference policies on the batched engine, and the lower layer's action encoding.

Every policy works on a :class:`~swarm_gym.engine.SwarmEngine` with B worlds and returns world-frame
pursuer velocities ``(B, I, 2)`` for :meth:`SwarmEngine.step`; all of them are vectorized over
worlds and agents. The greedy allocation is the one sequential procedure (pursuers are allocated
one after another, as in the upper-layer MDP); it loops over the I allocation decisions with every
decision vectorized over worlds and evaders.

- :func:`stand_still`: pursuers never move (the calibration floor).
- :func:`nearest_chase`: each active pursuer runs straight at its nearest active evader.
- :func:`greedy_allocation` + :func:`pure_pursuit` = :class:`GreedyPursuit`: allocation greedy on
  the effectiveness of eq. 43 (largest marginal gain, eq. 44), refreshed every H steps, each
  pursuer heading straight at its allocated evader.
- :class:`GreedyLead`: the same allocation with :func:`lead_pursuit` (aim at the evader's
  predicted position), the strongest scripted policy.

The lower layer's action (docs/interfaces.md, eq. 8): ``a in [-1, 1]^2``, speed
``(a0 + 1) / 2 * v_max``, heading ``psi = pi * a1``. :func:`velocity_to_action` and
:func:`action_to_velocity` convert, and :class:`StraightLinePursuit` is a lower policy on
SwarmPath-v0 observations with SB3's ``predict`` signature.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from swarm_gym.engine import SwarmEngine
from swarm_gym.geometry import pairwise_distance
from swarm_gym.observe import nearest_index
from swarm_gym.rewards import capture_probability

Policy = Callable[[SwarmEngine], np.ndarray]

#: columns of the allocated target's relative position in the lower observation (eq. 7)
TARGET_COLUMNS = slice(2, 4)


# --------------------------------------------------------------------------------------------
# action encoding of the lower layer
def action_to_velocity(action: np.ndarray, vmax: np.ndarray) -> np.ndarray:
    """Eq. 8's mapping of a lower-layer action to a world velocity.

    :param action: (..., I, 2) in [-1, 1] (clipped); ``a0`` -> speed ``(a0 + 1) / 2 * v_max``,
        ``a1`` -> heading ``pi * a1``.
    :param vmax: (I,) pursuers' maximum speeds.
    :return: (..., I, 2) velocities, float64.
    """
    a = np.asarray(action, dtype=np.float64)
    if a.ndim < 2 or a.shape[-1] != 2:
        raise ValueError(f"action must have shape (..., I, 2), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError("action contains NaN or inf")
    return clipped_action_velocity(np.clip(a, -1.0, 1.0), np.asarray(vmax, dtype=np.float64))


def clipped_action_velocity(a: np.ndarray, vmax: np.ndarray) -> np.ndarray:
    """:func:`action_to_velocity` without its checks, for actions already validated and clipped
    to [-1, 1] (float64 (..., I, 2); the envs' step validates once)."""
    speed = (a[..., 0] + 1.0) / 2.0 * vmax
    psi = np.pi * a[..., 1]
    out = np.empty(a.shape)
    np.multiply(speed, np.cos(psi), out=out[..., 0])
    np.multiply(speed, np.sin(psi), out=out[..., 1])
    return out


def velocity_to_action(velocity: np.ndarray, vmax: np.ndarray) -> np.ndarray:
    """Inverse of :func:`action_to_velocity`: world velocities to lower-layer actions.

    Speeds above v_max saturate at ``a0 = 1``; a zero velocity gives ``(-1, 0)``.

    :param velocity: (..., I, 2) velocities (m/s).
    :param vmax: (I,) pursuers' maximum speeds.
    :return: (..., I, 2) float32 actions in [-1, 1].
    """
    v = np.asarray(velocity, dtype=np.float64)
    if v.ndim < 2 or v.shape[-1] != 2:
        raise ValueError(f"velocity must have shape (..., I, 2), got {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError("velocity contains NaN or inf")
    speed = np.sqrt(np.sum(v * v, axis=-1))
    a0 = np.clip(2.0 * speed / np.asarray(vmax, dtype=np.float64) - 1.0, -1.0, 1.0)
    a1 = np.where(speed > 0.0, np.arctan2(v[..., 1], v[..., 0]) / np.pi, 0.0)
    return np.stack([a0, a1], axis=-1).astype(np.float32)


def heading_action(direction: np.ndarray, move: np.ndarray) -> np.ndarray:
    """Full-speed action along ``direction`` where ``move``, zero speed elsewhere.

    :param direction: (..., 2) any non-zero vector per agent (its length is ignored).
    :param move: (...) bool.
    :return: (..., 2) float32 actions.
    """
    d = np.asarray(direction, dtype=np.float64)
    move = np.asarray(move, dtype=bool) & np.any(d != 0.0, axis=-1)
    a0 = np.where(move, 1.0, -1.0)
    a1 = np.where(move, np.arctan2(d[..., 1], d[..., 0]) / np.pi, 0.0)
    return np.stack([a0, a1], axis=-1).astype(np.float32)


# --------------------------------------------------------------------------------------------
# policies on the engine
def _head_at(engine: SwarmEngine, target_pos: np.ndarray, move: np.ndarray) -> np.ndarray:
    """Velocities of norm v_max from each pursuer towards ``target_pos`` (B, I, 2) where ``move``."""
    d = target_pos - engine.p_pos
    n = np.sqrt(np.sum(d * d, axis=-1, keepdims=True))
    unit = np.where(n > 1e-12, d / np.maximum(n, 1e-12), 0.0)
    return unit * (engine.p_vmax[None, :, None] * (move & engine.p_active)[..., None])


def stand_still(engine: SwarmEngine) -> np.ndarray:
    """Pursuers that never move: zero velocities (B, I, 2)."""
    return np.zeros((engine.n_worlds, engine.n_pursuers, 2))


def nearest_evader(engine: SwarmEngine) -> np.ndarray:
    """Index of each pursuer's nearest active evader, (B, I) int, -1 where none (or pursuer frozen)."""
    d = pairwise_distance(engine.p_pos, engine.e_pos)
    idx = nearest_index(d, np.broadcast_to(engine.e_active[:, None, :], d.shape))
    return np.where(engine.p_active, idx, -1)


def nearest_chase(engine: SwarmEngine) -> np.ndarray:
    """Each active pursuer runs in a straight line at full speed at its nearest active evader."""
    return pure_pursuit(engine, nearest_evader(engine))


def pure_pursuit(engine: SwarmEngine, allocation: np.ndarray) -> np.ndarray:
    """Head straight at the allocated evader at full speed.

    :param allocation: (B, I) int, each pursuer's evader (-1: none). Pursuers without an active
        target, and frozen pursuers, get zero velocity.
    :return: (B, I, 2) velocities.
    """
    alloc = _checked_allocation(engine, allocation)
    safe = np.maximum(alloc, 0)
    has = (alloc >= 0) & np.take_along_axis(engine.e_active, safe, axis=1)
    target = np.take_along_axis(engine.e_pos, safe[..., None], axis=1)
    return _head_at(engine, target, has)


def _checked_allocation(engine: SwarmEngine, allocation: np.ndarray) -> np.ndarray:
    """``allocation`` as an array, after checking its shape (B, I), integer dtype and range [-1, J)."""
    alloc = np.asarray(allocation)
    expected = (engine.n_worlds, engine.n_pursuers)
    if alloc.shape != expected:
        raise ValueError(f"allocation must have shape {expected}, got {alloc.shape}")
    if not np.issubdtype(alloc.dtype, np.integer):
        raise ValueError(f"allocation must be an integer array, got dtype {alloc.dtype}")
    if np.any(alloc >= engine.n_evaders) or np.any(alloc < -1):
        raise ValueError(f"allocation entries must lie in [-1, {engine.n_evaders - 1}]")
    return alloc


def lead_point(rel: np.ndarray, vel: np.ndarray, lead: float = 0.8, max_lead_s: float = 3.0) -> np.ndarray:
    """Where to aim to anticipate a target (ours): ``rel + vel * min(lead * |rel| / |vel|, max_lead_s)``.

    The target's predicted position after a lead time that grows with the distance and shrinks with
    its speed (``lead`` seconds per metre per m/s), capped at ``max_lead_s``.

    :param rel: (..., 2) target position relative to the pursuer (m).
    :param vel: (..., 2) target velocity (m/s).
    :return: (..., 2) aim point relative to the pursuer.
    """
    rel = np.asarray(rel, dtype=np.float64)
    vel = np.asarray(vel, dtype=np.float64)
    dist = np.sqrt(np.sum(rel * rel, axis=-1, keepdims=True))
    speed = np.sqrt(np.sum(vel * vel, axis=-1, keepdims=True))
    t = np.minimum(lead * dist / np.maximum(speed, 1e-9), max_lead_s)
    return rel + vel * t


def lead_pursuit(engine: SwarmEngine, allocation: np.ndarray, lead: float = 0.8, max_lead_s: float = 3.0) -> np.ndarray:
    """:func:`pure_pursuit` towards the allocated evader's predicted position (:func:`lead_point`).

    :param allocation: (B, I) int, each pursuer's evader (-1: none).
    :return: (B, I, 2) velocities.
    """
    alloc = _checked_allocation(engine, allocation)
    safe = np.maximum(alloc, 0)
    has = (alloc >= 0) & np.take_along_axis(engine.e_active, safe, axis=1)
    e_pos = np.take_along_axis(engine.e_pos, safe[..., None], axis=1)
    e_vel = np.take_along_axis(engine.e_vel, safe[..., None], axis=1)
    aim = engine.p_pos + lead_point(e_pos - engine.p_pos, e_vel, lead, max_lead_s)
    return _head_at(engine, aim, has)


def allocation_gain(q: np.ndarray, miss: np.ndarray, evader_vmax: np.ndarray) -> np.ndarray:
    """Marginal gain of eq. 44 for adding pursuer i to evader j under eq. 43.

    With ``miss_j = 1 - q-bar_j`` (eq. 42), allocating i to j raises E by
    ``q_ij * (1 - q-bar_j) * ||v||_max,j`` and leaves the other evaders' terms unchanged.

    :param q: (..., J) capture probabilities of one pursuer (eq. 41).
    :param miss: (..., J) current ``1 - q-bar_j``.
    :param evader_vmax: (J,).
    """
    return q * miss * evader_vmax


def greedy_allocation(engine: SwarmEngine, order: str = "index", worlds: np.ndarray | None = None) -> np.ndarray:
    """Greedy allocation on the effectiveness of eq. 43.

    Pursuers are allocated one by one, each to the active evader with the largest marginal gain
    (eq. 44) given the allocations made before it. ``order="index"`` takes the active pursuers in
    index order (the order of the upper-layer MDP, SwarmAlloc-v0); ``order="best"`` takes, at each
    decision, the unallocated pursuer-evader pair with the largest gain (a stronger greedy).
    Ties go to the lowest index.

    :param worlds: optional world indices (W,) to allocate; default all B.
    :return: (B, I) int (or (W, I)), the allocated evader per pursuer, -1 for frozen pursuers or
        when no evader is active.
    """
    sel = slice(None) if worlds is None else np.asarray(worlds, dtype=np.int64)
    return greedy_allocation_arrays(engine.p_pos[sel], engine.p_active[sel], engine.e_pos[sel],
                                    engine.e_active[sel], engine.capture_radius, engine.e_vmax, order)


def greedy_allocation_arrays(p_pos: np.ndarray, p_active: np.ndarray, e_pos: np.ndarray, e_active: np.ndarray,
                             capture_radius: np.ndarray, evader_vmax: np.ndarray, order: str = "index") -> np.ndarray:
    """:func:`greedy_allocation` on raw state arrays: p_pos (B, I, 2), p_active (B, I), e_pos (B, J, 2),
    e_active (B, J), capture_radius (I,), evader_vmax (J,)."""
    if order not in ("index", "best"):
        raise ValueError(f"order must be 'index' or 'best', got {order!r}")
    n_b, n_i = p_active.shape
    n_j = e_active.shape[1]
    q = capture_probability(capture_radius[None, :, None], pairwise_distance(p_pos, e_pos))   # (B, I, J), eq. 41
    alloc = np.full((n_b, n_i), -1, dtype=np.int64)
    # miss_j = 1 - q-bar_j (eq. 42): 1 for the empty allocation, updated pair by pair below
    miss = np.ones((n_b, n_j))
    b_idx = np.arange(n_b)
    if order == "index":
        any_e = e_active.any(axis=1)
        for i in range(n_i):                      # sequential decisions, vectorized over worlds
            gain = np.where(e_active, allocation_gain(q[:, i], miss, evader_vmax), -np.inf)
            j = np.argmax(gain, axis=1)
            ok = p_active[:, i] & any_e
            alloc[:, i] = np.where(ok, j, -1)
            bb, jj = b_idx[ok], j[ok]
            miss[bb, jj] *= 1.0 - q[bb, i, jj]    # eq. 42 updated by the new pair
        return alloc
    free = p_active.copy()
    for _ in range(n_i):
        gain = allocation_gain(q, miss[:, None, :], evader_vmax)                # (B, I, J)
        gain = np.where(free[:, :, None] & e_active[:, None, :], gain, -np.inf).reshape(n_b, -1)
        flat = np.argmax(gain, axis=1)
        ok = np.isfinite(gain[b_idx, flat])
        if not ok.any():
            break
        i, j = np.divmod(flat, n_j)
        bb, ii, jj = b_idx[ok], i[ok], j[ok]
        alloc[bb, ii] = jj
        miss[bb, jj] *= 1.0 - q[bb, ii, jj]
        free[bb, ii] = False
    return alloc


def check_horizon(horizon: object) -> int | None:
    """``horizon`` (steps between two allocations) after checking it is None or a positive integer."""
    if horizon is not None and (isinstance(horizon, bool) or not isinstance(horizon, int | np.integer)
                                or horizon < 1):
        raise ValueError(f"horizon must be a positive integer, got {horizon!r}")
    return None if horizon is None else int(horizon)


class ReallocatingPolicy:
    """The re-allocation schedule of a scripted policy: a world's allocation is recomputed at its
    step counts ``t % H == 0`` and, with ``refresh_on_loss``, as soon as an allocated evader has
    left play (captured or arrived), so that no pursuer idles for the rest of a round.

    Subclasses implement :meth:`_allocate_worlds` (a fresh allocation for some worlds) and
    ``__call__`` (velocities). Stateful: call :meth:`reset` when the engine is reset.

    :param horizon: H, steps between two allocations (default: the scenario's interaction_step).
    :param refresh_on_loss: also re-allocate a world when one of its targets leaves play.
    """

    def __init__(self, horizon: int | None = None, refresh_on_loss: bool = True) -> None:
        self.horizon = check_horizon(horizon)
        self.refresh_on_loss = bool(refresh_on_loss)
        self.allocation: np.ndarray | None = None

    def reset(self) -> None:
        self.allocation = None

    def _allocate_worlds(self, engine: SwarmEngine, worlds: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def allocate(self, engine: SwarmEngine) -> np.ndarray:
        """The current allocation (B, I) int (evader per pursuer, -1 none), refreshed where due."""
        h = self.horizon or engine.config.interaction_step
        shape = (engine.n_worlds, engine.n_pursuers)
        if self.allocation is None or self.allocation.shape != shape:
            due = np.ones(engine.n_worlds, dtype=bool)
            self.allocation = np.full(shape, -1, dtype=np.int64)
        else:
            due = engine.t % h == 0
            if self.refresh_on_loss:
                alloc = self.allocation
                lost = (alloc >= 0) & ~np.take_along_axis(engine.e_active, np.maximum(alloc, 0), axis=1)
                due |= (lost & engine.p_active).any(axis=1)
        due &= engine.outcome == 0
        if due.any():
            worlds = np.nonzero(due)[0]
            self.allocation = self.allocation.copy()
            self.allocation[worlds] = self._allocate_worlds(engine, worlds)
        self.allocation = np.where(engine.p_active, self.allocation, -1)
        return self.allocation


class GreedyPursuit(ReallocatingPolicy):
    """Greedy allocation (eq. 43) on :class:`ReallocatingPolicy`'s schedule, plus pure pursuit of
    the allocation.

    :param horizon: H, steps between two allocations (default: the scenario's interaction_step).
    :param order: see :func:`greedy_allocation`.
    :param refresh_on_loss: also re-allocate a world when one of its targets leaves play.
    """

    def __init__(self, horizon: int | None = None, order: str = "index", refresh_on_loss: bool = True) -> None:
        super().__init__(horizon, refresh_on_loss)
        if order not in ("index", "best"):
            raise ValueError(f"order must be 'index' or 'best', got {order!r}")
        self.order = order

    def _allocate_worlds(self, engine: SwarmEngine, worlds: np.ndarray) -> np.ndarray:
        return greedy_allocation(engine, self.order, worlds)

    def __call__(self, engine: SwarmEngine) -> np.ndarray:
        return pure_pursuit(engine, self.allocate(engine))


class GreedyLead(GreedyPursuit):
    """:class:`GreedyPursuit`'s allocation with lead pursuit (:func:`lead_pursuit`): each pursuer
    heads at its evader's predicted position. The strongest scripted policy of the project (the
    calibration's yardstick and the lower layer's pre-training teacher)."""

    def __init__(self, horizon: int | None = None, order: str = "index", refresh_on_loss: bool = True,
                 lead: float = 0.8, max_lead_s: float = 3.0) -> None:
        super().__init__(horizon, order, refresh_on_loss)
        self.lead, self.max_lead_s = lead, max_lead_s

    def __call__(self, engine: SwarmEngine) -> np.ndarray:
        return lead_pursuit(engine, self.allocate(engine), self.lead, self.max_lead_s)


def greedy_pursuit(horizon: int | None = None, order: str = "index") -> GreedyPursuit:
    """A fresh :class:`GreedyPursuit` policy (greedy allocation every H steps + pure pursuit)."""
    return GreedyPursuit(horizon=horizon, order=order)


# --------------------------------------------------------------------------------------------
# lower-layer policy on observations
class StraightLinePursuit:
    """A lower policy for SwarmPath-v0: full speed straight at the allocated target.

    ``obs[..., 2:4]`` is the allocated target's position relative to the pursuer (eq. 7, zeros when
    there is none or the pursuer is frozen); the action points at it with ``a0 = 1`` (full speed)
    and is ``(-1, 0)`` (zero speed) where there is no target. Works on one env's ``(I, D)``
    observation and on a batch ``(B, I, D)``; ``D >= 4`` (16, or 18 with ability features).
    """

    #: observation columns the policy reads
    min_obs_dim = 4

    def _checked(self, obs: np.ndarray) -> np.ndarray:
        o = np.asarray(obs, dtype=np.float64)
        if o.ndim not in (2, 3) or o.shape[-1] < self.min_obs_dim:
            raise ValueError(f"obs must have shape (I, D) or (B, I, D) with D >= {self.min_obs_dim}, got {o.shape}")
        if not np.all(np.isfinite(o)):
            raise ValueError("obs contains NaN or inf")
        return o

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        rel = self._checked(obs)[..., TARGET_COLUMNS]
        return heading_action(rel, np.any(rel != 0.0, axis=-1))

    def predict(self, observation: np.ndarray, state: object = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, None]:
        """SB3's ``predict`` signature: ``(action, None)``."""
        return self(observation), None


#: columns of the allocated target's velocity in the lower observation (eq. 7)
TARGET_VELOCITY_COLUMNS = slice(10, 12)


class LeadPursuit(StraightLinePursuit):
    """A lower policy for SwarmPath-v0 (ours): full speed at the allocated target's predicted
    position (:func:`lead_point`), from its relative position (eq. 7 columns 2-3, /POS_SCALE) and
    velocity (columns 10-11); ``(-1, 0)`` where there is no target. Needs ``D >= 12``.

    :param lead: see :func:`lead_point`.
    :param max_lead_s: longest lead time in seconds.
    """

    def __init__(self, lead: float = 0.8, max_lead_s: float = 3.0) -> None:
        for name, v in (("lead", lead), ("max_lead_s", max_lead_s)):
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
        self.lead, self.max_lead_s = float(lead), float(max_lead_s)

    min_obs_dim = 12

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        from swarm_gym.observe import POS_SCALE

        o = self._checked(obs)
        rel = o[..., TARGET_COLUMNS]
        aim = lead_point(rel * POS_SCALE, o[..., TARGET_VELOCITY_COLUMNS], self.lead, self.max_lead_s)
        return heading_action(aim, np.any(rel != 0.0, axis=-1))

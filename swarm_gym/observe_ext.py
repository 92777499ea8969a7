"""The upper layer's extended candidate rows (ours): the paper's rows plus what allocation needs.

The paper's rows (:func:`swarm_gym.observe.alloc_features`, eqs. 2-3) show pursuer i, evader j
and the allocation so far. A sequential pass of the heuristic's response-threshold rule over
those decisions wins far more than any policy learned on them (docs/notebook/2026-12-21-threshold-intercept.md,
docs/notebook/2026-12-21-extended-rows.md), and the rule reads what the rows lack. The extended rows append, per
candidate evader j of pursuer i, still one row per candidate with no dependence on (I, J):

========================  ====================================================================
``stim_ij``               10 x the threat-weighted stimulus (:func:`swarm_gym.threat.stimulus`)
``crowd_ij``              the linked neighbours seen on j with a stronger stimulus
                          (:func:`swarm_gym.threat.crowding`), / 4, at most 10
``resp_ij``               the response threshold model on them (:func:`swarm_gym.threat.response`)
``prev_ij``               1 where j is pursuer i's previous task
``tta_j``                 evader j's time to the target over the time left, at most 10
``clock``                 t / T_l
``captured``              (captures so far - J / 2) / J: the pursuers' distance to rule 4
``arrived``               (arrivals so far - J / 2) / J: the evaders' distance to winning
``busy_j``                pursuers seen on j (this round's choices and the others' previous
                          tasks) / I
========================  ====================================================================

"Seen" is the rule's view in SwarmAlloc-v0's order: pursuers k < i on this round's choices,
k > i on their previous tasks. Inactive evaders' rows are zeros, as in the paper's rows.
"""

from __future__ import annotations

import numpy as np

from swarm_gym.engine import SwarmEngine
from swarm_gym.observe import ALLOC_FEATURES, alloc_features
from swarm_gym.threat import COMM_RANGE, THETA0, adjacency, crowding, response, stimulus

EXTRA_FEATURES = ("stim_ij", "crowd_ij", "resp_ij", "prev_ij", "tta_j", "clock", "captured", "arrived", "busy_j")
EXTENDED_FEATURES = ALLOC_FEATURES + EXTRA_FEATURES
EXTENDED_FEATURE_DIM = len(EXTENDED_FEATURES)
#: the row sets by name: the paper's (eqs. 2-3) and ours
FEATURE_SETS = {"paper": len(ALLOC_FEATURES), "extended": EXTENDED_FEATURE_DIM}


def check_features(features: str) -> str:
    """``features`` after checking that it names a row set of :data:`FEATURE_SETS`."""
    if features not in FEATURE_SETS:
        raise ValueError(f"features must be one of {', '.join(FEATURE_SETS)}, got {features!r}")
    return features


def feature_dim(features: str) -> int:
    """Columns of a candidate row of the named set."""
    return FEATURE_SETS[check_features(features)]


class ThreatContext:
    """What the extended rows of one allocation round share across its decisions: the stimuli,
    links, time-to-target and score of the round's starting state (computed once per round; ``q``:
    the round's eq. 41 capture probabilities, when the caller has them)."""

    def __init__(self, engine: SwarmEngine, comm_range: float = COMM_RANGE, q: np.ndarray | None = None) -> None:
        c = engine.config
        self.s = stimulus(engine, q)                                                  # (B, I, J)
        self.link = adjacency(engine, comm_range)                                     # (B, I, I)
        to_target = np.sqrt(np.sum((engine.target - engine.e_pos) ** 2, axis=-1))
        left = np.maximum(c.max_steps - engine.t, 1)[:, None] * c.dt
        self.tta = np.minimum(to_target / engine.e_vmax[None, :] / left, 10.0)       # (B, J)
        n_j = engine.n_evaders
        self.clock = engine.t / c.max_steps                                           # (B,)
        self.captured = (engine.e_captured.sum(axis=1) - n_j / 2) / n_j
        self.arrived = (engine.e_arrived.sum(axis=1) - n_j / 2) / n_j


def extra_rows(ctx: ThreatContext, engine: SwarmEngine, pursuer: np.ndarray, seen: np.ndarray,
               prev: np.ndarray, theta0: float = THETA0) -> np.ndarray:
    """The appended columns (:data:`EXTRA_FEATURES`) for the pursuer being allocated, (B, J, 9).

    :param pursuer: (B,) int, the pursuer being allocated in each world.
    :param seen: (B, I) int, the task each pursuer is seen on (-1: none): this round's choices for
        the pursuers allocated before, the previous tasks of the others.
    :param prev: (B, I) int, every pursuer's previous task (-1: none).
    """
    b_idx = np.arange(engine.n_worlds)
    s_i = ctx.s[b_idx, pursuer]                                                       # (B, J)
    others = seen.copy()
    others[b_idx, pursuer] = -1
    crowd = crowding(s_i, ctx.s, ctx.link[b_idx, pursuer], others)
    n_j, n_i = engine.n_evaders, engine.n_pursuers
    out = np.empty((engine.n_worlds, n_j, len(EXTRA_FEATURES)))
    out[..., 0] = 10.0 * s_i
    out[..., 1] = np.minimum(crowd / 4.0, 10.0)
    out[..., 2] = response(s_i, crowd, theta0)
    out[..., 3] = prev[b_idx, pursuer][:, None] == np.arange(n_j)[None, :]
    out[..., 4] = ctx.tta
    out[..., 5] = ctx.clock[:, None]
    out[..., 6] = ctx.captured[:, None]
    out[..., 7] = ctx.arrived[:, None]
    busy = (others[:, :, None] == np.arange(n_j)[None, None, :]).sum(axis=1)
    out[..., 8] = busy / n_i
    return out * engine.e_active[..., None]


def extended_features(engine: SwarmEngine, pursuer: np.ndarray, allocation: np.ndarray, seen: np.ndarray,
                      prev: np.ndarray, q: np.ndarray | None = None, qbar: np.ndarray | None = None,
                      ctx: ThreatContext | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The extended candidate rows: the paper's (:func:`swarm_gym.observe.alloc_features`) and
    :func:`extra_rows`, float32 (B, J, :data:`EXTENDED_FEATURE_DIM`), with the action mask (B, J).

    :param allocation: (B, I, J) bool, this round's allocation so far (the paper's rows).
    :param seen, prev: see :func:`extra_rows`.
    :param ctx: the round's :class:`ThreatContext` (computed here when not given).
    """
    feats, mask = alloc_features(engine, pursuer, allocation, q, qbar=qbar)
    ctx = ThreatContext(engine, q=q) if ctx is None else ctx
    extra = extra_rows(ctx, engine, np.asarray(pursuer, dtype=np.int64), seen, prev)
    return np.concatenate([feats, extra.astype(np.float32)], axis=-1), mask

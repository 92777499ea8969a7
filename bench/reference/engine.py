"""The engine step as first written (before the speed work), kept to compare against.

:class:`ReferenceEngine` is :class:`swarm_gym.engine.SwarmEngine` with the original numpy
``step`` (and the functions it calls) restored verbatim; reset, seeding and the state arrays are the
engine's own. The world-v2 rules were added to it in their plainest form: captures completed to a
maximum matching by the engine's :func:`~swarm_gym.geometry.augment_matching` in every world,
collisions counted once per contact, and the step that reaches T_l terminal (rule 5 decides it).
``bench/engine.py`` times it beside the current step ("before" vs "after") and
``tests/test_engine_speedpath.py`` checks that every current backend follows the same trajectories.
"""

from __future__ import annotations

import numpy as np

from swarm_gym.engine import EVADERS_WIN, ONGOING, PURSUERS_WIN, StepEvents, SwarmEngine
from swarm_gym.geometry import augment_matching
from swarm_gym.scenario import ScenarioConfig


def pairwise_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Euclidean distances between (B, N, 2) and (B, M, 2) points: (B, N, M)."""
    d = a[:, :, None, :] - b[:, None, :, :]
    return np.sqrt(np.sum(d * d, axis=-1))


def clip_speed(vel: np.ndarray, vmax: np.ndarray) -> np.ndarray:
    """Scale each velocity down to at most v_max (eq. 0)."""
    speed = np.sqrt(np.sum(vel * vel, axis=-1))
    factor = np.where(speed > vmax, vmax / np.maximum(speed, 1e-12), 1.0)
    return vel * factor[..., None]


def resolve_captures(dist: np.ndarray, eligible: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rules 1-3, matched in rounds (nearest free pursuer per evader, nearest claimant per pursuer)."""
    n_b, n_i, n_j = dist.shape
    captured = np.zeros((n_b, n_j), dtype=bool)
    captor = np.full((n_b, n_j), -1, dtype=np.int64)
    if not eligible.any():
        return captured, captor
    original, eligible = eligible, eligible.copy()
    while eligible.any():
        dd = np.where(eligible, dist, np.inf)
        best_p = np.argmin(dd, axis=1)
        has_p = np.isfinite(np.min(dd, axis=1))
        claims = (best_p[:, None, :] == np.arange(n_i)[None, :, None]) & has_p[:, None, :]
        dd2 = np.where(claims, dist, np.inf)
        best_e = np.argmin(dd2, axis=2)
        wins = np.isfinite(np.min(dd2, axis=2))
        taken = np.zeros((n_b, n_j), dtype=bool)
        bb, ii = np.nonzero(wins)
        jj = best_e[bb, ii]
        taken[bb, jj] = True
        captor[bb, jj] = ii
        captured |= taken
        busy = np.zeros((n_b, n_i), dtype=bool)
        busy[bb, ii] = True
        eligible &= ~busy[:, :, None] & ~taken[:, None, :]
    for b in range(n_b):
        target = np.full(n_i, -1, dtype=np.int64)
        for j in range(n_j):
            if captor[b, j] >= 0:
                target[captor[b, j]] = j
        augment_matching(original[b], captor[b], target)
        captured[b] = captor[b] >= 0
    return captured, captor


def apf_direction(evader_pos: np.ndarray, target: np.ndarray, repulsor_pos: np.ndarray,
                  repulsor_mask: np.ndarray, influence_range: float) -> np.ndarray:
    """Eq. 38 on (B, J, W, 2) differences, as first written."""
    to_target = target - evader_pos
    dist_t = np.sqrt(np.sum(to_target * to_target, axis=-1, keepdims=True))
    attract = to_target / np.maximum(dist_t, 1e-9)
    diff = evader_pos[:, :, None, :] - repulsor_pos[:, None, :, :]
    d2 = np.sum(diff * diff, axis=-1)
    act = repulsor_mask & (d2 < influence_range * influence_range) & (d2 > 0.0)
    inv = np.where(act, 1.0 / np.where(act, d2, 1.0), 0.0)
    repulse = np.sum(diff * inv[..., None], axis=2)
    v = attract + repulse
    norm = np.sqrt(np.sum(v * v, axis=-1, keepdims=True))
    return np.where(norm > 1e-9, v / np.maximum(norm, 1e-9), 0.0)


class ReferenceEngine(SwarmEngine):
    """The original numpy step (same rules, same state arrays; slow: many small temporaries)."""

    def __init__(self, config: ScenarioConfig, n_worlds: int = 1, seed: int | None = None) -> None:
        super().__init__(config, n_worlds=n_worlds, seed=seed, backend="numpy")
        self.backend = "reference"

    def evader_velocities(self) -> np.ndarray:
        rep_pos = np.concatenate([self.p_pos, self.e_pos, self.o_pos], axis=1)
        rep_active = np.concatenate(
            [self.p_active, self.e_active, np.ones((self.n_worlds, self.n_obstacles), dtype=bool)], axis=1)
        mask = rep_active[:, None, :] & self._self_mask[None]
        direction = apf_direction(self.e_pos, self.target, rep_pos, mask, self.config.influence_range)
        return direction * (self.e_vmax[None, :, None] * self.e_active[..., None])

    def step(self, pursuer_velocity: np.ndarray) -> StepEvents:
        c = self.config
        dt = c.dt
        expected = (self.n_worlds, self.n_pursuers, 2)
        vel = np.asarray(pursuer_velocity, dtype=np.float64)
        if vel.shape != expected:
            raise ValueError(f"pursuer_velocity must have shape {expected}, got {vel.shape}")
        if not np.all(np.isfinite(vel)):
            raise ValueError("pursuer_velocity contains NaN or inf")
        live = self.outcome == ONGOING
        p_move = self.p_active & live[:, None]
        e_vel = self.evader_velocities() * live[:, None, None]
        p_vel = clip_speed(vel, self.p_vmax) * p_move[..., None]
        self.p_vel = p_vel
        self.e_vel = e_vel
        lo, hi = -self.half_extent, self.half_extent
        self.p_pos = np.clip(self.p_pos + dt * p_vel, lo, hi)
        self.e_pos = np.clip(self.e_pos + dt * e_vel, lo, hi)
        self._move_obstacles(live)

        d_pe = pairwise_distance(self.p_pos, self.e_pos)
        eligible = (p_move[:, :, None] & self.e_active[:, None, :]
                    & (d_pe < self.capture_radius[None, :, None]))
        new_capt, captor = resolve_captures(d_pe, eligible)
        self.e_captured |= new_capt
        self.captured_by = np.where(new_capt, captor, self.captured_by)
        self.e_active &= ~new_capt
        frozen = np.zeros_like(self.p_active)
        bb, jj = np.nonzero(new_capt)
        frozen[bb, captor[bb, jj]] = True
        self.p_active &= ~frozen

        d_t = np.sqrt(np.sum((self.e_pos - self.target) ** 2, axis=-1))
        new_arr = self.e_active & (d_t < c.target_radius)
        self.e_arrived |= new_arr
        self.e_active &= ~new_arr
        self.e_vel = self.e_vel * self.e_active[..., None]
        self.p_vel = self.p_vel * self.p_active[..., None]

        pp, po = self.touching(p_move)
        new_pp, new_po = pp & ~self.pp_contact, po & ~self.po_contact
        self.pp_contact, self.po_contact = pp, po
        coll = new_pp.sum(axis=2) + new_po.sum(axis=2)
        new_coll = np.triu(new_pp, 1).sum(axis=(1, 2)) + new_po.sum(axis=(1, 2))
        self.collisions += new_coll
        self.t = self.t + live

        half = self.n_evaders / 2.0
        n_capt = self.e_captured.sum(axis=1)
        n_arr = self.e_arrived.sum(axis=1)
        p_win = n_capt > half
        e_win = n_arr > half
        none_left = ~self.e_active.any(axis=1)
        timeout = self.t >= c.max_steps
        decided = live & (p_win | e_win | none_left | timeout)
        truncated = np.zeros_like(decided)
        outcome = np.where(e_win, EVADERS_WIN,
                           np.where(p_win | ((none_left | timeout) & (n_arr <= half)), PURSUERS_WIN, ONGOING))
        self.outcome = np.where(live, outcome, self.outcome)
        return StepEvents(new_captures=new_capt, captured_by=self.captured_by.copy(), new_arrivals=new_arr,
                          pursuer_collisions=coll, new_collisions=new_coll, terminated=decided, truncated=truncated,
                          outcome=self.outcome.copy())

    def _move_obstacles(self, live: np.ndarray) -> None:
        if self.n_obstacles == 0:
            return
        c = self.config
        boundary = (self.t % c.obstacle_interval == 0) & (self.t > 0) & live
        interval = np.minimum(self.t // c.obstacle_interval, self.n_intervals - 1)
        scheduled = self.o_schedule[np.arange(self.n_worlds), interval]
        self.o_vel = np.where(boundary[:, None, None], scheduled, self.o_vel)
        pos = self.o_pos + c.dt * self.o_vel * live[:, None, None]
        lim = self.half_extent - c.obstacle_radius
        over, under = pos > lim, pos < -lim
        pos = np.where(over, 2 * lim - pos, np.where(under, -2 * lim - pos, pos))
        self.o_vel = np.where(over | under, -self.o_vel, self.o_vel)
        self.o_pos = pos

    def touching(self, movers: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        c = self.config
        on = self.p_active & movers
        d_pp = pairwise_distance(self.p_pos, self.p_pos)
        pp = on[:, :, None] & on[:, None, :] & (d_pp < 2 * c.agent_radius) & ~np.eye(self.n_pursuers, dtype=bool)
        d_po = pairwise_distance(self.p_pos, self.o_pos)
        po = on[:, :, None] & (d_po < c.agent_radius + c.obstacle_radius)
        return pp, po

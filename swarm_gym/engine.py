"""Batched numpy world of the swarm confrontation (paper Sec. III-A, rules 1-5).

:class:`SwarmEngine` steps B worlds at once; there is no Python loop over agents or worlds in
:meth:`SwarmEngine.step`. All randomness of an episode (start positions and the obstacles'
velocity schedule) is drawn at reset from the world's own ``numpy.random.Generator``, so the
step is deterministic and world b of a batch follows the same trajectory as a single world
seeded alike.

Order of one step: evaders pick their APF direction (eq. 38) from the current positions; all
agents and obstacles move (eq. 13_1) and are clipped to the arena (eq. 0; obstacles reflect);
captures are resolved (rules 1-3, as a maximum matching); evaders reach the target; contacts
that start this step are counted as collisions (once per contact); the outcome is decided
(rules 4-5). Rule 5 decides every game still open at the time limit T_l (``max_steps``): the step
that reaches it is terminal, not a truncation, so no step of the engine is ever truncated.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from types import ModuleType

import numpy as np

from swarm_gym.evaders import apf_direction_wj
from swarm_gym.geometry import clip_speed, pairwise_distance, resolve_captures, spaced_band
from swarm_gym.scenario import ScenarioConfig

ONGOING, PURSUERS_WIN, EVADERS_WIN = 0, 1, -1
BACKENDS = ("auto", "numba", "numpy")
BACKEND_ENV = "SWARM_GYM_ENGINE_BACKEND"
_NUMBA: ModuleType | None = None
_NUMBA_ERROR: str | None = None


def _numba_kernels() -> ModuleType | None:
    """The compiled step module, imported on first use (None when numba is not installed)."""
    global _NUMBA, _NUMBA_ERROR
    if _NUMBA is None and _NUMBA_ERROR is None:
        try:
            from swarm_gym import _engine_numba
            _NUMBA = _engine_numba
        except ImportError as exc:  # numba missing or broken: the numpy path is used
            _NUMBA_ERROR = str(exc)
    return _NUMBA


def resolve_backend(backend: str | None = None) -> str:
    """The step implementation to use: ``"numba"`` (compiled, when numba imports) or ``"numpy"``.

    :param backend: ``"auto"`` (numba when available), ``"numba"`` (required: ``ValueError``
        when numba is missing) or ``"numpy"``; ``None`` reads the ``SWARM_GYM_ENGINE_BACKEND``
        environment variable (default ``"auto"``). Both give bit-identical trajectories.
    """
    if backend is None:
        backend = os.environ.get(BACKEND_ENV, "auto") or "auto"
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if backend == "numpy":
        return "numpy"
    if _numba_kernels() is None:
        if backend != "auto":
            raise ValueError(f"backend={backend!r} needs numba, which failed to import: {_NUMBA_ERROR}")
        return "numpy"
    return "numba" if backend == "auto" else backend


@dataclass
class StepEvents:
    """What happened in one engine step, per world.

    :ivar new_captures: (B, J) bool, evaders captured this step.
    :ivar captured_by: (B, J) int, index of the capturing pursuer (-1 where none, ever).
    :ivar new_arrivals: (B, J) bool, evaders that reached the target this step.
    :ivar pursuer_collisions: (B, I) int, contacts that each active pursuer started this step
        (with other pursuers and with obstacles; a contact counts once, when it starts).
    :ivar new_collisions: (B,) int, contacts started this step: pursuer pairs (a pair counts
        once) plus pursuer-obstacle pairs; ``collisions`` is their running sum.
    :ivar terminated: (B,) bool, the outcome was decided this step: by rule 4 (a majority
        captured or arrived, or no evader left) or, at the step that reaches the time limit T_l, by
        rule 5 (pursuers win when at most half the evaders arrived).
    :ivar truncated: (B,) bool, always False: rule 5 decides the game at T_l, so an episode never
        ends without an outcome (kept for the Gymnasium ``(terminated, truncated)`` pair the envs
        pass on).
    :ivar outcome: (B,) int, 1 pursuers win, -1 evaders win, 0 ongoing.
    """

    new_captures: np.ndarray
    captured_by: np.ndarray
    new_arrivals: np.ndarray
    pursuer_collisions: np.ndarray
    new_collisions: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    outcome: np.ndarray


class SwarmEngine:
    """B worlds of one scenario, stepped together.

    State arrays (float64, B leading): ``p_pos``/``p_vel`` (B, I, 2), ``e_pos``/``e_vel``
    (B, J, 2), ``o_pos``/``o_vel`` (B, K, 2); masks ``p_active`` (B, I), ``e_active``,
    ``e_captured``, ``e_arrived`` (B, J); ``captured_by`` (B, J); ``t`` (B,) steps taken;
    ``outcome`` (B,); ``collisions`` (B,) running count of collisions, one per contact (a pursuer
    pair or a pursuer-obstacle pair that starts touching); ``pp_contact`` (B, I, I) and
    ``po_contact`` (B, I, K) the pairs touching now.

    :param config: the scenario.
    :param n_worlds: B.
    :param seed: seed of world 0; world b uses ``numpy.random.SeedSequence(seed).spawn``
        children unless :meth:`reset` is given explicit seeds.
    :param backend: step implementation, see :func:`resolve_backend` (``None``: environment
        variable ``SWARM_GYM_ENGINE_BACKEND``, default ``"auto"``). Both implementations give
        bit-identical trajectories; ``self.backend`` says which one runs.
    """

    def __init__(self, config: ScenarioConfig, n_worlds: int = 1, seed: int | None = None,
                 backend: str | None = None) -> None:
        if isinstance(n_worlds, bool) or not isinstance(n_worlds, int | np.integer) or n_worlds < 1:
            raise ValueError(f"n_worlds must be a positive integer, got {n_worlds!r}")
        self.backend = resolve_backend(backend)
        self.config = config
        self.n_worlds = int(n_worlds)
        c = config
        self.n_pursuers, self.n_evaders, self.n_obstacles = c.n_pursuers, c.n_evaders, c.n_obstacles
        self.half_extent = np.array(c.half_extent, dtype=np.float64)
        self.target = np.array(c.target, dtype=np.float64)
        self.capture_radius = c.capture_radii
        self.p_vmax = c.pursuer_vmax
        self.e_vmax = c.evader_vmax
        self.n_intervals = -(-c.max_steps // c.obstacle_interval) + 1
        b, i, j, k = self.n_worlds, self.n_pursuers, self.n_evaders, self.n_obstacles
        self.p_pos = np.zeros((b, i, 2))
        self.p_vel = np.zeros((b, i, 2))
        self.e_pos = np.zeros((b, j, 2))
        self.e_vel = np.zeros((b, j, 2))
        self.o_pos = np.zeros((b, k, 2))
        self.o_vel = np.zeros((b, k, 2))
        self.o_schedule = np.zeros((b, self.n_intervals, k, 2))
        self.p_active = np.zeros((b, i), dtype=bool)
        self.e_active = np.zeros((b, j), dtype=bool)
        self.e_captured = np.zeros((b, j), dtype=bool)
        self.e_arrived = np.zeros((b, j), dtype=bool)
        self.captured_by = np.full((b, j), -1, dtype=np.int64)
        self.t = np.zeros(b, dtype=np.int64)
        self.outcome = np.zeros(b, dtype=np.int64)
        self.collisions = np.zeros(b, dtype=np.int64)
        self.pp_contact = np.zeros((b, i, i), dtype=bool)
        self.po_contact = np.zeros((b, i, k), dtype=bool)
        root = np.random.SeedSequence(seed)
        self.rngs = [np.random.default_rng(s) for s in root.spawn(self.n_worlds)]
        # the evader repulsion mask: evader j is not its own repulsor (W = I + J + K)
        self._self_mask = np.ones((j, i + j + k), dtype=bool)
        self._self_mask[np.arange(j), i + np.arange(j)] = False
        self._self_mask_wj = np.ascontiguousarray(self._self_mask.T)     # (W, J)
        self._obstacle_on = np.ones((b, k), dtype=bool)
        self._world_index = np.arange(b)
        self._obstacle_lim = self.half_extent - c.obstacle_radius
        self._constants: np.ndarray | None = None
        # the compiled step (bench/engine.py swaps in the multi-threaded build of the same source)
        self._kernel = _NUMBA.step_worlds if self.backend == "numba" else None
        self._constants_from: tuple[np.ndarray, ...] = ()
        self._all_worlds = np.ones(b, dtype=bool)

    # ----------------------------------------------------------------------------------------
    def seed(self, seeds: list[int | None] | int | None) -> None:
        """Re-seed every world: an int seeds world b with ``SeedSequence(seed).spawn`` child b;
        a list gives each world its own seed (``default_rng(seed_b)``)."""
        if isinstance(seeds, list | tuple):
            if len(seeds) != self.n_worlds:
                raise ValueError(f"seeds must have length n_worlds={self.n_worlds}, got {len(seeds)}")
            self.rngs = [np.random.default_rng(s) for s in seeds]
        else:
            self.rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(seeds).spawn(self.n_worlds)]

    def reset(self, worlds: np.ndarray | list[int] | None = None) -> None:
        """Start new episodes in the given worlds (all by default), each from its own generator."""
        idx = np.arange(self.n_worlds) if worlds is None else np.asarray(worlds, dtype=np.int64)
        if idx.size == 0:
            return
        draws = [self._draw(self.rngs[w]) for w in idx]
        self.p_pos[idx] = np.stack([d[0] for d in draws])
        self.e_pos[idx] = np.stack([d[1] for d in draws])
        self.o_pos[idx] = np.stack([d[2] for d in draws])
        self.o_schedule[idx] = np.stack([d[3] for d in draws])
        self.o_vel[idx] = self.o_schedule[idx, 0]
        self.p_vel[idx] = 0.0
        self.e_vel[idx] = 0.0
        self.p_active[idx] = True
        self.e_active[idx] = True
        self.e_captured[idx] = False
        self.e_arrived[idx] = False
        self.captured_by[idx] = -1
        self.t[idx] = 0
        self.outcome[idx] = ONGOING
        self.collisions[idx] = 0
        self.pp_contact[idx] = False
        self.po_contact[idx] = False

    def _draw(self, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
        """One episode's random draws, in a fixed order (the reproducibility contract)."""
        c = self.config
        hx, hy = self.half_extent
        half_w = c.scaled_start_width / 2.0

        def band(n: int, cx: float) -> np.ndarray:
            return spaced_band(rng, n, (cx - c.start_depth / 2, cx + c.start_depth / 2), (-half_w, half_w),
                               c.start_spacing)

        p = band(c.n_pursuers, c.pursuer_start_x)
        e = band(c.n_evaders, c.evader_start_x)
        x_lo = c.pursuer_start_x + c.start_depth / 2 + c.obstacle_radius + 1.0
        x_hi = c.evader_start_x - c.start_depth / 2 - c.obstacle_radius - 1.0
        if x_hi <= x_lo:
            x_lo, x_hi = -hx + c.obstacle_radius, hx - c.obstacle_radius
        y_lim = hy - c.obstacle_radius
        o = np.stack([rng.uniform(x_lo, x_hi, size=c.n_obstacles),
                      rng.uniform(-y_lim, y_lim, size=c.n_obstacles)], axis=-1)
        shape = (self.n_intervals, c.n_obstacles)
        speed = rng.uniform(*c.obstacle_speed_range, size=shape)
        heading = rng.uniform(-np.pi, np.pi, size=shape)
        sched = np.stack([speed * np.cos(heading), speed * np.sin(heading)], axis=-1)
        return p, e, o, sched

    # ----------------------------------------------------------------------------------------
    def evader_velocities(self) -> np.ndarray:
        """APF velocities (eq. 38) of the evaders from the current state, (B, J, 2)."""
        rep_pos = np.concatenate([self.p_pos, self.e_pos, self.o_pos], axis=1)
        rep_active = np.concatenate([self.p_active, self.e_active, self._obstacle_on], axis=1)
        mask = rep_active[:, :, None] & self._self_mask_wj[None]            # (B, W, J)
        direction = apf_direction_wj(self.e_pos, self.target, rep_pos, mask, self.config.influence_range)
        return direction * (self.e_vmax[None, :, None] * self.e_active[..., None])

    def step(self, pursuer_velocity: np.ndarray, worlds: np.ndarray | None = None) -> StepEvents:
        """Advance every world by one step dt (or only the worlds in ``worlds``).

        :param pursuer_velocity: (B, I, 2) commanded velocities in the world frame (m/s);
            speeds above v_max are scaled down (eq. 0); inactive pursuers stay put.
        :param worlds: optional (B,) bool, the worlds to advance; the others keep their state to
            the bit (time, velocities and contacts included) and report no events, as if paused.
        """
        c = self.config
        dt = c.dt
        expected = (self.n_worlds, self.n_pursuers, 2)
        vel = np.asarray(pursuer_velocity, dtype=np.float64)
        if vel.shape != expected:
            raise ValueError(f"pursuer_velocity must have shape {expected}, got {vel.shape}")
        if worlds is not None:
            worlds = np.asarray(worlds)
            if worlds.shape != (self.n_worlds,) or worlds.dtype != bool:
                raise ValueError(f"worlds must be a bool mask of shape {(self.n_worlds,)}, got {worlds.dtype} "
                                 f"{worlds.shape}")
        if self.backend != "numpy":
            return self._step_numba(vel, worlds)
        if not np.isfinite(vel).all():
            raise ValueError("pursuer_velocity contains NaN or inf")
        live = self.outcome == ONGOING                                   # (B,)
        paused = None if worlds is None or worlds.all() else ~worlds
        if paused is not None:
            live = live & worlds
        p_move = self.p_active & live[:, None]
        e_vel = self.evader_velocities() * live[:, None, None]
        p_vel = clip_speed(vel, self.p_vmax) * p_move[..., None]
        lo, hi = -self.half_extent, self.half_extent
        self.p_pos = np.clip(self.p_pos + dt * p_vel, lo, hi)
        self.e_pos = np.clip(self.e_pos + dt * e_vel, lo, hi)
        if paused is not None:                       # paused worlds keep their velocities
            p_vel = np.where(paused[:, None, None], self.p_vel, p_vel)
            e_vel = np.where(paused[:, None, None], self.e_vel, e_vel)
        self.p_vel = p_vel
        self.e_vel = e_vel
        self._move_obstacles(live)

        # rules 1-3: captures
        d_pe = pairwise_distance(self.p_pos, self.e_pos)
        eligible = d_pe < self.capture_radius[None, :, None]
        eligible &= p_move[:, :, None]
        eligible &= self.e_active[:, None, :]
        new_capt, captor = resolve_captures(d_pe, eligible)
        if captor.max(initial=-1) >= 0:                                  # any capture this step
            self.e_captured |= new_capt
            self.captured_by = np.where(new_capt, captor, self.captured_by)
            self.e_active &= ~new_capt
            bb, jj = np.nonzero(new_capt)
            self.p_active[bb, captor[bb, jj]] = False
        else:
            self.captured_by = self.captured_by.copy()

        # arrivals
        ax = self.e_pos[..., 0] - self.target[0]
        ay = self.e_pos[..., 1] - self.target[1]
        new_arr = np.sqrt(ax * ax + ay * ay) < c.target_radius
        new_arr &= self.e_active
        new_arr &= live[:, None]
        self.e_arrived |= new_arr
        self.e_active &= ~new_arr
        self.e_vel = self.e_vel * self.e_active[..., None]
        self.p_vel = self.p_vel * self.p_active[..., None]

        coll, new_coll = self._new_contacts(p_move, paused)
        self.collisions += new_coll
        self.t = self.t + live

        # rules 4-5: outcome
        half = self.n_evaders / 2.0
        n_capt = self.e_captured.sum(axis=1)
        n_arr = self.e_arrived.sum(axis=1)
        p_win = n_capt > half
        e_win = n_arr > half
        none_left = ~self.e_active.any(axis=1)
        timeout = self.t >= c.max_steps
        decided = live & (p_win | e_win | none_left | timeout)          # rule 5 decides at T_l
        truncated = np.zeros_like(decided)
        outcome = np.where(e_win, EVADERS_WIN,
                           np.where(p_win | ((none_left | timeout) & (n_arr <= half)), PURSUERS_WIN, ONGOING))
        self.outcome = np.where(live, outcome, self.outcome)
        return StepEvents(new_captures=new_capt, captured_by=self.captured_by.copy(), new_arrivals=new_arr,
                          pursuer_collisions=coll, new_collisions=new_coll, terminated=decided,
                          truncated=truncated, outcome=self.outcome.copy())

    def _step_numba(self, vel: np.ndarray, worlds: np.ndarray | None = None) -> StepEvents:
        """:meth:`step` through the compiled kernel (same trajectory as the numpy path)."""
        src = (self.capture_radius, self.p_vmax, self.e_vmax, self.target, self.half_extent)
        cf = self._constants_from
        if (not cf or src[0] is not cf[0] or src[1] is not cf[1] or src[2] is not cf[2] or src[3] is not cf[3]
                or src[4] is not cf[4]):
            c = self.config                      # packed once, again only if an array was replaced
            self._constants = _NUMBA.pack_constants(
                *(np.asarray(a, dtype=np.float64) for a in src), c.dt, c.influence_range, c.target_radius,
                c.agent_radius, c.obstacle_radius, c.obstacle_interval, c.max_steps)
            self._constants_from = src
        b, i, j = self.n_worlds, self.n_pursuers, self.n_evaders
        n_p_pos, n_p_vel = np.empty_like(self.p_pos), np.empty_like(self.p_vel)
        n_e_pos, n_e_vel = np.empty_like(self.e_pos), np.empty_like(self.e_vel)
        n_o_pos, n_o_vel = np.empty_like(self.o_pos), np.empty_like(self.o_vel)
        n_captured_by, n_t, n_outcome = (np.empty_like(self.captured_by), np.empty_like(self.t),
                                         np.empty_like(self.outcome))
        new_capt, new_arr = np.empty((b, j), dtype=bool), np.empty((b, j), dtype=bool)
        coll = np.empty((b, i), dtype=np.int64)
        new_coll = np.empty(b, dtype=np.int64)
        terminated, truncated = np.empty(b, dtype=bool), np.empty(b, dtype=bool)
        ok = self._kernel(
            self.p_pos, self.p_vel, self.e_pos, self.e_vel, self.o_pos, self.o_vel, self.o_schedule,
            self.p_active, self.e_active, self.e_captured, self.e_arrived, self.captured_by, self.t,
            self.outcome, self.collisions, self.pp_contact, self.po_contact, self._all_worlds if worlds is None
            else worlds, vel, self._constants, n_p_pos,
            n_p_vel, n_e_pos, n_e_vel, n_o_pos, n_o_vel, n_captured_by, n_t, n_outcome, new_capt, new_arr, coll,
            new_coll, terminated, truncated)
        if not ok:
            raise ValueError("pursuer_velocity contains NaN or inf")
        self.p_pos, self.p_vel, self.e_pos, self.e_vel = n_p_pos, n_p_vel, n_e_pos, n_e_vel
        self.o_pos, self.o_vel = n_o_pos, n_o_vel
        self.captured_by, self.t, self.outcome = n_captured_by, n_t, n_outcome
        return StepEvents(new_captures=new_capt, captured_by=n_captured_by.copy(), new_arrivals=new_arr,
                          pursuer_collisions=coll, new_collisions=new_coll, terminated=terminated,
                          truncated=truncated, outcome=n_outcome.copy())

    def _move_obstacles(self, live: np.ndarray) -> None:
        if self.n_obstacles == 0:
            return
        c = self.config
        boundary = (self.t % c.obstacle_interval == 0) & (self.t > 0) & live
        if boundary.any():
            interval = np.minimum(self.t // c.obstacle_interval, self.n_intervals - 1)
            scheduled = self.o_schedule[self._world_index, interval]
            self.o_vel = np.where(boundary[:, None, None], scheduled, self.o_vel)
        pos = self.o_pos + c.dt * self.o_vel * live[:, None, None]
        lim = self._obstacle_lim
        over, under = pos > lim, pos < -lim
        pos = np.where(over, 2 * lim - pos, np.where(under, -2 * lim - pos, pos))
        self.o_vel = np.where(over | under, -self.o_vel, self.o_vel)
        self.o_pos = pos

    def contacts(self, movers: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Pairs touching now: pursuer pairs ``(B, I, I)`` (symmetric, both active) closer than
        2 rho_u, and pursuer-obstacle pairs ``(B, I, K)`` (pursuer active) closer than rho_u + rho_o.

        :param movers: (B, I) bool, also required of the pursuers (the step passes the ones that
            moved in a live world); default all.
        """
        c = self.config
        on = self.p_active if movers is None else self.p_active & movers
        d_pp = pairwise_distance(self.p_pos, self.p_pos)
        pp = on[:, :, None] & on[:, None, :] & (d_pp < 2 * c.agent_radius)
        np.einsum("bii->bi", pp)[...] = False
        po = on[:, :, None] & (pairwise_distance(self.p_pos, self.o_pos) < c.agent_radius + c.obstacle_radius)
        return pp, po

    def count_collisions(self) -> np.ndarray:
        """Current contacts of each active pursuer (with active pursuers and obstacles), (B, I)."""
        pp, po = self.contacts()
        return pp.sum(axis=2) + po.sum(axis=2)

    def _new_contacts(self, movers: np.ndarray, paused: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Contacts that start this step: per pursuer (B, I) and in all (B,), a pair counted once;
        the contact state is updated (not in ``paused`` worlds)."""
        pp, po = self.contacts(movers)
        if paused is not None:
            pp = np.where(paused[:, None, None], self.pp_contact, pp)
            po = np.where(paused[:, None, None], self.po_contact, po)
        new_pp, new_po = pp & ~self.pp_contact, po & ~self.po_contact
        self.pp_contact, self.po_contact = pp, po
        per_pursuer = new_pp.sum(axis=2) + new_po.sum(axis=2)
        return per_pursuer, new_pp.sum(axis=(1, 2)) // 2 + new_po.sum(axis=(1, 2))

    # ----------------------------------------------------------------------------------------
    def state_dict(self) -> dict[str, np.ndarray]:
        """A copy of the state arrays (for rendering and tests)."""
        keys = ("p_pos", "p_vel", "e_pos", "e_vel", "o_pos", "o_vel", "p_active", "e_active",
                "e_captured", "e_arrived", "captured_by", "t", "outcome", "collisions", "pp_contact", "po_contact")
        return {k: getattr(self, k).copy() for k in keys}

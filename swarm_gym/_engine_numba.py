"""Compiled step of :class:`swarm_gym.engine.SwarmEngine` (optional, needs numba).

One call advances all B worlds; per world it runs the same operations, in the same order and
with the same floating-point expressions, as the numpy path of ``engine.py``: APF evaders
(eq. 38), first-order moves (eq. 13_1) clipped to the arena (eq. 0), obstacle moves with
reflection, captures (rules 1-3: matched in rounds, each evader claims its nearest free
pursuer, each pursuer keeps its nearest claimant, then completed to a maximum matching by the
engine's own :func:`~swarm_gym.geometry.augment_matching`, compiled), arrivals, contact onsets as
collisions and the outcome (rules 4-5). Distances are compared as ``sqrt(dx * dx + dy * dy)``
and the repulsion sum of eq. 38 is accumulated in repulsor order, so both paths give bit-identical trajectories
(``tests/test_engine_speedpath.py`` checks it).

Compiled with ``cache=True``: the first use on a machine compiles once (seconds) and later
processes load the cached machine code.
"""

from __future__ import annotations

import math
import types

import numpy as np
from numba import njit, prange

from swarm_gym.geometry import augment_matching

_augment = njit(cache=True, nogil=True)(augment_matching)


def pack_constants(capture_radius, p_vmax, e_vmax, target, half_extent, dt, influence_range, target_radius,
                   agent_radius, obstacle_radius, obstacle_interval, max_steps):
    """The scenario's constants as one float64 vector (one kernel argument instead of twelve)."""
    head = [dt, influence_range * influence_range, target_radius, agent_radius, obstacle_radius,
            obstacle_interval, max_steps, half_extent[0], half_extent[1], target[0], target[1]]
    return np.concatenate([np.asarray(head, dtype=np.float64), capture_radius, p_vmax, e_vmax])


# d2 >= r * r * _SQ_MARGIN implies sqrt(d2) >= r whatever the rounding, so a distance test
# ``sqrt(d2) < r`` needs the square root only below that bound (the result is unchanged).
_SQ_MARGIN = 1.0 + 1e-9


def _step_worlds(p_pos, p_vel, e_pos, e_vel, o_pos, o_vel, o_schedule, p_active, e_active, e_captured,
                e_arrived, captured_by, t, outcome, collisions, pp_contact, po_contact, step_mask, vel_cmd, consts,
                n_p_pos, n_p_vel, n_e_pos, n_e_vel, n_o_pos, n_o_vel, n_captured_by, n_t, n_outcome, new_capt, new_arr,
                coll, new_coll, terminated, truncated):  # pragma: no cover
    """Advance every world by one step; returns False (and changes nothing) on a non-finite command.

    ``consts`` comes from :func:`pack_constants`. Arrays named ``n_*`` receive the new state
    (the numpy path replaces those arrays each step); the boolean masks, the contact states and
    ``collisions`` are updated in place. Worlds where ``step_mask`` is False are paused: their new
    state is a copy of the old and they report no events.
    """
    n_b, n_i = p_pos.shape[0], p_pos.shape[1]
    n_j, n_k = e_pos.shape[1], o_pos.shape[1]
    n_int = o_schedule.shape[1]
    for b in range(n_b):
        for i in range(n_i):
            if not (math.isfinite(vel_cmd[b, i, 0]) and math.isfinite(vel_cmd[b, i, 1])):
                return False
    dt, influence_r2, target_radius = consts[0], consts[1], consts[2]
    agent_radius, obstacle_radius = consts[3], consts[4]
    obstacle_interval, max_steps = np.int64(consts[5]), np.int64(consts[6])
    hx, hy, tx, ty = consts[7], consts[8], consts[9], consts[10]
    capture_radius = consts[11:11 + n_i]
    p_vmax = consts[11 + n_i:11 + 2 * n_i]
    e_vmax = consts[11 + 2 * n_i:11 + 2 * n_i + n_j]
    olx, oly = hx - obstacle_radius, hy - obstacle_radius
    coll_pp = 2 * agent_radius
    coll_po = agent_radius + obstacle_radius
    coll_pp2 = coll_pp * coll_pp * _SQ_MARGIN
    coll_po2 = coll_po * coll_po * _SQ_MARGIN
    half = n_j / 2.0
    # work space, one slice per world (the worlds may run on different threads)
    p_move_all = np.empty((n_b, n_i), dtype=np.bool_)
    d_pe_all = np.empty((n_b, n_i, n_j))
    elig_all = np.empty((n_b, n_i, n_j), dtype=np.bool_)
    best_p_all = np.empty((n_b, n_j), dtype=np.int64)
    best_e_all = np.empty((n_b, n_i), dtype=np.int64)
    best_d_all = np.empty((n_b, n_i))
    elig0_all = np.empty((n_b, n_i, n_j), dtype=np.bool_)
    captor_all = np.empty((n_b, n_j), dtype=np.int64)
    target_all = np.empty((n_b, n_i), dtype=np.int64)
    for b in prange(n_b):
        if not step_mask[b]:
            for i in range(n_i):
                coll[b, i] = 0
                for a in range(2):
                    n_p_pos[b, i, a], n_p_vel[b, i, a] = p_pos[b, i, a], p_vel[b, i, a]
            for j in range(n_j):
                new_capt[b, j], new_arr[b, j] = False, False
                n_captured_by[b, j] = captured_by[b, j]
                for a in range(2):
                    n_e_pos[b, j, a], n_e_vel[b, j, a] = e_pos[b, j, a], e_vel[b, j, a]
            for k in range(n_k):
                for a in range(2):
                    n_o_pos[b, k, a], n_o_vel[b, k, a] = o_pos[b, k, a], o_vel[b, k, a]
            n_t[b], n_outcome[b], new_coll[b] = t[b], outcome[b], 0
            terminated[b], truncated[b] = False, False
            continue
        p_move, d_pe, elig = p_move_all[b], d_pe_all[b], elig_all[b]
        best_p, best_e, best_d = best_p_all[b], best_e_all[b], best_d_all[b]
        live = outcome[b] == 0
        livef = 1.0 if live else 0.0
        # --- evaders' APF direction (eq. 38) from the positions at the start of the step
        for j in range(n_j):
            ex, ey = e_pos[b, j, 0], e_pos[b, j, 1]
            ttx, tty = tx - ex, ty - ey
            dist_t = math.sqrt(ttx * ttx + tty * tty)
            den = max(dist_t, 1e-9)
            ax, ay = ttx / den, tty / den
            rx, ry = 0.0, 0.0
            for w in range(n_i):
                if p_active[b, w]:
                    dx, dy = ex - p_pos[b, w, 0], ey - p_pos[b, w, 1]
                    d2 = dx * dx + dy * dy
                    if d2 < influence_r2 and d2 > 0.0:
                        inv = 1.0 / d2
                        rx += dx * inv
                        ry += dy * inv
            for w in range(n_j):
                if w != j and e_active[b, w]:
                    dx, dy = ex - e_pos[b, w, 0], ey - e_pos[b, w, 1]
                    d2 = dx * dx + dy * dy
                    if d2 < influence_r2 and d2 > 0.0:
                        inv = 1.0 / d2
                        rx += dx * inv
                        ry += dy * inv
            for w in range(n_k):
                dx, dy = ex - o_pos[b, w, 0], ey - o_pos[b, w, 1]
                d2 = dx * dx + dy * dy
                if d2 < influence_r2 and d2 > 0.0:
                    inv = 1.0 / d2
                    rx += dx * inv
                    ry += dy * inv
            vx, vy = ax + rx, ay + ry
            norm = math.sqrt(vx * vx + vy * vy)
            if norm > 1e-9:
                den = max(norm, 1e-9)
                vx, vy = vx / den, vy / den
            else:
                vx, vy = 0.0, 0.0
            s = e_vmax[j] * (1.0 if e_active[b, j] else 0.0)
            vx, vy = vx * s * livef, vy * s * livef
            n_e_vel[b, j, 0], n_e_vel[b, j, 1] = vx, vy
            n_e_pos[b, j, 0] = min(max(ex + dt * vx, -hx), hx)
            n_e_pos[b, j, 1] = min(max(ey + dt * vy, -hy), hy)
        # --- pursuers: speed cap (eq. 0) and move (eq. 13_1)
        for i in range(n_i):
            p_move[i] = p_active[b, i] and live
            mv = 1.0 if p_move[i] else 0.0
            cx, cy = vel_cmd[b, i, 0], vel_cmd[b, i, 1]
            speed = math.sqrt(cx * cx + cy * cy)
            f = p_vmax[i] / max(speed, 1e-12) if speed > p_vmax[i] else 1.0
            vx, vy = cx * f * mv, cy * f * mv
            n_p_vel[b, i, 0], n_p_vel[b, i, 1] = vx, vy
            n_p_pos[b, i, 0] = min(max(p_pos[b, i, 0] + dt * vx, -hx), hx)
            n_p_pos[b, i, 1] = min(max(p_pos[b, i, 1] + dt * vy, -hy), hy)
        # --- obstacles: scheduled velocity at interval boundaries, reflection at the walls
        tb = t[b]
        boundary = (tb % obstacle_interval == 0) and tb > 0 and live
        interval = min(tb // obstacle_interval, n_int - 1)
        for k in range(n_k):
            for a in range(2):
                v = o_schedule[b, interval, k, a] if boundary else o_vel[b, k, a]
                pos = o_pos[b, k, a] + dt * v * livef
                lim = olx if a == 0 else oly
                if pos > lim:
                    pos = 2 * lim - pos
                    v = -v
                elif pos < -lim:
                    pos = -2 * lim - pos
                    v = -v
                n_o_pos[b, k, a] = pos
                n_o_vel[b, k, a] = v
        # --- rules 1-3: captures
        n_elig = 0
        for i in range(n_i):
            px, py = n_p_pos[b, i, 0], n_p_pos[b, i, 1]
            r = capture_radius[i]
            r2 = r * r * _SQ_MARGIN
            for j in range(n_j):
                elig[i, j] = False
                if p_move[i] and e_active[b, j]:
                    dx, dy = px - n_e_pos[b, j, 0], py - n_e_pos[b, j, 1]
                    d2 = dx * dx + dy * dy
                    if d2 < r2:                  # sqrt(d2) >= r otherwise: skip the sqrt
                        d = math.sqrt(d2)
                        if d < r:
                            d_pe[i, j] = d
                            elig[i, j] = True
                            n_elig += 1
        for j in range(n_j):
            new_capt[b, j] = False
            n_captured_by[b, j] = captured_by[b, j]
        elig0 = elig0_all[b]
        for i in range(n_i):
            for j in range(n_j):
                elig0[i, j] = elig[i, j]
        while n_elig > 0:
            for j in range(n_j):
                best_p[j] = -1
                bd = np.inf
                for i in range(n_i):
                    if elig[i, j] and d_pe[i, j] < bd:
                        bd = d_pe[i, j]
                        best_p[j] = i
            for i in range(n_i):
                best_e[i] = -1
                best_d[i] = np.inf
            for j in range(n_j):
                i = best_p[j]
                if i >= 0 and d_pe[i, j] < best_d[i]:
                    best_d[i] = d_pe[i, j]
                    best_e[i] = j
            for i in range(n_i):
                j = best_e[i]
                if j < 0:
                    continue
                new_capt[b, j] = True
                n_captured_by[b, j] = i
                for jj in range(n_j):
                    if elig[i, jj]:
                        elig[i, jj] = False
                        n_elig -= 1
                for ii in range(n_i):
                    if elig[ii, j]:
                        elig[ii, j] = False
                        n_elig -= 1
        # an uncaptured evader still in range (of a busy pursuer): complete to a maximum matching
        left = False
        for j in range(n_j):
            if not new_capt[b, j]:
                for i in range(n_i):
                    if elig0[i, j]:
                        left = True
        if left:
            captor, target = captor_all[b], target_all[b]
            for i in range(n_i):
                target[i] = -1
            for j in range(n_j):
                captor[j] = -1
                if new_capt[b, j]:
                    captor[j] = n_captured_by[b, j]
                    target[captor[j]] = j
            if _augment(elig0, captor, target) > 0:
                for j in range(n_j):
                    if captor[j] >= 0:
                        new_capt[b, j] = True
                        n_captured_by[b, j] = captor[j]
        for j in range(n_j):
            if new_capt[b, j]:
                e_captured[b, j] = True
                e_active[b, j] = False
                p_active[b, n_captured_by[b, j]] = False
        # --- arrivals
        n_capt, n_arr, any_active = 0, 0, False
        for j in range(n_j):
            dx, dy = n_e_pos[b, j, 0] - tx, n_e_pos[b, j, 1] - ty
            arr = e_active[b, j] and math.sqrt(dx * dx + dy * dy) < target_radius
            new_arr[b, j] = arr
            if arr:
                e_arrived[b, j] = True
                e_active[b, j] = False
            if not e_active[b, j]:
                n_e_vel[b, j, 0] *= 0.0
                n_e_vel[b, j, 1] *= 0.0
            else:
                any_active = True
            n_capt += e_captured[b, j]
            n_arr += e_arrived[b, j]
        # --- collisions: contacts that start this step (a pursuer pair counts once)
        total = 0
        for i in range(n_i):
            coll[b, i] = 0
            if not p_active[b, i]:
                n_p_vel[b, i, 0] *= 0.0
                n_p_vel[b, i, 1] *= 0.0
        for i in range(n_i):
            on_i = p_active[b, i] and p_move[i]
            px, py = n_p_pos[b, i, 0], n_p_pos[b, i, 1]
            for i2 in range(i + 1, n_i):
                touch = False
                if on_i and p_active[b, i2] and p_move[i2]:
                    dx, dy = px - n_p_pos[b, i2, 0], py - n_p_pos[b, i2, 1]
                    d2 = dx * dx + dy * dy
                    touch = d2 < coll_pp2 and math.sqrt(d2) < coll_pp
                if touch and not pp_contact[b, i, i2]:
                    coll[b, i] += 1
                    coll[b, i2] += 1
                    total += 1
                pp_contact[b, i, i2] = touch
                pp_contact[b, i2, i] = touch
            for k in range(n_k):
                touch = False
                if on_i:
                    dx, dy = px - n_o_pos[b, k, 0], py - n_o_pos[b, k, 1]
                    d2 = dx * dx + dy * dy
                    touch = d2 < coll_po2 and math.sqrt(d2) < coll_po
                if touch and not po_contact[b, i, k]:
                    coll[b, i] += 1
                    total += 1
                po_contact[b, i, k] = touch
        new_coll[b] = total
        collisions[b] += total
        # --- rules 4-5: outcome
        tn = tb + (1 if live else 0)
        n_t[b] = tn
        p_win = n_capt > half
        e_win = n_arr > half
        none_left = not any_active
        timeout = tn >= max_steps
        decided = live and (p_win or e_win or none_left or timeout)     # rule 5 decides at T_l
        terminated[b] = decided
        truncated[b] = False
        if not live:
            n_outcome[b] = outcome[b]
        elif e_win:
            n_outcome[b] = -1
        elif p_win or ((none_left or timeout) and n_arr <= half):
            n_outcome[b] = 1
        else:
            n_outcome[b] = 0
    return True


def _renamed(fn, name):
    """A copy of ``fn`` under another name: numba's on-disk cache is keyed by the function's
    qualified name, so the two builds below must not share one."""
    out = types.FunctionType(fn.__code__, fn.__globals__, name, fn.__defaults__, fn.__closure__)
    out.__qualname__ = name
    return out


# The serial step, and the same source with the worlds spread over numba's threads (for large
# batches on idle cores; slower than the serial step on a busy machine). Both cached on disk.
step_worlds = njit(cache=True, nogil=True)(_step_worlds)
step_worlds_parallel = njit(cache=True, nogil=True, parallel=True)(_renamed(_step_worlds, "_step_worlds_parallel"))

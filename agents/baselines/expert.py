"""Expert-system baseline (paper Sec. V-B 1): a fuzzy rule base for allocation and a finite-state
machine of motion rules, after Hou et al.'s hierarchical FSM / event-condition-action framework
[hou2023hierarchical].

Results: see the calibration tables of docs/calibration.md (a docstring carries no numbers).
"""

from __future__ import annotations

import numpy as np

from agents.baselines.common import check_positive, repulsion, unit
from swarm_gym.engine import SwarmEngine
from swarm_gym.geometry import pairwise_distance
from swarm_gym.policies import ReallocatingPolicy, _checked_allocation, lead_point

#: motion states of the finite-state machine
GUARD, INTERCEPT, CHASE = 0, 1, 2

#: the knowledge base of allocation: suitability of a pursuer for an evader, by the pursuer's
#: aspect on the evader's route to the target (rows: ahead, abeam, behind) and the distance
#: between them (columns: near, medium, far)
SUITABILITY = np.array([[1.00, 0.85, 0.60],
                        [0.80, 0.50, 0.25],
                        [0.50, 0.15, 0.05]])


def _ramp(x: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Membership rising linearly from 0 at ``lo`` to 1 at ``hi`` (falling when ``lo > hi``)."""
    return np.clip((x - lo) / (hi - lo), 0.0, 1.0)


def route_geometry(engine: SwarmEngine, sel: slice | np.ndarray = slice(None)) -> tuple[np.ndarray, ...]:
    """The pursuers' situation on each evader's route to the target.

    :return: ``along`` (W, I, J): coordinate of the pursuer along the route (0 at the evader,
        positive towards the target); ``lateral`` (W, I, J): its distance from the route line;
        ``route_len`` (W, J): the evader's distance to the target; ``route_dir`` (W, J, 2).
    """
    e_pos = engine.e_pos[sel]
    to_target = engine.target - e_pos
    route_len = np.sqrt(np.sum(to_target * to_target, axis=-1))
    route_dir = unit(to_target)
    rel = engine.p_pos[sel][:, :, None, :] - e_pos[:, None, :, :]                     # (W, I, J, 2)
    along = np.sum(rel * route_dir[:, None], axis=-1)
    lateral = np.abs(rel[..., 0] * route_dir[:, None, :, 1] - rel[..., 1] * route_dir[:, None, :, 0])
    return along, lateral, route_len, route_dir


def fuzzy_suitability(engine: SwarmEngine, sel: slice | np.ndarray = slice(None), near: float = 3.0,
                      medium: float = 8.0, far: float = 15.0) -> np.ndarray:
    """Fuzzy matching of every pursuer-evader situation to the rule base, (W, I, J) in [0, 1].

    Memberships: aspect from the cosine ``c`` of the angle between the evader's route and the
    pursuer (ahead: 1 at ``c >= 0.7``; abeam: a triangle peaking at ``c = 0``; behind: 1 at
    ``c <= -0.7``) and distance (near / medium / far, triangles on ``near < medium < far``).
    Each of the 9 rules of :data:`SUITABILITY` fires with the minimum of its two memberships;
    the suitability is their weighted mean (a zero-order Sugeno inference), times a reachability
    membership: 1 when the pursuer reaches the route well before the evader passes, 0 when it is
    hopelessly late.
    """
    along, lateral, _, _ = route_geometry(engine, sel)
    d = pairwise_distance(engine.p_pos[sel], engine.e_pos[sel])
    cos = along / np.maximum(d, 1e-9)
    aspect = np.stack([_ramp(cos, 0.0, 0.7), 1.0 - np.abs(np.clip(cos / 0.7, -1.0, 1.0)),
                       _ramp(cos, 0.0, -0.7)], axis=-1)                                   # (W, I, J, 3)
    dist = np.stack([_ramp(d, medium, near), np.minimum(_ramp(d, near, medium), _ramp(d, far, medium)),
                     _ramp(d, medium, far)], axis=-1)
    fire = np.minimum(aspect[..., :, None], dist[..., None, :])                          # (W, I, J, 3, 3)
    score = np.sum(fire * SUITABILITY, axis=(-2, -1)) / np.maximum(np.sum(fire, axis=(-2, -1)), 1e-12)
    # reachability: the pursuer's time to the route against the evader's time to that point
    t_p = np.maximum(lateral - engine.capture_radius[None, :, None], 0.0) / engine.p_vmax[None, :, None]
    t_e = np.maximum(along, 0.0) / engine.e_vmax[None, None, :]
    reach = np.where(along > 0.0, _ramp(t_e - t_p, -4.0, 2.0), 1.0)
    return score * reach


def rule_based_allocation(engine: SwarmEngine, worlds: np.ndarray | None = None, min_suitability: float = 0.05,
                          critical_time: float = 12.0) -> np.ndarray:
    """The allocation rules, fired in order of threat.

    Threat of an evader: its time to the target at full speed (the sooner, the higher).

    - Rule A1 (cover): the evaders, most threatening first, each take the most suitable free
      pursuer (suitability above ``min_suitability``).
    - Rule A2 (reinforce): evaders that will arrive within ``critical_time`` seconds, most
      threatening first, take a second free pursuer if one is suitable.
    - Rule A3 (support): every pursuer still free joins the evader it suits best.

    One decision per evader per rule, each vectorized over worlds (the loop is over J).

    :return: (W, I) int, evader per pursuer, -1 for inactive pursuers or when no evader is active.
    """
    sel = slice(None) if worlds is None else np.asarray(worlds, dtype=np.int64)
    p_act, e_act = engine.p_active[sel], engine.e_active[sel]
    suit = np.where(p_act[:, :, None] & e_act[:, None, :], fuzzy_suitability(engine, sel), -1.0)
    n_w, n_i, n_j = suit.shape
    to_target = np.sqrt(np.sum((engine.target - engine.e_pos[sel]) ** 2, axis=-1))
    t_arrive = np.where(e_act, to_target / engine.e_vmax[None, :], np.inf)                # (W, J)
    order = np.argsort(t_arrive, axis=1, kind="stable")
    alloc = np.full((n_w, n_i), -1, dtype=np.int64)
    free = p_act.copy()
    w_idx = np.arange(n_w)
    for rule in ("cover", "reinforce"):
        for rank in range(n_j):
            j = order[:, rank]
            cand = np.where(free, suit[w_idx, :, j], -1.0)                                # (W, I)
            i = np.argmax(cand, axis=1)
            ok = (cand[w_idx, i] > min_suitability) & e_act[w_idx, j]
            if rule == "reinforce":
                ok &= t_arrive[w_idx, j] < critical_time
            alloc[w_idx[ok], i[ok]] = j[ok]
            free[w_idx[ok], i[ok]] = False
    best = np.argmax(suit, axis=2)
    support = free & e_act.any(axis=1, keepdims=True)
    return np.where(support, best, alloc)


def motion_states(engine: SwarmEngine, allocation: np.ndarray, chase_range: float = 3.0,
                  on_route: float = 0.5) -> np.ndarray:
    """The finite-state machine's state of every pursuer, (B, I) in {GUARD, INTERCEPT, CHASE}.

    Transitions: no active target -> GUARD; ahead of the target on its route, farther than
    ``chase_range`` and off the route by more than ``on_route`` capture radii -> INTERCEPT;
    otherwise (near, on the route, abeam or behind) -> CHASE.
    """
    alloc = _checked_allocation(engine, allocation)
    safe = np.maximum(alloc, 0)
    has = (alloc >= 0) & np.take_along_axis(engine.e_active, safe, axis=1) & engine.p_active
    along, lateral, route_len, _ = route_geometry(engine)
    pick = safe[..., None]
    s = np.take_along_axis(along, pick, axis=2)[..., 0]
    lat = np.take_along_axis(lateral, pick, axis=2)[..., 0]
    d = np.take_along_axis(pairwise_distance(engine.p_pos, engine.e_pos), pick, axis=2)[..., 0]
    ahead = (s > 0.0) & (s < np.take_along_axis(route_len, safe, axis=1))
    intercept = ahead & (d > chase_range) & (lat > on_route * engine.capture_radius[None, :])
    return np.where(~has, GUARD, np.where(intercept, INTERCEPT, CHASE))


class ExpertSystem(ReallocatingPolicy):
    """Rule-based swarm confrontation, after Hou et al.'s hierarchical decision framework for
    multi-UCAV confrontation (finite-state machine + event-condition-action rules)
    [hou2023hierarchical] (paper Sec. V-B 1).

    Allocation (events: every H steps, and when a target leaves play): the situation of every
    pursuer-evader pair is fuzzy-matched to the knowledge base (:func:`fuzzy_suitability`) and
    the allocation rules fire in order of threat (:func:`rule_based_allocation`). Motion: each
    pursuer's state machine (:func:`motion_states`) picks a motion rule every step: GUARD the
    target, INTERCEPT (step onto the evader's route), CHASE (lead pursuit,
    :func:`~swarm_gym.policies.lead_point`), with an AVOID overlay that repels the pursuer from
    obstacles and from its neighbours inside twice their threat zones (eqs. 11-12).

    What is simplified: the rule base is hand-written here for this world (the reference's
    knowledge base is for air combat and is not published); fuzzy matching is a zero-order
    Sugeno inference over two inputs; the events are the interaction period and target losses.
    Cost per re-allocation: 2 J sequential rule decisions vectorized over worlds; per step: the
    state machine and the overlay, (B, I, J) and (B, I, I + K) arrays.

    :param horizon: H, steps between two allocations (default: the scenario's interaction_step).
    :param refresh_on_loss: also re-allocate a world when one of its targets leaves play.
    :param chase_range: distance (m) below which a pursuer always chases.
    :param guard_radius: distance (m) from the target at which a pursuer without a target guards.
    :param avoid_gain: weight of the AVOID overlay against the unit heading of the motion rule.
    """

    def __init__(self, horizon: int | None = None, refresh_on_loss: bool = True, chase_range: float = 3.0,
                 guard_radius: float = 4.0, avoid_gain: float = 0.3) -> None:
        super().__init__(horizon, refresh_on_loss)
        self.chase_range = check_positive("chase_range", chase_range, allow_zero=True)
        self.guard_radius = check_positive("guard_radius", guard_radius, allow_zero=True)
        self.avoid_gain = check_positive("avoid_gain", avoid_gain, allow_zero=True)

    def _allocate_worlds(self, engine: SwarmEngine, worlds: np.ndarray) -> np.ndarray:
        return rule_based_allocation(engine, worlds)

    def aim_points(self, engine: SwarmEngine, allocation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The motion rule of each pursuer's state: (aim points (B, I, 2), states (B, I))."""
        state = motion_states(engine, allocation, self.chase_range)
        safe = np.maximum(allocation, 0)[..., None]
        e_pos = np.take_along_axis(engine.e_pos, safe, axis=1)
        e_vel = np.take_along_axis(engine.e_vel, safe, axis=1)
        route = unit(engine.target - e_pos)
        foot = e_pos + route * np.sum((engine.p_pos - e_pos) * route, axis=-1, keepdims=True)
        chase = engine.p_pos + lead_point(e_pos - engine.p_pos, e_vel)
        d_t = np.where(engine.e_active, np.sum((engine.e_pos - engine.target) ** 2, axis=-1), np.inf)
        threat = engine.e_pos[np.arange(engine.n_worlds), np.argmin(d_t, axis=1)]            # (B, 2)
        guard = engine.target + self.guard_radius * unit(threat - engine.target)
        guard = np.where(engine.e_active.any(axis=1)[:, None], guard, engine.target)
        aim = np.where((state == INTERCEPT)[..., None], foot, chase)
        aim = np.where((state == GUARD)[..., None], guard[:, None, :], aim)
        return aim, state

    def __call__(self, engine: SwarmEngine) -> np.ndarray:
        alloc = self.allocate(engine)
        aim, _ = self.aim_points(engine, alloc)
        c = engine.config
        heading = unit(aim - engine.p_pos)
        if self.avoid_gain > 0.0:
            zone_o = c.agent_radius + c.obstacle_radius + c.d_thr
            zone_n = 2.0 * c.agent_radius + c.d_thr
            rep = repulsion(engine.p_pos, engine.o_pos, np.ones(engine.o_pos.shape[:2], dtype=bool), 2.0 * zone_o)
            rep = rep + repulsion(engine.p_pos, engine.p_pos, engine.p_active, 2.0 * zone_n, exclude_self=True)
            heading = unit(heading + self.avoid_gain * rep)
        moving = engine.p_active & ~((alloc < 0) & (np.sum((aim - engine.p_pos) ** 2, axis=-1) < 0.01))
        return heading * (engine.p_vmax[None, :, None] * moving[..., None])

"""Reward functions of the paper as pure, vectorized numpy functions.

Every function broadcasts over leading batch dimensions (worlds, pursuers, evaders), so the
same code serves one world and a batch of worlds. Equation numbers are the paper's.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

ArrayLike = np.ndarray | float


def capture_probability(capture_radius: ArrayLike, distance: ArrayLike) -> np.ndarray:
    """Eq. 41: q_ij = rho_c,i / (rho_c,i + ||p_i - p_j||)."""
    capture_radius = np.asarray(capture_radius, dtype=np.float64)
    return capture_radius / (capture_radius + np.asarray(distance, dtype=np.float64))


def joint_capture_probability(q: np.ndarray, allocation: np.ndarray) -> np.ndarray:
    """Eq. 42: q-bar_j = 1 - prod_{i : x_ij = 1} (1 - q_ij).

    :param q: capture probabilities, shape (..., I, J).
    :param allocation: allocation matrix x_ij (bool or 0/1), shape (..., I, J).
    :return: joint capture probability per evader, shape (..., J).
    """
    miss = np.where(np.asarray(allocation, dtype=bool), 1.0 - q, 1.0)
    return 1.0 - np.prod(miss, axis=-2)


def effectiveness(q: np.ndarray, allocation: np.ndarray, evader_vmax: np.ndarray) -> np.ndarray:
    """Eq. 43: E([x_ij]) = sum_j q-bar_j * ||v||_max,j, shape (...)."""
    return np.sum(joint_capture_probability(q, allocation) * evader_vmax, axis=-1)


def local_allocation_reward(effectiveness_after: ArrayLike, effectiveness_before: ArrayLike) -> np.ndarray:
    """Eq. 44: r_allo,1 = E([x~_ij]) - E([x_ij])."""
    return np.asarray(effectiveness_after, dtype=np.float64) - np.asarray(effectiveness_before)


def global_allocation_reward(final_effectiveness: ArrayLike, n_pursuers: ArrayLike) -> np.ndarray:
    """Eq. 45: r_allo,2 = E([x_f]) / I."""
    return np.asarray(final_effectiveness, dtype=np.float64) / np.asarray(n_pursuers, dtype=np.float64)


def static_allocation_reward(r_local: ArrayLike, r_global: ArrayLike, w1: float) -> np.ndarray:
    """Eq. 4: r_allo = w1 * r_allo,1 + (1 - w1) * r_allo,2."""
    return w1 * np.asarray(r_local, dtype=np.float64) + (1.0 - w1) * np.asarray(r_global)


def intrinsic_reward(distance: ArrayLike, capture_radius: ArrayLike, r_a: float,
                     aim_distance: ArrayLike | None = None) -> np.ndarray:
    """Eq. 9: r_int = -||p_i - p_j|| / rho_c,i, plus r_a when within the capture radius.

    :param aim_distance: the distance in the first term instead of ``distance`` (the route's,
        :func:`route_distance`); the capture bonus still tests ``distance``.
    """
    distance = np.asarray(distance, dtype=np.float64)
    capture_radius = np.asarray(capture_radius, dtype=np.float64)
    aim = distance if aim_distance is None else np.asarray(aim_distance, dtype=np.float64)
    return -aim / capture_radius + np.where(distance < capture_radius, r_a, 0.0)


def unit(vec: np.ndarray) -> np.ndarray:
    """``vec / |vec|`` along the last axis (zero where ``vec`` is zero)."""
    n = np.sqrt(np.sum(vec * vec, axis=-1, keepdims=True))
    return np.where(n > 1e-12, vec / np.maximum(n, 1e-12), 0.0)


def route_intercept(pos: np.ndarray, evader: np.ndarray, target: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The pursuer's place on its evader's straight route to the defended target (the
    interception teacher's and :func:`route_distance`'s geometry).

    :param pos: (..., 2) pursuer positions; ``evader`` (..., 2) its evader's; ``target`` (2,).
    :return: ``foot`` (..., 2), the point of the route nearest the pursuer; ``along`` (...), the
        pursuer's coordinate along the route (0 at the evader, positive towards the target);
        ``lateral`` (...), its distance from the route; ``route_len`` (...), the evader's distance
        to the target.
    """
    to_target = target - evader
    route_len = np.sqrt(np.sum(to_target * to_target, axis=-1))
    route = unit(to_target)
    along = np.sum((pos - evader) * route, axis=-1)
    foot = evader + route * along[..., None]
    lateral = np.sqrt(np.sum((pos - foot) ** 2, axis=-1))
    return foot, along, lateral, route_len


def route_distance(pos: np.ndarray, evader: np.ndarray, target: ArrayLike) -> np.ndarray:
    """Distance from a pursuer to its evader's straight route to the target while it is ahead of the
    evader on it (0 < along < route length), else to the evader (``ScenarioConfig.route_reward``).

    Continuous where the pursuer passes abeam of the evader (along = 0: the foot point is the
    evader). The compiled kernel (``swarm_gym.envs._kernels``) repeats :func:`route_intercept`'s
    float64 expressions in their order.

    :param pos: (..., 2) pursuer positions; ``evader`` (..., 2) its evader's; ``target`` (2,).
    """
    _, along, lateral, route_len = route_intercept(pos, evader, np.asarray(target, dtype=np.float64))
    to_evader = np.sqrt(np.sum((pos - evader) ** 2, axis=-1))
    return np.where((along > 0.0) & (along < route_len), lateral, to_evader)


def obstacle_avoidance_reward(distance: ArrayLike, agent_radius: float, obstacle_radius: float,
                              d_thr: float, r_b: float) -> np.ndarray:
    """Eq. 11: inside the threat zone (d < rho_u + rho_o + d_thr) of the nearest obstacle,
    r_avo,1 = (d - (rho_u + rho_o + d_thr)) / (rho_u + rho_o + d_thr) - r_b; else 0."""
    distance = np.asarray(distance, dtype=np.float64)
    zone = agent_radius + obstacle_radius + d_thr
    return np.where(distance < zone, (distance - zone) / zone - r_b, 0.0)


def neighbour_avoidance_reward(distance: ArrayLike, agent_radius: float, d_thr: float,
                               r_c: float) -> np.ndarray:
    """Eq. 12: inside the threat zone (d < 2 rho_u + d_thr) of the nearest neighbour,
    r_avo,2 = (d - (2 rho_u + d_thr)) / (2 rho_u + d_thr) - r_c; else 0.

    The paper's zone starts at d > 2 rho_u, which leaves a collision unpenalised; we extend it
    down to d = 0 (see docs/differences.md)."""
    distance = np.asarray(distance, dtype=np.float64)
    zone = 2.0 * agent_radius + d_thr
    return np.where(distance < zone, (distance - zone) / zone - r_c, 0.0)


def avoidance_reward(r_obstacle: ArrayLike, r_neighbour: ArrayLike) -> np.ndarray:
    """Eq. 10: r_avo = r_avo,1 + r_avo,2."""
    return np.asarray(r_obstacle, dtype=np.float64) + np.asarray(r_neighbour)


def path_reward(r_int: ArrayLike, r_avo: ArrayLike, w2: float) -> np.ndarray:
    """Eq. 13: r_path = w2 * r_int + (1 - w2) * r_avo."""
    return w2 * np.asarray(r_int, dtype=np.float64) + (1.0 - w2) * np.asarray(r_avo)


def total_reward(h: ArrayLike, r_allo: ArrayLike, path_reward_sum: ArrayLike, n_captured: ArrayLike) -> np.ndarray:
    """Eq. 22: r_total = H * r_allo + sum_{1..H} r_path + r_capt (r_capt = captures in the H steps)."""
    return (np.asarray(h, dtype=np.float64) * np.asarray(r_allo) + np.asarray(path_reward_sum)
            + np.asarray(n_captured, dtype=np.float64))


def _check_weights(weights: object) -> None:
    """Every field of a frozen dataclass of reward weights checked as a number >= 0 (one line naming the field)."""
    from swarm_gym.validation import check_number

    for f in fields(weights):  # type: ignore[arg-type]
        object.__setattr__(weights, f.name, check_number(f.name, getattr(weights, f.name), minimum=0))


@dataclass(frozen=True)
class OptionRewards:
    """The weights of the options wrapper's rewards (SwarmHRL-v0 and SwarmHRLVecEnv): eq. 22 with
    the paper's weights by default, and our terms beside it, each checked once here.

    :param path_weight: factor on eq. 22's ``sum r_path`` (1: the paper's). Ours, for the upper
        layer's cross-training: that term dwarfs the others and rewards an early loss
        (docs/notebook/2026-12-13-eq22-incentives.md).
    :param outcome_reward: ``+outcome_reward`` at the episode's last decision when the pursuers win,
        ``-outcome_reward`` when the evaders do (0: the paper's eq. 22, which has no outcome term).
    :param allo_weight: factor on eq. 22's ``H r_allo`` and on the r_allo of a round's earlier
        decisions (1: the paper's). Ours: positive per-round terms pay for a longer episode.
    :param arrival_penalty: subtracted per evader that reaches the target during an option (0: the
        paper's).
    """

    path_weight: float = 1.0
    outcome_reward: float = 0.0
    allo_weight: float = 1.0
    arrival_penalty: float = 0.0

    def __post_init__(self) -> None:
        _check_weights(self)

    def decision(self, r_allo: ArrayLike) -> np.ndarray:
        """A round's earlier decision: its static reward (eq. 44's ``w1 r_allo,1``), weighted."""
        return self.allo_weight * np.asarray(r_allo)

    def option(self, h: ArrayLike, r_allo: ArrayLike, path_sum: ArrayLike, captures: ArrayLike,
               arrivals: ArrayLike) -> np.ndarray:
        """A round's last decision, whose option ran ``h`` lower steps: eq. 22, weighted, less the
        arrivals' penalty."""
        return (total_reward(h, self.allo_weight * np.asarray(r_allo), self.path_weight * np.asarray(path_sum),
                             captures) - self.arrival_penalty * np.asarray(arrivals))

    def tail(self, path_sum: ArrayLike, captures: ArrayLike, arrivals: ArrayLike) -> np.ndarray:
        """The lower steps run after the last pursuer froze (no round to allocate): eq. 22 without r_allo."""
        return self.path_weight * np.asarray(path_sum) + captures - self.arrival_penalty * np.asarray(arrivals)

    def outcome(self, won: ArrayLike) -> np.ndarray:
        """The outcome term at the episode's last decision."""
        return np.where(won, self.outcome_reward, -self.outcome_reward)


@dataclass(frozen=True)
class PursuitRewards:
    """The reward of the end-to-end PPO baseline (ours, not the paper's: its end-to-end recipe pays
    eq. 13, whose learner never learns to capture): a team reward that pays what decides the game,
    shared by every pursuer in play, plus an optional per-pursuer progress term.

    Per pursuer in play at the start of a step: ``capture`` per evader captured in the step,
    ``-arrival`` per evader that reached the target in it, ``+outcome`` / ``-outcome`` at the step
    that decides the game (pursuers / evaders win, rules 4-5), and the progress :meth:`progress`
    toward the evader that was its nearest at the start of the step: ``shaping`` times the
    decrease of its distance to that evader, / 10 m.

    The progress term is not potential-based: a potential-based term (Ng et al., 1999) with the
    learner's discount sums to ``-Phi(s_0)`` over any episode that ends at Phi = 0, so it guides a
    Monte-Carlo-like learner such as PPO with GAE hardly at all, and its ``(gamma - 1) Phi`` part
    pays a pursuer for staying far from the evaders. The progress term pays closing in; its sum
    over an episode is bounded by the distances at the start (a pursuer cannot farm it: moving
    away from its nearest evader costs what moving back pays), so it does not grow with the
    episode's length as eq. 13's sum does. (Progress toward the evader's route to the target, the
    interception teacher's geometry, was tried and dropped: the routes meet at the target, so it
    pays a pursuer for running to the target, where the evaders arrive before it can meet them.)

    :param capture: bonus per captured evader.
    :param arrival: penalty per evader that arrives.
    :param outcome: bonus of a win, penalty of a loss.
    :param shaping: weight of the progress toward the nearest evader (0: none).
    """

    capture: float = 1.0
    arrival: float = 1.0
    outcome: float = 10.0
    shaping: float = 1.0

    def __post_init__(self) -> None:
        _check_weights(self)

    @property
    def shaped(self) -> bool:
        """Whether a progress term is paid at all (else no distance need be computed)."""
        return self.shaping > 0

    def team(self, new_captures: np.ndarray, new_arrivals: np.ndarray, decided: np.ndarray,
             outcome: np.ndarray) -> np.ndarray:
        """The shared part of one step, per world (B,): captures and arrivals (B, J) bool of the
        step, and at the step that decides the game (``decided`` (B,)) the outcome's term
        (``outcome`` (B,): 1 pursuers win, -1 evaders win)."""
        events = (self.capture * np.sum(new_captures, axis=-1, dtype=np.float64)
                  - self.arrival * np.sum(new_arrivals, axis=-1, dtype=np.float64))
        return events + np.where(decided, self.outcome * np.sign(outcome), 0.0)

    def progress(self, distance_before: ArrayLike, distance_after: ArrayLike, scale: float = 10.0) -> np.ndarray:
        """The progress term per pursuer from its distances before and after the step to the same
        evader; 0 where one is not finite (no evader, or the pursuer out of play)."""
        d0, d1 = np.asarray(distance_before, dtype=np.float64), np.asarray(distance_after, dtype=np.float64)
        ok = np.isfinite(d0) & np.isfinite(d1)
        return self.shaping * (np.where(ok, d0, 0.0) - np.where(ok, d1, 0.0)) / scale

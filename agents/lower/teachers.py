"""Scripted teachers of the lower layer that read only a pursuer's own observation (eq. 7).

A teacher is a lower policy ``obs (..., I, D) -> action (..., I, 2)`` that the pre-training
behaviour-clones and then anchors MADDPG's actors to (TD3+BC style, :mod:`agents.lower.pretrain`).
Because it reads nothing but eq. 7, the actor it teaches can represent it: the pursuer's own
position (columns 0-1, divided by the arena's half extent), its allocated target's relative
position and velocity (2-3, 10-11), its nearest neighbour's and nearest obstacle's relative
positions (4-5, 6-7). The scenario's constants (the defended target, the arena, the capture radius)
are parameters of the teacher, as they are constants of the world the actor trains in.

Ours, not the paper's: why an interception teacher, and what it gains over lead pursuit, is in
docs/notebook/2026-12-20-layer-swap.md and docs/notebook/2026-12-20-interception-teacher.md.
"""

from __future__ import annotations

import numbers

import numpy as np

from swarm_gym.observe import POS_SCALE
from swarm_gym.policies import TARGET_COLUMNS, TARGET_VELOCITY_COLUMNS, StraightLinePursuit, heading_action, lead_point
from swarm_gym.rewards import route_intercept, unit

#: columns of the nearest neighbour's and the nearest obstacle's relative positions (eq. 7)
NEIGHBOUR_COLUMNS, OBSTACLE_COLUMNS = slice(4, 6), slice(6, 8)


def nearest_repulsion(rel: np.ndarray, radius: float) -> np.ndarray:
    """APF repulsion (eq. 38's form, ``-r / |r|^2``) from one other agent at relative position
    ``rel`` (..., 2) when it is closer than ``radius``; zero for an absent one (``rel == 0``)."""
    d2 = np.sum(rel * rel, axis=-1, keepdims=True)
    near = (d2 < radius * radius) & (d2 > 1e-12)
    return np.where(near, -rel / np.maximum(d2, 1e-12), 0.0)


class InterceptPursuit(StraightLinePursuit):
    """Route interception (ours), the expert system's motion rules on eq. 7 alone
    (:class:`agents.baselines.expert.ExpertSystem`, paper Sec. V-B 1).

    A pursuer ahead of its evader on the evader's route to the target, farther than
    ``chase_range`` and off the route by more than ``on_route`` metres, heads for the route
    (INTERCEPT); otherwise it heads for the evader's predicted position (CHASE, lead pursuit,
    :func:`~swarm_gym.policies.lead_point`). An AVOID overlay adds ``avoid_gain`` times the
    repulsion of its nearest obstacle and nearest neighbour inside twice their threat zones
    (eqs. 11-12). Full speed; ``(-1, 0)`` (stand) without a target. The expert system sees every
    neighbour and obstacle and guards the target when it has no evader; this teacher sees what
    eq. 7 gives. Needs ``D >= 12``.

    Parameters are plain floats so that a model that stores the teacher as its anchor loads
    without unpickling (:mod:`agents.deploy.model_files`); :meth:`for_scenario` fills them in.

    :param target_x, target_y: the defended target (m).
    :param half_x, half_y: the arena's half extent (m), the scale of eq. 7's own position.
    :param on_route: lateral distance (m) below which a pursuer is on the route and chases.
    :param chase_range: distance (m) to the evader below which a pursuer always chases.
    :param avoid_gain: weight of the AVOID overlay against the unit heading.
    :param zone_obstacle, zone_neighbour: threat-zone radii (m) of an obstacle and a pursuer.
    """

    min_obs_dim = 12
    #: the constructor's parameters, in its order (a model stores them as plain floats)
    FIELDS = ("target_x", "target_y", "half_x", "half_y", "on_route", "chase_range", "avoid_gain", "zone_obstacle",
              "zone_neighbour")

    def __init__(self, target_x: float = -18.0, target_y: float = 0.0, half_x: float = 20.0, half_y: float = 10.0,
                 on_route: float = 0.3, chase_range: float = 3.0, avoid_gain: float = 0.3,
                 zone_obstacle: float = 1.1, zone_neighbour: float = 0.8) -> None:
        values = dict(target_x=target_x, target_y=target_y, half_x=half_x, half_y=half_y, on_route=on_route,
                      chase_range=chase_range, avoid_gain=avoid_gain, zone_obstacle=zone_obstacle,
                      zone_neighbour=zone_neighbour)
        for name, v in values.items():
            if not np.isfinite(v):
                raise ValueError(f"{name} must be a finite number, got {v!r}")
            if name not in ("target_x", "target_y") and v < 0 or name in ("half_x", "half_y") and v <= 0:
                raise ValueError(f"{name} must be {'> 0' if name.startswith('half') else '>= 0'}, got {v!r}")
        for name, v in values.items():
            setattr(self, name, float(v))

    @classmethod
    def for_scenario(cls, config: object, **kwargs: float) -> InterceptPursuit:
        """The teacher for a :class:`~swarm_gym.scenario.ScenarioConfig`: its target and arena,
        ``on_route`` half the mean capture radius, the threat zones of eqs. 11-12, the expert
        system's ``chase_range`` and ``avoid_gain`` unless given."""
        c = config
        hx, hy = c.half_extent                                                     # type: ignore[attr-defined]
        base = dict(target_x=c.target[0], target_y=c.target[1], half_x=hx, half_y=hy,  # type: ignore[attr-defined]
                    on_route=0.5 * float(np.mean(c.capture_radii)),             # type: ignore[attr-defined]
                    zone_obstacle=c.agent_radius + c.obstacle_radius + c.d_thr,  # type: ignore[attr-defined]
                    zone_neighbour=2.0 * c.agent_radius + c.d_thr)               # type: ignore[attr-defined]
        return cls(**{**base, **kwargs})

    @classmethod
    def from_params(cls, params: object) -> InterceptPursuit:
        """The teacher of a mapping of :attr:`FIELDS` (missing ones take the defaults; ValueError
        naming an unknown field or a value that is not a number)."""
        if not isinstance(params, dict):
            raise ValueError(f"teacher must be a dict of {', '.join(cls.FIELDS)}, got {type(params).__name__}")
        unknown = sorted(set(params) - set(cls.FIELDS))
        if unknown:
            raise ValueError(f"teacher has unknown field {unknown[0]!r}; its fields are {', '.join(cls.FIELDS)}")
        for name, v in params.items():
            if isinstance(v, bool) or not isinstance(v, numbers.Real):
                raise ValueError(f"teacher[{name!r}] must be a number, got {v!r}")
        return cls(**params)

    def params(self) -> dict[str, float]:
        """The teacher's parameters as plain floats (:attr:`FIELDS`), for policy kwargs and specs."""
        return {name: float(getattr(self, name)) for name in self.FIELDS}

    def aim(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(unit headings (..., I, 2) before the overlay, INTERCEPT mask (..., I)) from eq. 7."""
        o = self._checked(obs)
        pos = o[..., 0:2] * np.array([self.half_x, self.half_y])
        rel = o[..., TARGET_COLUMNS] * POS_SCALE
        foot, along, lateral, route_len = route_intercept(pos, pos + rel, np.array([self.target_x, self.target_y]))
        dist = np.sqrt(np.sum(rel * rel, axis=-1))
        icpt = (along > 0.0) & (along < route_len) & (dist > self.chase_range) & (lateral > self.on_route)
        aim = np.where(icpt[..., None], foot - pos, lead_point(rel, o[..., TARGET_VELOCITY_COLUMNS]))
        return unit(aim), icpt

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        o = self._checked(obs)
        heading, _ = self.aim(o)
        if self.avoid_gain > 0.0:
            rep = nearest_repulsion(o[..., OBSTACLE_COLUMNS] * POS_SCALE, 2.0 * self.zone_obstacle)
            rep = rep + nearest_repulsion(o[..., NEIGHBOUR_COLUMNS] * POS_SCALE, 2.0 * self.zone_neighbour)
            heading = unit(heading + self.avoid_gain * rep)
        return heading_action(heading, np.any(o[..., TARGET_COLUMNS] != 0.0, axis=-1))

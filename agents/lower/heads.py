"""Action heads of the lower layer's actors and action features of its critics (eq. 8's
(|v|, psi) actions), as pure functions of tensors."""

from __future__ import annotations

import math
from collections.abc import Mapping

import torch as th

from agents.common.sharing import ACTION_HEADS
from agents.lower.teachers import InterceptPursuit
from swarm_gym.observe import POS_SCALE

CRITIC_FEATURES = ("raw", "polar", "relative")


def check_head(action_head: str, obs_shape: tuple[int, ...], act_shape: tuple[int, ...],
               teacher: dict[str, float] | None) -> dict[str, float] | None:
    """Check an actor head against the (I, D) observation and (I, A) action shapes; return the
    intercept head's teacher parameters as plain floats (None for the other heads). ValueError,
    one line naming the field, otherwise."""
    if action_head not in ACTION_HEADS:
        raise ValueError(f"action_head must be one of {ACTION_HEADS}, got {action_head!r}")
    if action_head != "tanh" and act_shape[1] != 2:
        raise ValueError(f"action_head={action_head!r} needs (n_agents, 2) actions, got {act_shape}")
    if action_head == "residual" and obs_shape[1] < 4:
        raise ValueError(f"action_head='residual' needs the target columns 2-3 of eq. 7 in the observation, "
                         f"got {obs_shape}")
    if action_head == "intercept" and obs_shape[1] < InterceptPursuit.min_obs_dim:
        raise ValueError(f"action_head='intercept' needs eq. 7's columns 0-11 in the observation, got {obs_shape}")
    if teacher is not None and action_head != "intercept":
        raise ValueError(f"teacher is read only by action_head='intercept', got action_head={action_head!r}")
    return InterceptPursuit.from_params(teacher or {}).params() if action_head == "intercept" else None


def polar_action(x: th.Tensor) -> th.Tensor:
    """The ``"polar"`` actor head for eq. 8's (|v|, psi) actions: three outputs (s, u_x, u_y) give
    ``a0 = tanh(s)`` and ``a1 = atan2(u_y, u_x) / pi``. Headings psi = -pi and +pi are the same
    direction; a tanh on a1 must jump between them (a pursuer whose target is behind it), while
    the direction vector (u_x, u_y) varies smoothly. (Ours: the paper does not say.)"""
    return th.stack([th.tanh(x[..., 0]), th.atan2(x[..., 2], x[..., 1]) / math.pi], dim=-1)


#: columns of the allocated target's relative position in the lower observation (eq. 7)
TARGET_COLUMNS = slice(2, 4)


def residual_action(obs: th.Tensor, correction: th.Tensor, speed_scale: float, heading_scale: float) -> th.Tensor:
    """The ``"residual"`` actor head (ours): straight-line pursuit plus a bounded learned correction.

    Straight-line pursuit (:class:`swarm_gym.policies.StraightLinePursuit`) heads at full speed
    (``a0 = 1``) towards the allocated target, whose relative position is in the pursuer's own
    observation (eq. 7, columns 2-3), so the result is still a decentralised policy
    ``pi^i(z^i)``. With ``c = tanh(x)`` in [-1, 1]^2 the action is
    ``a0 = clip(1 - speed_scale * c0, -1, 1)`` (c0 > 0 slows down; c0 < 0 stays at full speed, a
    flat region that MADDPG's ``correction_penalty`` pulls the actor out of) and
    ``a1 = wrap(psi_target / pi + heading_scale * c1)`` (the heading turned by at most
    ``heading_scale * pi``). Rows without a target (or of frozen pursuers) get pursuit's
    ``(-1, 0)``. A zero correction is exactly straight-line pursuit.

    :param obs: (B, N, D) observations.
    :param correction: (B, N, 2) in [-1, 1].
    :return: (B, N, 2) actions in [-1, 1].
    """
    rel = obs[..., TARGET_COLUMNS]
    has = (rel != 0.0).any(dim=-1)
    psi = th.atan2(rel[..., 1], rel[..., 0]) / math.pi
    a0 = th.clamp(1.0 - speed_scale * correction[..., 0], min=-1.0, max=1.0)
    a1 = th.remainder(psi + heading_scale * correction[..., 1] + 1.0, 2.0) - 1.0
    return th.where(has.unsqueeze(-1), th.stack([a0, a1], dim=-1),
                    th.tensor([-1.0, 0.0], dtype=obs.dtype, device=obs.device))


def _unit(v: th.Tensor) -> th.Tensor:
    """``v / |v|`` along the last axis, zero where ``v`` is zero (:func:`swarm_gym.rewards.unit`)."""
    n = th.sqrt((v * v).sum(-1, keepdim=True))
    return th.where(n > 1e-12, v / th.clamp(n, min=1e-12), th.zeros_like(v))


def _repulsion(rel: th.Tensor, radius: float) -> th.Tensor:
    """Eq. 38's ``-r / |r|^2`` from one agent closer than ``radius`` (zero for an absent one), as
    :func:`agents.lower.teachers.nearest_repulsion`."""
    d2 = (rel * rel).sum(-1, keepdim=True)
    near = (d2 < radius * radius) & (d2 > 1e-12)
    return th.where(near, -rel / th.clamp(d2, min=1e-12), th.zeros_like(rel))


def _atan2(y: th.Tensor, x: th.Tensor) -> th.Tensor:
    """``atan2`` in the inputs' dtype; in float32 inside an ONNX export, since onnxruntime has no
    float64 ``Atan`` (the exported head then differs from torch's by float32 rounding)."""
    if th.onnx.is_in_onnx_export():
        return th.atan2(y.float(), x.float()).to(y.dtype)
    return th.atan2(y, x)


def intercept_teacher(obs: th.Tensor, teacher: Mapping[str, float]) -> th.Tensor:
    """The interception teacher's action (:class:`agents.lower.teachers.InterceptPursuit`) in torch,
    from the pursuer's own eq. 7 observation; float64 inside, so that its INTERCEPT/CHASE switch
    falls where the numpy teacher's does, and float32 out (eq. 8: ``a0 = 1`` full speed, ``a1 =
    psi / pi``; ``(-1, 0)`` without a target). The teacher reads no weights: its value is all that
    matters, and no gradient flows through it.

    :param obs: (B, N, D) observations, D >= 12.
    :param teacher: the teacher's parameters (:meth:`InterceptPursuit.params`), plain floats.
    :return: (B, N, 2) float32 actions.
    """
    o = obs.double()
    f64 = dict(dtype=th.float64, device=obs.device)
    pos = o[..., 0:2] * th.tensor([teacher["half_x"], teacher["half_y"]], **f64)
    rel = o[..., TARGET_COLUMNS] * POS_SCALE
    evader = pos + rel                                   # swarm_gym.rewards.route_intercept
    to_target = th.tensor([teacher["target_x"], teacher["target_y"]], **f64) - evader
    route_len = th.sqrt((to_target * to_target).sum(-1))
    route = _unit(to_target)
    along = ((pos - evader) * route).sum(-1)
    foot = evader + route * along.unsqueeze(-1)
    lateral = th.sqrt(((pos - foot) ** 2).sum(-1))
    dist = th.sqrt((rel * rel).sum(-1))
    icpt = (along > 0.0) & (along < route_len) & (dist > teacher["chase_range"]) & (lateral > teacher["on_route"])
    vel = o[..., 10:12]                                  # swarm_gym.policies.lead_point (0.8 s per m per m/s, 3 s)
    speed = th.sqrt((vel * vel).sum(-1, keepdim=True))
    lead = rel + vel * th.clamp(0.8 * dist.unsqueeze(-1) / th.clamp(speed, min=1e-9), max=3.0)
    heading = _unit(th.where(icpt.unsqueeze(-1), foot - pos, lead))
    gain = teacher["avoid_gain"]
    if gain > 0.0:                                       # the AVOID overlay (eqs. 11-12 threat zones)
        rep = _repulsion(o[..., 6:8] * POS_SCALE, 2.0 * teacher["zone_obstacle"])
        rep = rep + _repulsion(o[..., 4:6] * POS_SCALE, 2.0 * teacher["zone_neighbour"])
        heading = _unit(heading + gain * rep)
    move = (o[..., TARGET_COLUMNS] != 0.0).any(-1) & (heading != 0.0).any(-1)
    one = th.ones_like(heading[..., 0])
    a0 = th.where(move, one, -one)
    a1 = th.where(move, _atan2(heading[..., 1], heading[..., 0]) / math.pi, th.zeros_like(one))
    return th.stack([a0, a1], dim=-1).float()


def intercept_action(obs: th.Tensor, correction: th.Tensor, teacher: Mapping[str, float], speed_scale: float,
                     heading_scale: float) -> th.Tensor:
    """The ``"intercept"`` actor head (ours): the interception teacher's action
    (:func:`intercept_teacher`) plus a bounded learned correction, in :func:`residual_action`'s form.

    With ``(t0, t1)`` the teacher's action and ``c = tanh(x)``: ``a0 = clip(t0 - speed_scale * c0,
    -1, 1)`` (eq. 8's speed; the teacher runs at full speed, so c0 > 0 slows down) and ``a1 = t1 +
    heading_scale * c1``, wrapped into [-1, 1] only where it leaves it (so that a zero correction is
    the teacher's action bit for bit, psi = pi included). Rows without a target get ``(-1, 0)``.

    :param obs: (B, N, D) observations (eq. 7), D >= 12.
    :param correction: (B, N, 2) in [-1, 1].
    :return: (B, N, 2) actions in [-1, 1].
    """
    base = intercept_teacher(obs, teacher)
    a0 = th.clamp(base[..., 0] - speed_scale * correction[..., 0], min=-1.0, max=1.0)
    a1 = base[..., 1] + heading_scale * correction[..., 1]
    a1 = th.where(a1.abs() > 1.0, th.remainder(a1 + 1.0, 2.0) - 1.0, a1)
    has = (obs[..., TARGET_COLUMNS] != 0.0).any(dim=-1, keepdim=True)
    return th.where(has, th.stack([a0, a1], dim=-1), th.tensor([-1.0, 0.0], dtype=base.dtype, device=obs.device))


def relative_polar_features(a: th.Tensor, obs: th.Tensor) -> th.Tensor:
    """Critic features of (|v|, psi) actions relative to the bearing beta of the allocated target
    (eq. 7 columns 2-3; 0 without a target): (a0, cos(pi a1 - beta), sin(pi a1 - beta)). Ours: how
    far a pursuer turns away from its target, directly, instead of an angle difference the critic
    would have to compose from two inputs."""
    rel = obs[..., TARGET_COLUMNS]
    beta = th.atan2(rel[..., 1], rel[..., 0])
    psi = math.pi * a[..., 1] - beta
    return th.stack([a[..., 0], th.cos(psi), th.sin(psi)], dim=-1)


def polar_features(a: th.Tensor) -> th.Tensor:
    """Critic features of (|v|, psi) actions: (a0, cos(pi a1), sin(pi a1)), continuous across psi = +-pi."""
    psi = math.pi * a[..., 1]
    return th.stack([a[..., 0], th.cos(psi), th.sin(psi)], dim=-1)

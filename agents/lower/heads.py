"""Action heads of the lower layer's actors and action features of its critics (eq. 8's
(|v|, psi) actions), as pure functions of tensors."""

from __future__ import annotations

import math

import torch as th

CRITIC_FEATURES = ("raw", "polar", "relative")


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

"""Evader policy: the artificial potential field of eq. 38 (with the classic influence cut-off)."""

from __future__ import annotations

import numpy as np


def apf_direction(evader_pos: np.ndarray, target: np.ndarray, repulsor_pos: np.ndarray,
                  repulsor_mask: np.ndarray, influence_range: float) -> np.ndarray:
    """Eq. 38: v_j = (p_tar - p_j)/||p_tar - p_j|| + sum_w (p_j - p_w)/||p_j - p_w||^2.

    The sum runs over repulsors (active pursuers, other active evaders, obstacles) closer than
    ``influence_range``; without that cut-off the evaders trap themselves (design.md).

    :param evader_pos: (B, J, 2).
    :param target: (2,).
    :param repulsor_pos: (B, W, 2).
    :param repulsor_mask: (B, J, W) bool, which repulsors act on which evader (excludes self).
    :return: unit direction per evader, (B, J, 2); zero where the field vanishes.
    """
    return apf_direction_wj(evader_pos, target, repulsor_pos, np.swapaxes(repulsor_mask, 1, 2), influence_range)


def apf_direction_wj(evader_pos: np.ndarray, target: np.ndarray, repulsor_pos: np.ndarray,
                     repulsor_mask_wj: np.ndarray, influence_range: float) -> np.ndarray:
    """:func:`apf_direction` (eq. 38) with the mask given as (B, W, J) (or broadcastable to it).

    The x and y components are computed separately, on (B, W, J) arrays, and the repulsion is
    summed over W in repulsor order: the same floating-point operations as the compiled engine
    step, so both give bit-identical directions.
    """
    ex, ey = evader_pos[..., 0], evader_pos[..., 1]                     # (B, J)
    tx, ty = target[0] - ex, target[1] - ey
    den_t = np.maximum(np.sqrt(tx * tx + ty * ty), 1e-9)
    dx = ex[:, None, :] - repulsor_pos[..., 0][:, :, None]               # (B, W, J)
    dy = ey[:, None, :] - repulsor_pos[..., 1][:, :, None]
    d2 = dx * dx + dy * dy
    act = d2 < influence_range * influence_range
    act &= d2 > 0.0
    act &= repulsor_mask_wj
    inv = np.divide(1.0, d2, out=np.zeros_like(d2), where=act)
    dx *= inv
    dy *= inv
    vx = tx / den_t + dx.sum(axis=1)
    vy = ty / den_t + dy.sum(axis=1)
    norm = np.sqrt(vx * vx + vy * vy)
    ok = norm > 1e-9
    den = np.maximum(norm, 1e-9)
    out = np.empty(evader_pos.shape)
    out[..., 0] = np.where(ok, vx / den, 0.0)
    out[..., 1] = np.where(ok, vy / den, 0.0)
    return out

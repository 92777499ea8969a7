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
    to_target = target - evader_pos
    dist_t = np.sqrt(np.sum(to_target * to_target, axis=-1, keepdims=True))
    attract = to_target / np.maximum(dist_t, 1e-9)
    diff = evader_pos[:, :, None, :] - repulsor_pos[:, None, :, :]          # (B, J, W, 2)
    d2 = np.sum(diff * diff, axis=-1)                                       # (B, J, W)
    act = repulsor_mask & (d2 < influence_range * influence_range) & (d2 > 0.0)
    inv = np.where(act, 1.0 / np.where(act, d2, 1.0), 0.0)
    repulse = np.sum(diff * inv[..., None], axis=2)
    v = attract + repulse
    norm = np.sqrt(np.sum(v * v, axis=-1, keepdims=True))
    return np.where(norm > 1e-9, v / np.maximum(norm, 1e-9), 0.0)

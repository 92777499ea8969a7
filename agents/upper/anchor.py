"""Keeping the pre-trained allocation in cross-training: a large-margin anchor (ours).

Cross-training changes the upper layer's reward (eq. 22, or the outcome reward of
``SwarmHRL-v0(path_weight=0, allo_weight=0, arrival_penalty=1)``) from the one its Q-network was
pre-trained on, and the first updates on the new targets scramble the pre-trained greedy
allocation. The anchor is the upper layer's counterpart of the lower layer's teacher anchor: the
large-margin loss of DQfD (Hester et al., 2018) towards the pre-trained network's greedy action,

    ``L_anchor = E_s [ max_a (Q(s, a) + m 1[a != a_ref(s)]) - Q(s, a_ref(s)) ]``,

zero once the reference action leads every other by the margin ``m``; the TD targets may
overrule it where they disagree by more. Measured: docs/notebook/2026-12-20-cross-training-anchor.md.
"""

from __future__ import annotations

import torch as th


def large_margin_loss(q: th.Tensor, mask: th.Tensor, ref_actions: th.Tensor, margin: float) -> th.Tensor:
    """DQfD's large-margin loss, mean over the batch.

    :param q: (B, J) Q-values (invalid candidates may hold -inf: they are excluded).
    :param mask: (B, J) bool, valid candidates.
    :param ref_actions: (B,) int, the reference action of each state (a valid candidate).
    :param margin: m >= 0.
    :return: scalar tensor; rows without a valid candidate contribute 0.
    """
    has = mask.any(dim=1)
    finite = th.where(mask, q, th.zeros_like(q))
    ref = ref_actions.long().reshape(-1, 1)
    other = th.ones_like(finite).scatter(1, ref, 0.0)
    lifted = th.where(mask, finite + margin * other, th.full_like(finite, -th.inf))
    per = lifted.max(dim=1).values - finite.gather(1, ref).squeeze(1)
    return th.where(has, per, th.zeros_like(per)).mean()

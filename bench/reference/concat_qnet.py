"""The upper Q-network's forward as the formula reads: the reference of its two-part first layer.

:class:`~agents.upper.policies.SwarmQNetwork` applies the scorer's first layer as
``W_h h_k + W_c c``, the context term once per world. Until that change it copied the context c to
every candidate row and multiplied the (B, J, 3d) concatenation ``[h_k, c]`` by W, as here. Same
weights; tests check the two agree and ``bench/threads.py`` times both.
"""

from __future__ import annotations

import torch as th
from stable_baselines3.common.type_aliases import PyTorchObs

from agents.upper.policies import ACTION_MASK, CANDIDATES, SwarmQNetwork, SwarmQPolicy


def concat_pool(h: th.Tensor, mask: th.Tensor) -> th.Tensor:
    """The masked mean and max of :func:`agents.upper.policies.masked_pool` as it was written then."""
    m = mask.unsqueeze(-1).to(h.dtype)
    count = m.sum(1).clamp(min=1.0)
    mean = (h * m).sum(1) / count
    mx = th.where(mask.unsqueeze(-1), h, th.full_like(h, -th.inf)).max(1).values
    mx = th.where(th.isfinite(mx), mx, th.zeros_like(mx))
    return th.cat([mean, mx], dim=-1)


class ConcatQNetwork(SwarmQNetwork):
    """:class:`SwarmQNetwork` with the context concatenated to every row (``psi([h_k, c])``)."""

    def q_values(self, obs: PyTorchObs) -> tuple[th.Tensor, th.Tensor]:
        x = obs[CANDIDATES].float()
        mask = obs[ACTION_MASK] > 0.5
        h = self.encoder(x)
        if self.pooling == "meanmax":
            c = concat_pool(h, mask).unsqueeze(1).expand(-1, h.shape[1], -1)
            h = th.cat([h, c], dim=-1)
        q = self.scorer(h).squeeze(-1)
        return th.where(mask, q, th.full_like(q, -th.inf)), mask


class ConcatQPolicy(SwarmQPolicy):
    """:class:`SwarmQPolicy` whose online and target networks are :class:`ConcatQNetwork`."""

    def make_q_net(self) -> ConcatQNetwork:
        return ConcatQNetwork(**self.net_args).to(self.device)

"""The size-free features of the end-to-end PPO baseline (:mod:`agents.baselines.e2e_ppo`): the
evader slots of an observation row read as a set, so that one set of weights plays any number of
evaders.

A row of :func:`~swarm_gym.observe.all_evaders_observation` is 12 own columns then ``n_slots``
slots of 4 (an evader in play: relative position / 10 m, velocity; an empty slot: zeros). Each
slot goes through the same MLP (DeepSets, Zaheer et al., 2017); the present slots' outputs are
pooled by their mean and their maximum, and concatenated with an embedding of the own columns.
Nothing depends on ``n_slots`` or on the slots' order, so the model trained on V10 (10 slots) runs
on V20's rows (20 slots) as they are.
"""

from __future__ import annotations

import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from swarm_gym.observe import EVADER_SLOT_DIM, OWN_COLUMNS

OWN_DIM = int(OWN_COLUMNS.size)


def slot_view(obs: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
    """(own columns (..., 12), slots (..., n_slots, 4)) of observation rows of any slot count."""
    width = obs.shape[-1] - OWN_DIM
    if width < EVADER_SLOT_DIM or width % EVADER_SLOT_DIM:
        raise ValueError(f"observation rows must have 12 + 4 n_slots columns (n_slots >= 1), got {obs.shape[-1]}")
    return obs[..., :OWN_DIM], obs[..., OWN_DIM:].reshape(*obs.shape[:-1], width // EVADER_SLOT_DIM, EVADER_SLOT_DIM)


def masked_mean_max(h: th.Tensor, present: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
    """Mean and maximum of ``h`` (..., S, W) over the slots where ``present`` (..., S) is True;
    zeros where no slot is present."""
    mask = present.unsqueeze(-1).to(h.dtype)
    count = mask.sum(dim=-2)
    mean = (h * mask).sum(dim=-2) / count.clamp(min=1.0)
    top = h.masked_fill(~present.unsqueeze(-1), float("-inf")).amax(dim=-2)
    return mean, th.where(count > 0, top, th.zeros_like(top))


class EvaderSetExtractor(BaseFeaturesExtractor):
    """Features ``[own embedding, mean, max]`` (3 ``width``) of an end-to-end observation row
    (module docstring), shared by PPO's actor and critic.

    :param observation_space: the training rows' Box (its slot count is not built into the weights).
    :param width: the embedding's and the slot MLP's width.
    """

    def __init__(self, observation_space: spaces.Box, width: int = 64) -> None:
        if isinstance(width, bool) or not isinstance(width, int) or width < 1:
            raise ValueError(f"width must be a positive integer, got {width!r}")
        super().__init__(observation_space, features_dim=3 * width)
        slot_view(th.zeros(observation_space.shape))          # the training rows' layout is checked once
        self.width = width
        self.own = nn.Sequential(nn.Linear(OWN_DIM, width), nn.ReLU())
        self.slot = nn.Sequential(nn.Linear(EVADER_SLOT_DIM, width), nn.ReLU(), nn.Linear(width, width), nn.ReLU())

    def forward(self, observations: th.Tensor) -> th.Tensor:
        own, slots = slot_view(observations)
        present = (slots != 0).any(dim=-1)                   # empty slots are all-zero rows
        mean, top = masked_mean_max(self.slot(slots), present)
        return th.cat([self.own(own), mean, top], dim=-1)

"""A per-agent MADDPG update in a Python loop: the reference the batched ``MADDPG.train`` must equal.

One ``nn.Sequential`` actor and centralised critic per agent, updated agent by agent, as most
MADDPG code does; ``bench/maddpg_update.py`` times it against the batched update.
"""

from __future__ import annotations

import numpy as np
import torch as th
from stable_baselines3.common.utils import polyak_update
from torch import nn
from torch.nn import functional as F

from agents.lower import MADDPG


def fill_buffer(model: MADDPG, n: int, rng: np.random.Generator) -> None:
    buf = model.replay_buffer
    n_i, d = model.observation_space.shape
    for _ in range(n):
        obs = rng.uniform(-1, 1, (1, n_i, d)).astype(np.float32)
        nxt = rng.uniform(-1, 1, (1, n_i, d)).astype(np.float32)
        act = rng.uniform(-1, 1, (1, n_i, 2)).astype(np.float32)
        r = rng.normal(size=n_i)
        info = {"agent_rewards": r, "agent_active": rng.uniform(size=n_i) > 0.05}
        buf.add(obs, nxt, act, np.array([r.sum()]), np.array([rng.uniform() < 0.01]), [info])


class LoopMADDPG:
    """Reference: one actor and one centralised critic per agent, updated in a Python loop."""

    def __init__(self, n_agents: int, obs_dim: int, act_dim: int, hidden: list[int], lr: float, gamma: float,
                 tau: float, max_grad_norm: float) -> None:
        def mlp(i: int, o: int, out_act: type[nn.Module] | None) -> nn.Sequential:
            sizes = [i, *hidden, o]
            layers: list[nn.Module] = []
            for k in range(len(sizes) - 1):
                layers.append(nn.Linear(sizes[k], sizes[k + 1]))
                layers.append(nn.ReLU() if k < len(sizes) - 2 else (out_act() if out_act else nn.Identity()))
            return nn.Sequential(*layers)

        self.n, self.gamma, self.tau, self.max_grad_norm = n_agents, gamma, tau, max_grad_norm
        c_in = n_agents * (obs_dim + act_dim)
        self.actors = [mlp(obs_dim, act_dim, nn.Tanh) for _ in range(n_agents)]
        self.critics = [mlp(c_in, 1, None) for _ in range(n_agents)]
        self.actor_targets = [mlp(obs_dim, act_dim, nn.Tanh) for _ in range(n_agents)]
        self.critic_targets = [mlp(c_in, 1, None) for _ in range(n_agents)]
        for src, dst in zip(self.actors + self.critics, self.actor_targets + self.critic_targets, strict=True):
            dst.load_state_dict(src.state_dict())
        self.actor_opts = [th.optim.Adam(a.parameters(), lr=lr) for a in self.actors]
        self.critic_opts = [th.optim.Adam(c.parameters(), lr=lr) for c in self.critics]

    def update(self, data) -> None:  # noqa: ANN001 - MultiAgentReplayBufferSamples
        obs, act, nxt = data.observations, data.actions, data.next_observations
        b = obs.shape[0]
        with th.no_grad():
            next_act = th.stack([self.actor_targets[i](nxt[:, i]) for i in range(self.n)], dim=1)
            x_next = th.cat([nxt.reshape(b, -1), next_act.reshape(b, -1)], dim=1)
        x = th.cat([obs.reshape(b, -1), act.reshape(b, -1)], dim=1)
        for i in range(self.n):
            mask = data.active[:, i]
            # eq. 15 on critic i before its update (the batched update's simultaneous order)
            mixed = act.clone()
            mixed[:, i] = self.actors[i](obs[:, i])
            self.critics[i].requires_grad_(False)
            q_own = self.critics[i](th.cat([obs.reshape(b, -1), mixed.reshape(b, -1)], dim=1))[:, 0]
            self.critics[i].requires_grad_(True)
            actor_loss = -(q_own * mask).sum() / mask.sum().clamp(min=1)
            self.actor_opts[i].zero_grad()
            actor_loss.backward()
            nn.utils.clip_grad_norm_(self.actors[i].parameters(), self.max_grad_norm)
            self.actor_opts[i].step()
            # eq. 14
            with th.no_grad():
                q_next = self.critic_targets[i](x_next)[:, 0]
                y = data.agent_rewards[:, i] + self.gamma * (1 - data.dones[:, 0]) * data.next_active[:, i] * q_next
            q = self.critics[i](x)[:, 0]
            loss = (F.mse_loss(q, y, reduction="none") * mask).sum() / mask.sum().clamp(min=1)
            self.critic_opts[i].zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(self.critics[i].parameters(), self.max_grad_norm)
            self.critic_opts[i].step()
        for src, dst in zip(self.actors + self.critics, self.actor_targets + self.critic_targets, strict=True):
            polyak_update(src.parameters(), dst.parameters(), self.tau)


def load_from_batched(ref: LoopMADDPG, model: MADDPG) -> None:
    """Copy the batched model's stacked weights (actors, critics and their targets) into the loop's nets."""
    pairs = [(model.actor, ref.actors), (model.critic, ref.critics),
             (model.actor_target, ref.actor_targets), (model.critic_target, ref.critic_targets)]
    with th.no_grad():
        for stacked, nets in pairs:
            for i, net in enumerate(nets):
                linears = [m for m in net if isinstance(m, nn.Linear)]
                for layer, lin in zip(stacked.layers, linears, strict=True):
                    lin.weight.copy_(layer.weight[i].t())
                    lin.bias.copy_(layer.bias[i])


@th.no_grad()
def max_param_gap(ref: LoopMADDPG, model: MADDPG) -> float:
    """Largest absolute difference between the batched model's weights and the loop's, over all nets."""
    gap = 0.0
    pairs = [(model.actor, ref.actors), (model.critic, ref.critics),
             (model.actor_target, ref.actor_targets), (model.critic_target, ref.critic_targets)]
    for stacked, nets in pairs:
        for i, net in enumerate(nets):
            linears = [m for m in net if isinstance(m, nn.Linear)]
            for layer, lin in zip(stacked.layers, linears, strict=True):
                gap = max(gap, float((lin.weight - layer.weight[i].t()).abs().max()),
                          float((lin.bias - layer.bias[i]).abs().max()))
    return gap


def check_same_update(model: MADDPG, ref: LoopMADDPG, batch: int) -> float:
    """One update of each from the same weights and the same batch (per-agent gradient clipping in
    both): returns the largest weight difference afterwards, which must be at float32 rounding level."""
    load_from_batched(ref, model)
    data = model.replay_buffer.sample(batch)
    model.replay_buffer.sample = lambda *_a, **_k: data  # type: ignore[method-assign]
    try:
        model.train(gradient_steps=1, batch_size=batch)
        ref.update(data)
    finally:
        del model.replay_buffer.sample
    return max_param_gap(ref, model)

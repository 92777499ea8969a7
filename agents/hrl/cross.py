"""Cross-training (Algorithm 1, lines 12-26): the lower layer learning inside the options wrapper,
and the callback that counts, records and checkpoints the cross-training episodes."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from agents.lower import MADDPG
from agents.lower.buffers import MultiAgentReplayBuffer

if TYPE_CHECKING:
    from agents.hrl.itm import ITMRun


class LowerCrossTrainer:
    """The lower layer inside the options wrapper during cross-training (Algorithm 1, lines 15-17).

    Acts as the embedded lower policy (the MADDPG actors plus Gaussian exploration noise) and as
    the wrapper's ``lower_step_callback``: every lower step goes into a one-env multi-agent replay
    buffer and the model takes ``gradient_steps`` updates every ``train_freq`` steps.

    :param model: the MADDPG model.
    :param train_freq: lower steps between updates.
    :param gradient_steps: gradient steps per update.
    :param noise_std: exploration noise (scaled actions); 0 for none.
    :param buffer_size: replay capacity (lower steps).
    :param seed: seed of the noise.
    """

    def __init__(self, model: MADDPG, train_freq: int = 8, gradient_steps: int = 1, noise_std: float = 0.05,
                 buffer_size: int = 100_000, seed: int | None = None) -> None:
        self.model = model
        self.train_freq = train_freq
        self.gradient_steps = gradient_steps
        self.noise_std = noise_std
        self.rng = np.random.default_rng(seed)
        self.steps = 0
        self.updates = 0
        if not isinstance(model.replay_buffer, MultiAgentReplayBuffer) or model.replay_buffer.n_envs != 1:
            model.replay_buffer = MultiAgentReplayBuffer(buffer_size, model.observation_space, model.action_space,
                                                         device=model.device, n_envs=1)

    def predict(self, obs: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, None]:
        action, _ = self.model.predict(obs, deterministic=True)
        if self.noise_std > 0:
            action = np.clip(action + self.rng.normal(0.0, self.noise_std, size=action.shape), -1.0, 1.0)
        return action.astype(np.float32), None

    def __call__(self, t: dict[str, Any]) -> None:
        info = {"agent_rewards": t["agent_rewards"], "agent_active": t["agent_active"],
                "TimeLimit.truncated": bool(t["truncated"] and not t["terminated"])}
        self.model.replay_buffer.add(t["obs"][None], t["next_obs"][None], t["action"][None],
                                     np.array([float(np.sum(t["agent_rewards"]))]),
                                     np.array([bool(t["terminated"] or t["truncated"])]), [info])
        self.steps += 1
        self.model.num_timesteps += 1
        if self.steps % self.train_freq == 0 and self.model.replay_buffer.size() >= self.model.batch_size:
            self.model.train(self.gradient_steps, self.model.batch_size)
            self.updates += self.gradient_steps


class CrossTrainingCallback(BaseCallback):
    """Stops after E_c episodes, records the learning curve, checkpoints every K episodes."""

    def __init__(self, run: ITMRun, target_episodes: int) -> None:
        super().__init__()
        self.run = run
        self.target = target_episodes
        self._ep_return = 0.0

    def _on_step(self) -> bool:
        self._ep_return += float(np.asarray(self.locals["rewards"]).sum())
        for info, done in zip(self.locals["infos"], self.locals["dones"], strict=True):
            if not done:
                continue
            run = self.run
            run.state["cross_episodes"] += 1
            run.curve.append((run.state["cross_episodes"], self.num_timesteps, self._ep_return,
                              float(info.get("is_success", False)), info.get("captures", 0), info.get("arrivals", 0)))
            self.logger.record("hrl/episode_return", self._ep_return)
            self.logger.dump(self.num_timesteps)          # one TensorBoard point per cross-training episode
            if run.lower is not None and run.lower_trainer is not None:   # the lower layer's (tb/lower_cross)
                run.lower.logger.record("lower/steps", run.lower_trainer.steps)
                run.lower.logger.record("lower/updates", run.lower_trainer.updates)
                run.lower.logger.dump(run.lower.num_timesteps)
            self._ep_return = 0.0
            if run.state["cross_episodes"] % run.config.checkpoint_every == 0:
                run.checkpoint()
            if run.state["cross_episodes"] >= self.target:
                return False
        return True

"""Cross-training (Algorithm 1, lines 12-26): the lower layer learning inside the options wrapper,
and the callback that counts, records and checkpoints the cross-training episodes."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from agents.hrl.interrupt import stop_requested
from agents.lower import MADDPG
from agents.lower.buffers import MultiAgentReplayBuffer

if TYPE_CHECKING:
    from agents.hrl.itm import ITMRun


def decisions_per_episode(max_steps: int, n_pursuers: int, h_min: int) -> int:
    """An upper bound on one world's upper decisions in an episode: at most ``T_l // h_min + 2``
    rounds of at most I decisions."""
    return (max_steps // max(1, h_min) + 2) * n_pursuers


def cross_buffer_sizes(e_c: int, n_worlds: int, max_steps: int, n_pursuers: int, h_min: int,
                       lower_cap: int = 100_000, upper_cap: int = 50_000) -> tuple[int, int]:
    """Replay capacities that hold every transition of a cross-training run (so nothing is ever
    overwritten and sampling is as with unbounded buffers), capped at ``lower_cap``/``upper_cap``.

    Lower: at most E_c * T_l lower steps, plus the episodes the worlds have under way when the run
    stops or is interrupted (B each time; room for two). Upper (SB3 splits it evenly over the worlds): at most
    ``T_l // h_min + 2`` rounds of I decisions per episode, and a world plays about E_c / B episodes;
    the per-world share gets two episodes and a factor 2 of slack, since worlds finish unevenly.
    """
    lower = min(lower_cap, (e_c + 2 * n_worlds) * max_steps)
    per_world = 2 * (-(-e_c // n_worlds) + 2) * decisions_per_episode(max_steps, n_pursuers, h_min)
    return int(lower), int(min(upper_cap, per_world * n_worlds))


class LowerCrossTrainer:
    """The lower layer inside the options wrapper during cross-training (Algorithm 1, lines 15-17).

    Acts as the embedded lower policy (the MADDPG actors plus Gaussian exploration noise) and as
    the wrapper's ``lower_step_callback``: every lower step goes into a one-env multi-agent replay
    buffer and the model takes ``gradient_steps`` updates every ``train_freq`` lower steps. With
    the batched wrapper (:class:`~swarm_gym.envs.hrl_vec.SwarmHRLVecEnv`) a hook call brings the
    W worlds that stepped together; each is one lower step, so the updates per stored transition
    are the same at any number of worlds.

    :param model: the MADDPG model.
    :param train_freq: lower steps between updates.
    :param gradient_steps: gradient steps per update.
    :param noise_std: exploration noise (scaled actions); 0 for none.
    :param buffer_size: replay capacity (lower steps; :func:`cross_buffer_sizes` sizes it to a run).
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
        # a buffer of its own, sized to the run (the model's may hold millions of empty rows that every
        # checkpoint would pickle); resuming replaces it with the one saved
        model.replay_buffer = MultiAgentReplayBuffer(buffer_size, model.observation_space, model.action_space,
                                                     device=model.device, n_envs=1)

    def predict(self, obs: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, None]:
        action, _ = self.model.predict(obs, deterministic=True)
        if self.noise_std > 0:
            action = np.clip(action + self.rng.normal(0.0, self.noise_std, size=action.shape), -1.0, 1.0)
        return action.astype(np.float32), None

    def __call__(self, t: dict[str, Any]) -> None:
        if "worlds" in t:                               # W worlds of the batched wrapper
            self.model.replay_buffer.add_rows(t["obs"], t["next_obs"], t["action"], t["agent_rewards"],
                                              t["agent_active_before"], t["agent_active"], t["terminated"],
                                              t["truncated"])
            n = len(t["worlds"])
        else:                                           # one SwarmHRL-v0 env
            info = {"agent_rewards": t["agent_rewards"], "agent_active": t["agent_active"],
                    "TimeLimit.truncated": bool(t["truncated"] and not t["terminated"])}
            self.model.replay_buffer.add(t["obs"][None], t["next_obs"][None], t["action"][None],
                                         np.array([float(np.sum(t["agent_rewards"]))]),
                                         np.array([bool(t["terminated"] or t["truncated"])]), [info])
            n = 1
        due = (self.steps + n) // self.train_freq - self.steps // self.train_freq
        self.steps += n
        self.model.num_timesteps += n
        if due and self.model.replay_buffer.size() >= self.model.batch_size:
            self.model.train(self.gradient_steps * due, self.model.batch_size)
            self.updates += self.gradient_steps * due


class CrossTrainingCallback(BaseCallback):
    """Stops after E_c episodes in all (over every world), records the learning curve, checkpoints
    every K episodes."""

    def __init__(self, run: ITMRun, target_episodes: int) -> None:
        super().__init__()
        self.run = run
        self.target = target_episodes
        self._ep_return: np.ndarray | None = None

    def _store_last_transition(self) -> None:
        """SB3 stores a step's transition after the callbacks and skips it when one stops the run:
        store the episode's last transition here, so that the buffer a stopped run leaves (and
        resumes from) has every step that ``num_timesteps`` counts."""
        loc = self.locals
        self.model._store_transition(loc["replay_buffer"], loc["buffer_actions"], loc["new_obs"], loc["rewards"],
                                     loc["dones"], loc["infos"])

    def _on_step(self) -> bool:
        rewards = np.asarray(self.locals["rewards"], dtype=np.float64).reshape(-1)
        if self._ep_return is None:
            self._ep_return = np.zeros_like(rewards)
        self._ep_return += rewards
        run = self.run
        for b in np.flatnonzero(np.asarray(self.locals["dones"])).tolist():   # loop over finished worlds
            info = self.locals["infos"][b]
            run.state["cross_episodes"] += 1
            ret = float(self._ep_return[b])
            run.curve.append((run.state["cross_episodes"], self.num_timesteps, ret,
                              float(info.get("is_success", False)), info.get("captures", 0), info.get("arrivals", 0)))
            self.logger.record("hrl/episode_return", ret)
            self.logger.dump(self.num_timesteps)          # one TensorBoard point per cross-training episode
            if run.lower is not None and run.lower_trainer is not None:   # the lower layer's (tb/lower_cross)
                run.lower.logger.record("lower/steps", run.lower_trainer.steps)
                run.lower.logger.record("lower/updates", run.lower_trainer.updates)
                run.lower.logger.dump(run.lower.num_timesteps)
            self._ep_return[b] = 0.0
            if run.state["cross_episodes"] % run.config.checkpoint_every == 0:
                run.checkpoint()
            if run.state["cross_episodes"] >= self.target or stop_requested():   # SIGINT: stop here, checkpointed
                self._store_last_transition()
                return False
        return True

"""Cross-training (Algorithm 1, lines 12-26): the lower layer learning inside the options wrapper,
the upper layer's reward scale, and the callback that counts, records and checkpoints the
cross-training episodes (and stops the run at the end of a step, for an exact resume), on what
:class:`CrossTrainingRun` names of the run."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.type_aliases import TrainFreq, TrainFrequencyUnit
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvStepReturn
from tqdm.auto import tqdm

from agents.common.interrupt import stop_requested
from agents.lower import MADDPG
from agents.lower.buffers import MultiAgentReplayBuffer

if TYPE_CHECKING:
    from agents.itm.config import ITMConfig
    from agents.itm.run_state import RunState
    from agents.upper import IMVEDQN
    from agents.upper.callbacks import EnsembleCallback


def decisions_per_episode(max_steps: int, n_pursuers: int, h_min: int) -> int:
    """An upper bound on one world's upper decisions in an episode: at most ``T_l // h_min + 2``
    rounds of at most I decisions."""
    return (max_steps // max(1, h_min) + 2) * n_pursuers


def cross_buffer_sizes(e_c: int, n_worlds: int, max_steps: int, n_pursuers: int, h_min: int, *,
                       upper_cap: int, lower_cap: int = 100_000) -> tuple[int, int]:
    """Replay capacities that hold every transition of a cross-training run (so nothing is ever
    overwritten and sampling is as with unbounded buffers), capped at ``lower_cap``/``upper_cap``
    (the upper layer's ``buffer_size``, ``ITMConfig.upper_kwargs``).

    Lower: at most E_c * T_l lower steps, plus the episodes the worlds have under way when the run
    stops or is interrupted (B each time; room for two). Upper (SB3 splits it evenly over the worlds): at most
    ``T_l // h_min + 2`` rounds of I decisions per episode, and a world plays about E_c / B episodes;
    the per-world share gets two episodes and a factor 2 of slack, since worlds finish unevenly.
    """
    lower = min(lower_cap, (e_c + 2 * n_worlds) * max_steps)
    per_world = 2 * (-(-e_c // n_worlds) + 2) * decisions_per_episode(max_steps, n_pursuers, h_min)
    return int(lower), int(min(upper_cap, per_world * n_worlds))


class ScaledReward(VecEnvWrapper):
    """The upper layer's rewards times ``scale`` (``ITMConfig.upper_reward_scale``)."""

    def __init__(self, venv: VecEnv, scale: float) -> None:
        super().__init__(venv)
        self.scale = float(scale)

    def reset(self):  # noqa: ANN201 - VecEnvObs
        return self.venv.reset()

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        return obs, rewards * self.scale, dones, infos


class LowerCrossTrainer:
    """The lower layer inside the options wrapper during cross-training (Algorithm 1, lines 15-17).

    Acts as the embedded lower policy (the MADDPG actors plus Gaussian exploration noise) and as
    the wrapper's ``lower_step_callback``: every lower step goes into a one-env multi-agent replay
    buffer and the model takes ``gradient_steps`` updates every ``train_freq`` lower steps. With
    the batched wrapper (:class:`~swarm_gym.envs.hrl_vec.SwarmHRLVecEnv`) a hook call brings the
    W worlds that stepped together; each is one lower step, so the updates per stored transition
    are the same at any number of worlds. The buffer keeps the model's n-step returns (its
    pre-training's: 8 steps at gamma 0.9 by default), each world's rows linked to its next ones
    (:meth:`~agents.lower.buffers.MultiAgentReplayBuffer.add_rows`; cross-training once swapped in
    one-step returns).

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
        old = model.replay_buffer
        n_steps = int(getattr(old, "n_steps", 1)) if old is not None else 1
        gamma = float(getattr(old, "gamma", model.gamma)) if old is not None else model.gamma
        model.replay_buffer = MultiAgentReplayBuffer(buffer_size, model.observation_space, model.action_space,
                                                     device=model.device, n_envs=1, n_steps=n_steps, gamma=gamma)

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
                                              t["truncated"], worlds=t["worlds"])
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


class CrossTrainingRun(Protocol):
    """What cross-training's callback and the exact resume (:mod:`agents.itm.resume`) use of a run
    (:class:`~agents.itm.run.ITMRun`): its configuration and state, the models and what trains
    them, the learning curve, the progress display and the checkpoint."""

    config: ITMConfig
    state: RunState
    #: (episode, upper timestep, return, win, captures, arrivals) per cross-training episode
    curve: list[tuple[Any, ...]]
    upper: IMVEDQN | None
    lower: MADDPG | None
    lower_trainer: LowerCrossTrainer | None
    ens_cb: EnsembleCallback | None
    env: VecEnv | None
    #: called with the cross-training episodes in all after each one (a caller's progress display)
    on_episode: Callable[[int], None] | None

    @property
    def progress_bar(self) -> bool: ...

    def checkpoint(self, exact: bool = False) -> None: ...


class CrossTrainingCallback(BaseCallback):
    """Stops after E_c episodes in all (over every world), records the learning curve, checkpoints
    every K episodes, and shows them: a bar over the episodes up to the target (with the run's
    ``progress_bar``; SB3's own bar counts upper decisions against an upper bound on them, and the
    run ends before it is reached) and the run's ``on_episode`` hook.

    An early stop (Ctrl-C, a run's ``until_episodes``) ends the run after the episode that reached
    it, with the step finished as SB3 would finish it (:meth:`finish_step`), so that ``--resume``
    continues exactly (:mod:`agents.itm.resume`)."""

    def __init__(self, run: CrossTrainingRun, target_episodes: int) -> None:
        super().__init__()
        self.run = run
        self.target = target_episodes
        #: the episodes counted of the target (a resumed run starts at its count)
        self.bar = tqdm(total=target_episodes, initial=min(run.state.cross_episodes, target_episodes),
                        desc="cross-training", unit="episode", disable=not run.progress_bar)
        self._ep_return: np.ndarray | None = None
        #: steps left in the upper model's ``train_freq`` window when an early stop ended the run
        self.window_left = 0
        self._train_freq: TrainFreq | None = None       # the model's own, while a resumed run ends a window
        #: (world, success, captures, arrivals) of episodes that ended in the step of an early stop
        #: after the one that stopped it; the resumed run counts them first
        self.pending: list[list[Any]] = []
        #: the step of the stop was left as at E_c, since its pending episodes end the run
        self.step_unfinished = False

    def ep_return(self, n_envs: int) -> np.ndarray:
        """The return so far of every world's episode under way."""
        return np.zeros(n_envs) if self._ep_return is None else self._ep_return.copy()

    def set_ep_return(self, returns: np.ndarray) -> None:
        self._ep_return = np.array(returns, dtype=np.float64)

    def _on_training_start(self) -> None:
        if self.window_left > 0:            # resumed: the first rollout collects the rest of the stopped window
            self._train_freq = self.model.train_freq
            self.model.train_freq = TrainFreq(self.window_left, self._train_freq.unit)
            self.window_left = 0

    def _on_rollout_end(self) -> None:
        self._restore_train_freq()

    def _restore_train_freq(self) -> None:
        if self._train_freq is not None:
            self.model.train_freq, self._train_freq = self._train_freq, None

    def _store_last_transition(self) -> None:
        """SB3 stores a step's transition after the callbacks and skips it when one stops the run:
        store the episode's last transition here, so that the buffer a stopped run leaves (and
        resumes from) has every step that ``num_timesteps`` counts."""
        loc = self.locals
        self.model._store_transition(loc["replay_buffer"], loc["buffer_actions"], loc["new_obs"], loc["rewards"],
                                     loc["dones"], loc["infos"])

    def finish_step(self) -> None:
        """The rest of the step after the callbacks, as SB3 2.7's ``collect_rollouts`` and ``learn``
        do it when a step goes on: episode statistics, the transition, the progress (exploration
        schedule), the target-network update (``_on_step``), episode counts and log dumps, and the
        gradient steps that end a full ``train_freq`` window; or else the steps left in it."""
        loc, model = self.locals, self.model
        model._update_info_buffer(loc["infos"], loc["dones"])
        self._store_last_transition()
        model._update_current_progress_remaining(model.num_timesteps, model._total_timesteps)
        model._on_step()
        for done in np.asarray(loc["dones"]).tolist():
            if done:
                model._episode_num += 1
                if loc["log_interval"] is not None and model._episode_num % loc["log_interval"] == 0:
                    model.dump_logs()
        freq, collected = loc["train_freq"], int(loc["num_collected_steps"])
        self._restore_train_freq()
        if freq.unit == TrainFrequencyUnit.STEP and collected < freq.frequency:
            self.window_left = freq.frequency - collected
            return
        self.window_left = 0
        if model.num_timesteps > 0 and model.num_timesteps > model.learning_starts:
            steps = model.gradient_steps if model.gradient_steps >= 0 else collected * model.n_envs
            if steps > 0:
                model.train(batch_size=model.batch_size, gradient_steps=steps)

    def _count(self, b: int, success: float, captures: int, arrivals: int) -> None:
        """One finished episode of world ``b``: the counter, the curve, TensorBoard, a checkpoint every K."""
        run, upper = self.run, self.run.upper
        assert upper is not None and self._ep_return is not None
        run.state.cross_episodes += 1
        self.bar.update(1)
        if run.on_episode is not None:
            run.on_episode(run.state.cross_episodes)
        ret = float(self._ep_return[b])
        run.curve.append((run.state.cross_episodes, upper.num_timesteps, ret, success, captures, arrivals))
        upper.logger.record("hrl/episode_return", ret)
        upper.logger.dump(upper.num_timesteps)          # one TensorBoard point per cross-training episode
        if run.lower is not None and run.lower_trainer is not None:   # the lower layer's (tb/lower_cross)
            run.lower.logger.record("lower/steps", run.lower_trainer.steps)
            run.lower.logger.record("lower/updates", run.lower_trainer.updates)
            run.lower.logger.dump(run.lower.num_timesteps)
        self._ep_return[b] = 0.0
        if run.state.cross_episodes % run.config.checkpoint_every == 0:
            run.checkpoint()

    def count_pending(self) -> None:
        """A resumed run: count (up to the target) the episodes that ended in the step of the stop
        after the one that stopped it, as the run that never stopped counted them in that step."""
        while self.pending and self.run.state.cross_episodes < self.target:
            b, success, captures, arrivals = self.pending.pop(0)
            self._count(int(b), float(success), int(captures), int(arrivals))

    def _on_step(self) -> bool:
        rewards = np.asarray(self.locals["rewards"], dtype=np.float64).reshape(-1)
        if self._ep_return is None:
            self._ep_return = np.zeros_like(rewards)
        self._ep_return += rewards
        run, infos = self.run, self.locals["infos"]
        summary = [(int(b), float(infos[b].get("is_success", False)), int(infos[b].get("captures", 0)),
                    int(infos[b].get("arrivals", 0))) for b in np.flatnonzero(np.asarray(self.locals["dones"]))]
        for n, episode in enumerate(summary):                              # loop over finished worlds
            self._count(*episode)
            if run.state.cross_episodes >= run.config.e_c:                # the end of the run: stop here
                self._store_last_transition()
                return False
            # Ctrl-C or a budget (until_episodes): stop after this episode, between two steps; the
            # step's other finished episodes are counted first on resume
            if run.state.cross_episodes >= self.target or stop_requested():
                self.pending = [list(e) for e in summary[n + 1:]]
                if run.state.cross_episodes + len(self.pending) < run.config.e_c:
                    self.finish_step()
                else:           # they end the run: stop as at E_c; the resumed run only counts them
                    self._store_last_transition()
                    self.step_unfinished = True
                return False
        return True

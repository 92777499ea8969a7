"""The integration training method (ITM) of UQ-HRL: Algorithm 1 of the paper (Sec. IV-D).

Three phases, each checkpointed so that an interrupted run resumes where it stopped:

1. pre-train the upper layer (:class:`~agents.upper.IMVEDQN`) on ``SwarmAlloc-v0`` for E_pu
   episodes (lines 1-5, :func:`agents.upper.pretrain.pretrain_upper`);
2. pre-train the lower layer (:class:`~agents.lower.MADDPG`) on ``SwarmPath-v0`` for E_pl
   episodes (lines 6-11, :func:`agents.lower.pretrain.pretrain_lower`);
3. cross-train both on ``SwarmHRL-v0`` for E_c episodes (lines 12-26): the upper model learns the
   options wrapper's decisions with the eq. 22 reward; the embedded lower model acts with a little
   exploration noise, every lower step is stored in its replay buffer and it trains on its own
   schedule (:class:`LowerCrossTrainer`); :class:`~agents.upper.callbacks.EnsembleCallback` trains the
   ensemble M_phi and rewrites H (eq. 21) before every option.

Ablations (paper Sec. V-D/V-E): ``ITM/UL`` skips the upper pre-training, ``ITM/LL`` the lower,
``ITM/UL&LL`` both; ``H13``/``H16``/``H19`` fix H; ``noIMVE`` keeps the ensemble for H but drops
the IMVE loss (the paper's HRL/IMVE).

Artefacts under ``out``: ``state.json`` (phase, counters), ``upper_pretrain/``, ``lower_pretrain/``,
``cross/`` (models, replay buffers, callback state), ``upper.zip`` and ``lower.zip`` (final models),
``h_history.csv`` + ``h_over_time.png`` (the paper's Fig. 8), ``cross_curve.csv/png`` (Fig. 5-style
learning curve), ``tb/`` (TensorBoard), ``config.json``.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import io
import json
import time
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.logger import configure
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

import swarm_gym  # noqa: F401  (registers the envs)
from agents.lower import MADDPG
from agents.lower.buffers import MultiAgentReplayBuffer
from agents.upper import IMVEDQN
from agents.upper.callbacks import EnsembleCallback
from agents.upper.pretrain import InstancePool
from swarm_gym.envs.hrl import SwarmHRLEnv
from swarm_gym.io import atomic_write, atomic_write_text
from swarm_gym.scenario import resolve
from swarm_gym.validation import check_int

PHASES = ("upper", "lower", "cross", "done")


@dataclass(frozen=True)
class ITMConfig:
    """Budgets and switches of one ITM run.

    :param e_pu: E_pu, upper pre-training episodes (one allocation round each).
    :param e_pl: E_pl, lower pre-training episodes (of every one of ``lower_envs`` worlds).
    :param e_c: E_c, cross-training episodes.
    :param n_instances: size of the pool of random training instances (the paper: 100).
    :param lower_envs: batched worlds of the lower pre-training.
    :param pretrain_upper: run phase 1 (False: the ITM/UL ablation).
    :param pretrain_lower: run phase 2 (False: the ITM/LL ablation).
    :param fixed_h: fix H (the paper's H = 13, 16, 19 ablation); None: adaptive (eq. 21).
    :param use_imve: add the IMVE loss (eqs. 26-27) in cross-training.
    :param upper_random_start: SwarmAlloc-v0's ``random_start`` in the upper pre-training: rounds
        start after up to this many steps of greedy pursuit (ours; at t = 0 eq. 43 is nearly additive
        and a model pre-trained only there allocates badly mid-game; docs/experiments.md).
    :param lower_warm_start: ``"lead"`` (default, ours) behaviour-clones lead pursuit
        (:class:`~swarm_gym.policies.LeadPursuit`) before the lower pre-training and anchors the
        actors to it (see :func:`~agents.lower.pretrain.pretrain_lower`); ``"pursuit"`` clones
        straight-line pursuit; None starts from random actors as the paper does (measured:
        docs/experiments.md).
    :param lower_train_freq: lower gradient updates every this many lower steps in cross-training.
    :param lower_gradient_steps: gradient steps per lower update.
    :param lower_noise: std of the lower layer's exploration noise in cross-training.
    :param cross_train_upper: update the upper Q-network in cross-training. The quick preset turns
        it off (ours, a budget choice): six episodes of eq. 22 returns, hundreds of times larger than
        the pre-training rewards, only disturb the pre-trained allocation (docs/experiments.md); the
        ensemble still learns and sets H, the lower layer still learns. The paper preset trains it.
    :param upper_reward_scale: factor on the upper layer's rewards in cross-training (ours). Eq. 22
        puts hundreds of pursuer-steps of path reward into one decision's reward, three orders of
        magnitude above the allocation rewards the upper model was pre-trained on; scaling keeps
        the pre-trained Q-values meaningful (the greedy action is unchanged by a constant factor).
        Default 1 (the paper's); 1e-3 did not help (docs/experiments.md).
    :param round_path_weight: factor on eq. 22's ``sum r_path`` term in cross-training
        (:class:`~swarm_gym.envs.hrl.SwarmHRLEnv`'s ``path_weight``; 1: the paper's).
    :param outcome_reward: +/- this at the end of a cross-training episode won / lost by the
        pursuers (``SwarmHRLEnv``'s ``outcome_reward``; 0: the paper's eq. 22).
    :param checkpoint_every: cross-training episodes between checkpoints.
    :param upper_kwargs: IMVEDQN arguments for cross-training.
    :param truncation: TruncationConfig fields (eqs. 21, 23, 28).
    :param ensemble: ensemble arguments.
    :param overrides: ScenarioConfig overrides for every phase (e.g. ``max_steps``).
    :param option_discount: ``"option"``: gamma^(k / H_base) for an option of k lower steps and 1
        inside a round (semi-MDP); ``"decision"``: gamma per decision.
    """

    scenario: str = "V10"
    e_pu: int = 300
    e_pl: int = 20
    e_c: int = 60
    n_instances: int = 100
    lower_envs: int = 8
    pretrain_upper: bool = True
    pretrain_lower: bool = True
    fixed_h: int | None = None
    use_imve: bool = True
    upper_random_start: int = 150
    lower_warm_start: str | None = "lead"
    lower_train_freq: int = 8
    lower_gradient_steps: int = 1
    lower_noise: float = 0.05
    cross_train_upper: bool = True
    upper_reward_scale: float = 1.0
    round_path_weight: float = 1.0
    outcome_reward: float = 0.0
    checkpoint_every: int = 5
    option_discount: str = "decision"
    overrides: dict[str, Any] = field(default_factory=dict)
    upper_kwargs: dict[str, Any] = field(default_factory=lambda: dict(
        learning_rate=1e-4, gamma=0.95, tau=1e-2, batch_size=120, buffer_size=50_000, learning_starts=120,
        gradient_steps=1, exploration_initial_eps=0.2, exploration_final_eps=0.02, exploration_fraction=0.3,
        imve_starts=20, ensemble_gradient_steps=0, policy_kwargs=dict(net_arch=[64, 64])))
    truncation: dict[str, Any] = field(default_factory=lambda: dict(h_base=19.0, omega3=4.0, h_min=13, h_max=19))
    ensemble: dict[str, Any] = field(default_factory=lambda: dict(n_members=5, hidden_sizes=(64, 64)))

    def __post_init__(self) -> None:
        for name in ("e_pu", "e_pl", "e_c", "lower_envs", "lower_train_freq", "checkpoint_every"):
            check_int(f"ITMConfig.{name}", getattr(self, name))
        if self.fixed_h is not None:
            check_int("ITMConfig.fixed_h", self.fixed_h)
        if self.option_discount not in ("option", "decision"):
            raise ValueError(f"ITMConfig.option_discount must be 'option' or 'decision', got {self.option_discount!r}")
        resolve(self.scenario, **self.overrides)

    def to_json(self) -> dict[str, Any]:
        return json.loads(json.dumps(dataclasses.asdict(self), default=list))


PRESETS: dict[str, dict[str, Any]] = {
    # the paper's budgets (Sec. V-A): E_pu = 300, E_pl = 20, E_c = 60, T_l = 300, 100 instances
    "paper": dict(e_pu=300, e_pl=20, e_c=60),
    # fits the demo's time on a 2-core machine
    "quick": dict(e_pu=150, e_pl=3, e_c=6, checkpoint_every=2, cross_train_upper=False),
}
ABLATIONS: dict[str, dict[str, Any]] = {
    "none": {},
    "ITM/UL": dict(pretrain_upper=False),
    "ITM/LL": dict(pretrain_lower=False),
    "ITM/UL&LL": dict(pretrain_upper=False, pretrain_lower=False),
    "H13": dict(fixed_h=13),
    "H16": dict(fixed_h=16),
    "H19": dict(fixed_h=19),
    "noIMVE": dict(use_imve=False),
}


def make_config(preset: str = "quick", ablation: str = "none", **overrides: Any) -> ITMConfig:
    """An ITMConfig from a preset, an ablation and field overrides."""
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; choose from {sorted(PRESETS)}")
    if ablation not in ABLATIONS:
        raise ValueError(f"unknown ablation {ablation!r}; choose from {sorted(ABLATIONS)}")
    return ITMConfig(**{**PRESETS[preset], **ABLATIONS[ablation], **overrides})


# --------------------------------------------------------------------------------------------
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
            self._ep_return = 0.0
            if run.state["cross_episodes"] % run.config.checkpoint_every == 0:
                run.checkpoint()
            if run.state["cross_episodes"] >= self.target:
                return False
        return True


class ITMRun:
    """One ITM run in a folder: phases, checkpoints, resume and artefacts."""

    def __init__(self, config: ITMConfig, out: str | Path, seed: int = 0, progress_bar: bool = False,
                 verbose: int = 0) -> None:
        self.config = config
        self.out = Path(out)
        self.seed = int(seed)
        self.progress_bar = progress_bar
        self.verbose = verbose
        self.state: dict[str, Any] = {"phase": "upper", "cross_episodes": 0, "seed": self.seed,
                                      "wall_seconds": {}}
        self.curve: list[tuple[Any, ...]] = []
        self.upper: IMVEDQN | None = None
        self.lower: MADDPG | None = None
        self.lower_trainer: LowerCrossTrainer | None = None
        self.ens_cb: EnsembleCallback | None = None
        self.env: DummyVecEnv | None = None
        self.until: int | None = None

    # ---- state -----------------------------------------------------------------------------
    @property
    def state_path(self) -> Path:
        return self.out / "state.json"

    def save_state(self) -> None:
        atomic_write_text(self.state_path, json.dumps(self.state, indent=2))

    def load_state(self) -> bool:
        if not self.state_path.exists():
            return False
        self.state = json.loads(self.state_path.read_text())
        saved = json.loads((self.out / "config.json").read_text())
        if saved != self.config.to_json():
            raise ValueError(f"--resume: the configuration differs from the one in {self.out / 'config.json'}")
        return True

    # ---- phases ----------------------------------------------------------------------------
    def run(self, resume: bool = False, until_episodes: int | None = None) -> ITMRun:
        """Run the phases not yet done; with ``until_episodes`` stop cross-training after that many
        episodes in all (a budgeted session), leaving a checkpoint that ``resume=True`` continues."""
        self.until = until_episodes
        self.out.mkdir(parents=True, exist_ok=True)
        if resume and self.load_state():
            if self.verbose:
                print(f"resuming {self.out} at phase {self.state['phase']}")
        else:
            if (self.out / "state.json").exists():
                raise ValueError(f"{self.out} holds a run already; pass resume=True (--resume) or another folder")
            atomic_write_text(self.out / "config.json", json.dumps(self.config.to_json(), indent=2))
            self.save_state()
        th.set_num_threads(1)
        if self.state["phase"] == "upper":
            self._timed("upper", self.phase_upper)
            self.state["phase"] = "lower"
            self.save_state()
        if self.state["phase"] == "lower":
            self._timed("lower", self.phase_lower)
            self.state["phase"] = "cross"
            self.save_state()
        if self.state["phase"] == "cross":
            self._timed("cross", self.phase_cross)
            if self.state["cross_episodes"] >= self.config.e_c:
                self.state["phase"] = "done"
            self.save_state()
        return self

    def _timed(self, name: str, fn: Any) -> None:
        t0 = time.perf_counter()
        fn()
        self.state["wall_seconds"][name] = self.state["wall_seconds"].get(name, 0.0) + time.perf_counter() - t0

    def phase_upper(self) -> None:
        from agents.upper.pretrain import pretrain_upper

        if not self.config.pretrain_upper:
            return
        cfg = self.config
        pretrain_upper(resolve(cfg.scenario, **cfg.overrides), episodes=cfg.e_pu, n_instances=cfg.n_instances,
                       seed=self.seed, out_dir=self.out / "upper_pretrain", verbose=self.verbose,
                       hyperparams={"policy_kwargs": cfg.upper_kwargs.get("policy_kwargs", {})},
                       env_kwargs={"random_start": cfg.upper_random_start})

    def phase_lower(self) -> None:
        from agents.lower.pretrain import pretrain_lower

        if not self.config.pretrain_lower:
            return
        pretrain_lower(self.config.scenario, episodes=self.config.e_pl, n_envs=self.config.lower_envs,
                       seed=self.seed, out_dir=self.out / "lower_pretrain", progress_bar=self.progress_bar,
                       warm_start=self.config.lower_warm_start, verbose=self.verbose, **self.config.overrides)

    # ---- cross-training --------------------------------------------------------------------
    def _make_env(self) -> DummyVecEnv:
        cfg = self.config
        pool = np.random.default_rng(self.seed).integers(0, 2**31 - 1, cfg.n_instances)

        def make() -> gym.Env:
            env = SwarmHRLEnv(cfg.scenario, lower_policy=self.lower_trainer, lower_step_callback=self.lower_trainer,
                              path_weight=cfg.round_path_weight, outcome_reward=cfg.outcome_reward, **cfg.overrides)
            env = Monitor(InstancePool(env, pool, seed=self.seed + 2))        # episode returns unscaled
            if cfg.upper_reward_scale != 1.0:
                env = gym.wrappers.TransformReward(env, lambda r: cfg.upper_reward_scale * r)
            return env

        return DummyVecEnv([make])

    def _build_lower(self, cross: Path, resume: bool) -> None:
        cfg = self.config
        path = cross / "lower.zip"
        if not (resume and path.exists()):
            path = self.out / "lower_pretrain" / "model.zip"
        if path.exists():
            self.lower = MADDPG.load(path, device="cpu")
        else:                                         # ITM/LL: a fresh lower model
            from swarm_gym.envs.path import SwarmPathVecEnv

            self.lower = MADDPG("MlpPolicy", SwarmPathVecEnv(1, cfg.scenario, seed=self.seed, **cfg.overrides),
                                seed=self.seed,
                                policy_kwargs=dict(share_actor="level"))
        self.lower_trainer = LowerCrossTrainer(self.lower, cfg.lower_train_freq, cfg.lower_gradient_steps,
                                               cfg.lower_noise, seed=self.seed + 3)
        if resume and (cross / "lower_buffer.pkl").exists():
            self.lower.load_replay_buffer(cross / "lower_buffer.pkl")
            self.lower_trainer.steps = int(self.state.get("lower_steps", 0))
        self.lower.set_logger(configure(str(self.out / "tb" / "lower_cross"), ["tensorboard"]))

    def _build_upper(self, cross: Path, resume: bool) -> None:
        cfg = self.config
        use_ensemble = cfg.use_imve or cfg.fixed_h is None
        kwargs = dict(cfg.upper_kwargs)
        if not cfg.use_imve:
            kwargs["imve_coef"] = 0.0
        if not cfg.cross_train_upper:                 # acts (nearly) greedily, collects data, no Q updates
            eps = float(kwargs.get("exploration_final_eps", 0.02))
            kwargs.update(gradient_steps=0, exploration_initial_eps=eps, exploration_final_eps=eps)
        if cfg.option_discount == "option":
            from agents.upper.buffers import OptionDictReplayBuffer

            kwargs["replay_buffer_class"] = OptionDictReplayBuffer
            kwargs["replay_buffer_kwargs"] = dict(gamma=float(kwargs.get("gamma", 0.95)),
                                                  h_ref=float(cfg.truncation.get("h_base", 16.0)))
        if resume and (cross / "upper.zip").exists():
            self.upper = IMVEDQN.load(cross / "upper.zip", env=self.env, device="cpu")
            self.upper.load_replay_buffer(cross / "upper_buffer.pkl")
        else:
            self.upper = IMVEDQN("SwarmQPolicy", self.env, use_ensemble=use_ensemble, seed=self.seed,
                                 truncation_kwargs=cfg.truncation, ensemble_kwargs=cfg.ensemble,
                                 verbose=self.verbose, **kwargs)
            pre = self.out / "upper_pretrain" / "model.zip"
            if pre.exists():
                self.upper.policy.load_state_dict(IMVEDQN.load(pre, device="cpu").policy.state_dict())
        self.upper.set_logger(configure(str(self.out / "tb" / "cross"), ["tensorboard", "csv"]))

    def phase_cross(self) -> None:
        cfg = self.config
        cross = self.out / "cross"
        resume = self.state["cross_episodes"] > 0
        self._build_lower(cross, resume)
        self.env = self._make_env()
        self._build_upper(cross, resume)
        self.ens_cb = EnsembleCallback(fixed_h=cfg.fixed_h,
                                       min_transitions=cfg.upper_kwargs.get("learning_starts", 120))
        if resume:
            self._load_callback_state(cross)
            if cfg.fixed_h is None and self.ens_cb.last_h:
                self.env.env_method("set_interaction_step", self.ens_cb.last_h.get(0, 16))
        target = cfg.e_c if self.until is None else min(cfg.e_c, self.until)
        remaining = target - self.state["cross_episodes"]
        if remaining > 0:
            cross_cb = CrossTrainingCallback(self, target)
            # an upper bound on upper steps (decisions); the callback stops at E_c episodes
            sc = resolve(cfg.scenario, **cfg.overrides)
            budget = remaining * (sc.max_steps // int(cfg.truncation.get("h_min", 1)) + 2) * sc.n_pursuers
            self.upper.learn(budget, callback=CallbackList([self.ens_cb, cross_cb]), progress_bar=self.progress_bar,
                             reset_num_timesteps=not resume)
        self.checkpoint()
        self.write_artifacts()
        if self.state["cross_episodes"] >= cfg.e_c:
            atomic_write(self.out / "upper.zip", lambda tmp: self.upper.save(tmp))
            atomic_write(self.out / "lower.zip", lambda tmp: self.lower.save(tmp))

    # ---- checkpoints and artefacts ---------------------------------------------------------
    def checkpoint(self) -> None:
        cross = self.out / "cross"
        assert self.upper is not None and self.lower is not None and self.ens_cb is not None
        atomic_write(cross / "upper.zip", lambda tmp: self.upper.save(tmp))
        atomic_write(cross / "upper_buffer.pkl", lambda tmp: self.upper.save_replay_buffer(tmp))
        atomic_write(cross / "lower.zip", lambda tmp: self.lower.save(tmp))
        atomic_write(cross / "lower_buffer.pkl", lambda tmp: self.lower.save_replay_buffer(tmp))
        cb = self.ens_cb
        atomic_write_text(cross / "callback.json", json.dumps({
            "rounds": cb.rounds, "episodes": cb.episodes, "h_history": cb.h_history,
            "last_h": {str(k): v for k, v in cb.last_h.items()}, "wins": list(cb.wins), "curve": self.curve}))
        self.state["lower_steps"] = self.lower_trainer.steps if self.lower_trainer else 0
        self.state["upper_timesteps"] = int(self.upper.num_timesteps)
        self.save_state()
        if self.verbose:
            print(f"checkpoint: {self.state['cross_episodes']} cross-training episodes")

    def _load_callback_state(self, cross: Path) -> None:
        data = json.loads((cross / "callback.json").read_text())
        cb = self.ens_cb
        cb.rounds, cb.episodes = int(data["rounds"]), int(data["episodes"])
        cb.h_history = [tuple(x) for x in data["h_history"]]
        cb.last_h = {int(k): int(v) for k, v in data["last_h"].items()}
        cb.wins.extend(data["wins"])
        self.curve = [tuple(x) for x in data["curve"]]

    def write_artifacts(self) -> None:
        """h_history.csv + h_over_time.png (Fig. 8), cross_curve.csv/png."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        cb = self.ens_cb
        assert cb is not None
        buf = io.StringIO()
        w = csv.writer(buf)
        w.writerow(["upper_timestep", "H", "V_hat"])
        w.writerows(cb.h_history)
        atomic_write_text(self.out / "h_history.csv", buf.getvalue())
        buf = io.StringIO()
        w = csv.writer(buf)
        w.writerow(["episode", "upper_timestep", "return", "win", "captures", "arrivals"])
        w.writerows(self.curve)
        atomic_write_text(self.out / "cross_curve.csv", buf.getvalue())

        fig, ax = plt.subplots(figsize=(6, 3.2))
        if cb.h_history:
            hist = np.asarray(cb.h_history, dtype=np.float64)
            ax.plot(hist[:, 0], hist[:, 1], ".", ms=3, alpha=0.5, label="H per option")
            k = max(1, len(hist) // 20)
            csum = np.concatenate([[0.0], np.cumsum(hist[:, 1])])
            lo = np.maximum(np.arange(len(hist)) - k + 1, 0)
            trailing = (csum[1:] - csum[lo]) / (np.arange(len(hist)) - lo + 1)      # no edge artefacts
            ax.plot(hist[:, 0], trailing, label=f"trailing mean of {k}")
            ax.legend()
        else:
            h = self.config.fixed_h or 16
            ax.axhline(h, label=f"fixed H = {h}")
            ax.legend()
        ax.set_xlabel("upper-layer step")
        ax.set_ylabel("interaction step H")
        ax.set_title(f"H during cross-training ({self.config.scenario})")
        fig.tight_layout()
        atomic_write(self.out / "h_over_time.png", lambda tmp: fig.savefig(tmp, dpi=120))
        plt.close(fig)

        fig, (a1, a2) = plt.subplots(1, 2, figsize=(9, 3.2))
        if self.curve:
            c = np.asarray([row[:4] for row in self.curve], dtype=np.float64)
            a1.plot(c[:, 0], c[:, 2], "o-", ms=3)
            wins = np.cumsum(c[:, 3]) / np.arange(1, len(c) + 1)
            a2.plot(c[:, 0], 100 * wins, "o-", ms=3)
        a1.set_xlabel("cross-training episode")
        a1.set_ylabel("episode return (eq. 22 summed)")
        a2.set_xlabel("cross-training episode")
        a2.set_ylabel("running win rate (%)")
        fig.suptitle(f"Cross-training on {self.config.scenario}")
        fig.tight_layout()
        atomic_write(self.out / "cross_curve.png", lambda tmp: fig.savefig(tmp, dpi=120))
        plt.close(fig)


def train_itm(scenario: str = "V10", preset: str = "quick", ablation: str = "none", seed: int = 0,
              out: str | Path = "runs/itm", resume: bool = False, progress_bar: bool = False, verbose: int = 0,
              until_episodes: int | None = None, **overrides: Any) -> ITMRun:
    """Run (or resume) the integration training method; returns the run (see :meth:`ITMRun.run`).

    ``overrides`` are ITMConfig fields (e.g. ``e_c=10``)."""
    config = make_config(preset, ablation, scenario=scenario, **overrides)
    run = ITMRun(config, out, seed=seed, progress_bar=progress_bar, verbose=verbose)
    return run.run(resume=resume, until_episodes=until_episodes)


def parse_overrides(items: list[str]) -> dict[str, Any]:
    """``["e_c=10", "outcome_reward=20", "cross_train_upper=false"]`` -> ITMConfig overrides; values
    are JSON (numbers, true/false, null, lists, objects), anything else a string."""
    names = {f.name for f in fields(ITMConfig)}
    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ValueError(f"--set expects KEY=VALUE, got {item!r}")
        if key in ("scenario",) or key not in names:
            raise ValueError(f"--set {key}: not an ITMConfig field; choose from {sorted(names - {'scenario'})}")
        try:
            out[key] = json.loads(raw)
        except json.JSONDecodeError:
            out[key] = raw
    return out


def _cli(args: argparse.Namespace) -> int:
    run = train_itm(args.scenario, args.preset, args.ablation, args.seed, args.out, resume=args.resume,
                    progress_bar=not args.no_progress, verbose=args.verbose, until_episodes=args.until_episodes,
                    **parse_overrides(args.set))
    print(json.dumps(run.state, indent=2))
    return 0


def add_cli(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("train", help="integration training method (Algorithm 1): pre-train, then cross-train")
    p.add_argument("--scenario", default="V10")
    p.add_argument("--preset", default="quick", choices=sorted(PRESETS))
    p.add_argument("--ablation", default="none", choices=sorted(ABLATIONS))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="runs/itm")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    p.add_argument("--until-episodes", type=int, default=None,
                   help="stop cross-training after this many episodes in all (resume later with --resume)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override an ITMConfig field of the preset, e.g. --set outcome_reward=20 (repeatable)")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--verbose", type=int, default=0)
    p.set_defaults(func=_cli)

"""The jobs of the reproduction (:mod:`agents.reproduce.jobs`): train an ITM run, train the
end-to-end baseline, evaluate a policy on an instance set; and the budgets of ``--quick`` and of
a full run.

Every job function takes ``job_dir`` and JSON arguments and returns a JSON dict. Policies are named
by a spec: ``{"kind": "scripted", "name": ...}`` (:data:`~agents.evaluation.scripted.SCRIPTED`),
``{"kind": "itm", "run": folder}`` (UQ-HRL, HRL/IMVE or an ablation, from an ITM folder) or
``{"kind": KIND, "model": path}`` with a KIND of :data:`LEARNERS` (``"e2e"``: the end-to-end baseline).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents.baselines.e2e_drl import EndToEndPolicy, itm_env_steps, train_e2e
from agents.evaluation.evaluate import evaluate
from agents.evaluation.scripted import scripted_policy
from agents.evaluation.trained import trained_policy
from agents.hrl.policy import HierarchicalPolicy
from agents.itm.branch import cross_train_from, pretrain_only
from agents.itm.config import ITMConfig, make_config
from agents.itm.run import train_itm
from swarm_gym.constants import EVAL_SEED, HELD_OUT_SEED
from swarm_gym.engine import SwarmEngine
from swarm_gym.scenario import ScenarioConfig, preset, scenario_name

#: ITMConfig fields of ``--quick``: a few episodes of 40 steps, no warm start (seconds per run); the
#: upper layer and its ensemble start learning after 10 batched decisions, so that H moves in the second
#: round of a 40-step episode (Fig. 8; the ensemble sees the replay buffer before SB3 stores the step)
QUICK_ITM: dict[str, Any] = dict(e_pu=4, e_pl=1, e_c=2, lower_envs=2, upper_random_start=10, lower_warm_start=None,
                                 n_instances=4, checkpoint_every=1, overrides={"max_steps": 40},
                                 imitation_iterations=1, imitation_games=4, imitation_updates=50,
                                 cross_guard_instances=20,
                                 upper_kwargs={**ITMConfig().upper_kwargs, "learning_starts": 10, "batch_size": 16})
#: the ITM preset of a full reproduction: the method as its results were measured (E_c = 30)
DEFAULT_PRESET = "method"
#: checkpoints of the end-to-end baseline per run in a reproduction (it resumes from the last)
E2E_CHECKPOINTS = 5
#: scripted policies played beside the learned ones (the paper's three non-learning baselines, our
#: reference that the upper layer imitates, and the greedy rules)
SCRIPTED_PLAYERS = ("expert_system", "game_theory", "heuristic", "threshold_intercept", "greedy_pursuit",
                    "greedy_lead", "nearest_chase")


#: the ScenarioConfig fields that a calibrated preset fits per size and obstacle count
#: (:func:`swarm_gym.scenario.calibrated_values`): the capture-radius scale and T_l, the episode's length
PHYSICS_FIELDS = ("capture_radius_scale", "max_steps")


def same_physics(name: str, physics: str) -> str:
    """The scenario spec of preset ``name``'s swarm and obstacles under preset ``physics``'s
    :data:`PHYSICS_FIELDS`: ``same_physics("v30-o8", "V20") == "V30-O8@V20"`` (:func:`scenario_config`)."""
    return f"{scenario_name(name)}@{scenario_name(physics)}"


def scenario_config(spec: str, max_steps: int | None = None) -> ScenarioConfig:
    """The world of an evaluation's scenario spec, parsed here alone: a preset name (``"V30"``: its
    own calibrated physics), or ``"NAME@PHYSICS"`` (``"V30-O8@V20"``, :func:`same_physics`): preset
    NAME's swarm and obstacles with preset PHYSICS's capture-radius scale and T_l, named by the spec
    in tables. ``max_steps`` (``--quick``'s) replaces either's T_l.

    :raises ValueError: NAME or PHYSICS is not a preset (one line, naming the preset list).
    """
    name, sep, physics = spec.partition("@")
    config = preset(name)
    if sep:
        source = preset(physics)
        config = config.replace(name=same_physics(name, physics), **{f: getattr(source, f) for f in PHYSICS_FIELDS})
    return config if max_steps is None else config.replace(max_steps=max_steps)


@dataclass(frozen=True)
class InstanceSet:
    """An evaluation instance set: instance k is the world of seed ``seed + k``
    (:func:`agents.evaluation.evaluate.instance_seeds`).

    :param name: its part of the evaluation jobs' keys and of the tables' file names.
    :param seed: its base seed.
    :param n: its instances.
    """

    name: str
    seed: int
    n: int

    @property
    def description(self) -> str:
        """``100 instances from seed 10000``."""
        return f"{self.n} instances from seed {self.seed}"

    def file(self, base: str) -> str:
        """The file stem of table ``base`` on this set: ``base`` on the fixed set, ``base_NAME`` on another."""
        return base if self.name == FIXED else f"{base}_{self.name}"

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, "seed": self.seed, "n": self.n}


#: the name of the paper-like fixed set (100 instances from EVAL_SEED), the figures' set
FIXED = "fixed"
#: the evaluation sets of a full reproduction: the paper-like fixed set (the calibration's), and the
#: held-out set of the learning measurements (bench.full_method's 1000 instances from seed 20000)
FULL_SETS = (InstanceSet(FIXED, EVAL_SEED, 100), InstanceSet("heldout", HELD_OUT_SEED, 1000))
#: ... and of ``--quick``
QUICK_SETS = (InstanceSet(FIXED, EVAL_SEED, 4), InstanceSet("heldout", HELD_OUT_SEED, 6))


@dataclass(frozen=True)
class Budget:
    """What one reproduction trains and evaluates on.

    :param quick: the tiny ``--quick`` budgets (a test's), else the ITM preset's.
    :param itm_preset: ITM budget preset (:data:`agents.itm.config.PRESETS`) of a full run.
    :param sets: the evaluation instance sets; the tables are written on each, the figures play the
        first (the fixed set).
    :param max_steps: episode length of the evaluation (None: the scenario's).
    """

    quick: bool = False
    itm_preset: str = DEFAULT_PRESET
    sets: tuple[InstanceSet, ...] = FULL_SETS
    max_steps: int | None = None
    itm_fields: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def make(cls, quick: bool, itm_preset: str = DEFAULT_PRESET) -> Budget:
        if quick:
            return cls(True, "quick", QUICK_SETS, 40, dict(QUICK_ITM))
        return cls(False, itm_preset, FULL_SETS, None, {})

    @property
    def fixed(self) -> InstanceSet:
        """The paper-like fixed set (the first of :attr:`sets`)."""
        return self.sets[0]

    @property
    def tag(self) -> str:
        """The budget's part of a job key (quick and full jobs never share a folder)."""
        return "quick" if self.quick else self.itm_preset

    def itm_config(self, scenario: str, ablation: str = "none") -> Any:
        return make_config(self.itm_preset, ablation, scenario=scenario, **self.itm_fields)

    def scenario(self, name: str) -> Any:
        return scenario_config(name, self.max_steps)

    def to_json(self) -> dict[str, Any]:
        return {"quick": self.quick, "itm_preset": self.itm_preset, "sets": [s.to_json() for s in self.sets],
                "max_steps": self.max_steps, "itm_fields": self.itm_fields}


# --------------------------------------------------------------------------------------------
# job functions
def pretrain_job(job_dir: str, scenario: str, preset_name: str, seed: int, fields: dict[str, Any]) -> dict[str, Any]:
    """Pre-train (or resume pre-training) both layers of the full method in ``job_dir/run``, for the
    runs that branch from it (:mod:`agents.itm.branch`)."""
    config = make_config(preset_name, "none", scenario=scenario, **fields)
    run = pretrain_only(config, Path(job_dir) / "run", seed)
    return {"run": str(run), "state": json.loads((run / "state.json").read_text())}


def itm_job(job_dir: str, scenario: str, preset_name: str, ablation: str, seed: int,
            fields: dict[str, Any], pretrained: str | None = None, keep: str = "both") -> dict[str, Any]:
    """Train (or resume) one ITM run in ``job_dir/run``; with ``pretrained`` (a :func:`pretrain_job`
    folder of the same seed) it starts from a copy of those pre-trained layers, ``keep``
    (:func:`agents.itm.branch.keeps`): ``"both"`` and only cross-trains, or the ``"lower"`` one and
    runs its own phase 1 first."""
    out = Path(job_dir) / "run"
    if pretrained is None:
        run = train_itm(scenario, preset_name, ablation, seed, out, resume=True, **fields)
    else:
        config = make_config(preset_name, ablation, scenario=scenario, **fields)
        run = cross_train_from(pretrained, out, config, seed, keep)
    if run.state.phase != "done":           # a job's result marks it finished: never for a run that is not
        raise RuntimeError(f"{out}: the ITM run stopped in phase {run.state.phase!r} at "
                           f"{run.state.cross_episodes} of {run.config.e_c} cross-training episodes")
    return {"run": str(out), "state": run.state.to_json(), "env_steps": itm_env_steps(run.config),
            "pretrained": pretrained}


def e2e_job(job_dir: str, scenario: str, env_steps: int, seed: int, overrides: dict[str, Any],
            warm_start: str | None = None) -> dict[str, Any]:
    """Train (or resume) the end-to-end baseline for ``env_steps`` world steps into ``job_dir``,
    behaviour-cloning ``warm_start`` first (aimed at the nearest evader) when it is given."""
    train_e2e(scenario, env_steps, seed, out_dir=job_dir, checkpoint_every=max(1, env_steps // E2E_CHECKPOINTS),
              resume=True, warm_start=warm_start, **overrides)
    config = json.loads((Path(job_dir) / "config.json").read_text())
    return {"model": str(Path(job_dir) / "model.zip"), "env_steps": env_steps, "warm_start": warm_start,
            "trained_steps": config["trained_steps"], "wall_seconds": config["wall_seconds"]}


def trained_hrl(run_dir: str | Path) -> HierarchicalPolicy:
    """The trained two-layer policy of an ITM folder (or a bundle), played as the run played it
    (:func:`agents.evaluation.trained.trained_policy`): H from the ensemble when the run had one and
    did not fix H, else the fixed H (:data:`~swarm_gym.constants.H_FIXED` without one);
    re-allocating when a target leaves play if the run was cross-trained so (``end_on_loss``)."""
    return trained_policy(run_dir)


@dataclass(frozen=True)
class Learner:
    """A learned baseline, trained apart from the ITM runs on the ITM run's world-step budget.

    :param player: its row's name in tables and curves.
    :param train: its job function in this module, called as ``train(job_dir, scenario, env_steps,
        seed, overrides, warm_start)`` (:func:`e2e_job`'s arguments); it returns at least
        ``{"model": path, "warm_start": teacher or None}``.
    :param load: its policy from that ``model`` path.
    """

    player: str
    train: str
    load: Callable[[str], Any]


#: the learned baselines by policy-spec kind (``{"kind": KIND, "model": path}``); KIND also names
#: their training jobs (``SIZE/KIND[-TEACHER]/seedN``), and every table plays each of them. A new
#: learner is one entry here and its job function below: the end-to-end PPO learner, say, as
#: ``"e2e_ppo": Learner("e2e_ppo", "e2e_ppo_job", EndToEndPPOPolicy.load)`` with an ``e2e_ppo_job``
#: that calls ``agents.baselines.e2e_ppo.train_e2e_ppo`` as :func:`e2e_job` calls ``train_e2e``
LEARNERS: dict[str, Learner] = {"e2e": Learner("e2e_drl", "e2e_job", EndToEndPolicy.load)}


def make_policy(spec: dict[str, Any]) -> Any:
    """A fresh policy from a spec (module docstring)."""
    kind = spec.get("kind")
    if kind == "scripted":
        return scripted_policy(spec["name"])
    if kind == "itm":
        return trained_hrl(spec["run"])
    if kind in LEARNERS:
        return LEARNERS[kind].load(spec["model"])
    raise ValueError(f"policy spec kind must be one of 'scripted', 'itm', {', '.join(map(repr, LEARNERS))}; "
                     f"got {kind!r}")


class HRecorder:
    """Wraps a :class:`HierarchicalPolicy` and records (instance, step, H) at every re-allocation; the
    instance counts on across the batches of one evaluation (world b of the k-th engine it is reset on
    is instance b plus the worlds of the engines before)."""

    def __init__(self, policy: HierarchicalPolicy) -> None:
        self.policy = policy
        self.trace: list[tuple[int, int, int]] = []          # (instance, step, H)
        self._first, self._worlds = 0, 0

    @property
    def decision_seconds(self) -> float:
        return self.policy.decision_seconds

    @decision_seconds.setter
    def decision_seconds(self, value: float) -> None:
        self.policy.decision_seconds = value

    def reset(self, engine: SwarmEngine) -> None:
        self._first, self._worlds = self._first + self._worlds, engine.n_worlds
        self.policy.reset(engine)

    def step(self, engine: SwarmEngine) -> tuple[np.ndarray, np.ndarray]:
        out = self.policy.step(engine)
        fresh = np.nonzero((self.policy.since_alloc == 1) & (engine.outcome == 0))[0]
        self.trace.extend((self._first + int(b), int(engine.t[b]), int(self.policy.horizon[b])) for b in fresh)
        return out


def eval_job(job_dir: str, policy: dict[str, Any], name: str, scenario: str, n_instances: int,
             seed: int = EVAL_SEED, max_steps: int | None = None, record_h: bool = False) -> dict[str, Any]:
    """Evaluate one policy on the instance set of ``n_instances`` from ``seed`` of a scenario spec
    (:func:`scenario_config`: a preset, or ``NAME@PHYSICS``) with :func:`agents.evaluation.evaluate`."""
    player = make_policy(policy)
    recorder = HRecorder(player) if record_h and isinstance(player, HierarchicalPolicy) else None
    config = scenario_config(scenario, max_steps)
    res = evaluate(recorder or player, config, n_instances=n_instances, seed=seed, name=name)
    out = {"summary": res.summary(), "seed": seed, "outcome": res.outcome.tolist(), "returns": res.returns.tolist(),
           "returns_per_step": res.returns_per_step.tolist()}
    if recorder is not None:
        out["h_trace"] = recorder.trace
    return out

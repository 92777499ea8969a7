"""The reproduction's evaluation job: play one policy on an instance set of a scenario spec.

Policies are named by a spec: ``{"kind": "scripted", "name": ...}``
(:data:`~agents.evaluation.scripted.SCRIPTED`), ``{"kind": "itm", "run": folder}`` (UQ-HRL,
HRL/IMVE or an ablation, from an ITM folder) or ``{"kind": KIND, "model": path}`` with a KIND of
:data:`LOADERS` (``"e2e"``: the end-to-end baseline). A job's input key covers the modules this one
imports (:mod:`agents.reproduce.keys`): the policies' code and the evaluation's, not the method's
training code (an evaluation of a trained model waits for its training job, whose key it carries).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from agents.baselines.e2e_drl import EndToEndPolicy
from agents.baselines.e2e_ppo import EndToEndPPOPolicy
from agents.evaluation.evaluate import evaluate
from agents.evaluation.scripted import scripted_policy
from agents.evaluation.trained import trained_policy
from agents.hrl.policy import HierarchicalPolicy
from swarm_gym.constants import EVAL_SEED
from swarm_gym.engine import SwarmEngine
from swarm_gym.scenario import ScenarioConfig, preset, scenario_name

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


def trained_hrl(run_dir: str | Path) -> HierarchicalPolicy:
    """The trained two-layer policy of an ITM folder (or a bundle), played as the run played it
    (:func:`agents.evaluation.trained.trained_policy`): H from the ensemble when the run had one and
    did not fix H, else the fixed H (:data:`~swarm_gym.constants.H_FIXED` without one);
    re-allocating when a target leaves play if the run was cross-trained so (``end_on_loss``)."""
    return trained_policy(run_dir)


#: each learned baseline's policy from its ``model`` path, by policy-spec kind (the kinds of
#: :data:`agents.reproduce.tasks.LEARNERS`)
LOADERS: dict[str, Callable[[str], Any]] = {"e2e": EndToEndPolicy.load, "e2e_ppo": EndToEndPPOPolicy.load}


def make_policy(spec: dict[str, Any]) -> Any:
    """A fresh policy from a spec (module docstring)."""
    kind = spec.get("kind")
    if kind == "scripted":
        return scripted_policy(spec["name"])
    if kind == "itm":
        return trained_hrl(spec["run"])
    if kind in LOADERS:
        return LOADERS[kind](spec["model"])
    raise ValueError(f"policy spec kind must be one of 'scripted', 'itm', {', '.join(map(repr, LOADERS))}; "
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

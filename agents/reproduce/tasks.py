"""What a reproduction trains and plays (the parent side of its jobs): the budgets of ``--quick``
and of a full run, the evaluation instance sets, the scripted players and the learned baselines.

The job functions live in modules of their own, so that each job's input key covers only the code
it runs (:mod:`agents.reproduce.keys`): :mod:`agents.reproduce.train_jobs` (the ITM runs),
:mod:`agents.reproduce.baseline_jobs` (the learned baselines) and :mod:`agents.reproduce.eval_jobs`
(an evaluation, and the policy specs it plays).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from agents.itm.config import ITMConfig, make_config
from agents.reproduce.eval_jobs import scenario_config
from swarm_gym.constants import EVAL_SEED, HELD_OUT_SEED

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
#: scripted policies played beside the learned ones (the paper's three non-learning baselines, our
#: reference that the upper layer imitates, and the greedy rules)
SCRIPTED_PLAYERS = ("expert_system", "game_theory", "heuristic", "threshold_intercept", "greedy_pursuit",
                    "greedy_lead", "nearest_chase")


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


@dataclass(frozen=True)
class Learner:
    """A learned baseline, trained apart from the ITM runs.

    :param player: its row's name in tables and curves.
    :param train: its job function in :mod:`agents.reproduce.baseline_jobs`, called as
        ``train(job_dir, scenario, env_steps, seed, overrides, warm_start, itm_run=...)``
        (:func:`~agents.reproduce.baseline_jobs.e2e_job`'s arguments); it returns at least
        ``{"model": path, "warm_start": teacher or None}``. Its policy is loaded from that ``model``
        by :data:`agents.reproduce.eval_jobs.LOADERS` under the same kind.
    :param budget: ``"env_steps"``: the ITM run's world-step budget
        (:func:`~agents.baselines.e2e_drl.itm_env_steps`), warm-started by the ITM's lower teacher;
        ``"itm_wall"``: the wall-clock seconds that the full method's run of the same scenario and
        seed took (its job waits for that run, and gets its folder as ``itm_run``), from scratch.
    """

    player: str
    train: str
    budget: str = "env_steps"


#: the learned baselines by policy-spec kind (``{"kind": KIND, "model": path}``); KIND also names
#: their training jobs (``SIZE/KIND[-TEACHER]/seedN``), and every table plays each of them. A new
#: learner is one entry here, its job function in :mod:`agents.reproduce.baseline_jobs` and its
#: loader in :data:`agents.reproduce.eval_jobs.LOADERS`. ``e2e``: the paper's recipe (MADDPG,
#: :mod:`agents.baselines.e2e_drl`); ``e2e_ppo``: the practitioner's (PPO with shared parameters,
#: :mod:`agents.baselines.e2e_ppo`), on UQ-HRL's wall-clock time
LEARNERS: dict[str, Learner] = {"e2e": Learner("e2e_drl", "e2e_job"),
                                "e2e_ppo": Learner("e2e_ppo", "e2e_ppo_job", budget="itm_wall")}

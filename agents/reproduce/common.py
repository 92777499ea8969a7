"""What the experiments share: the run context, the training and evaluation jobs by name, and the
names of the learned players."""

from __future__ import annotations

import re
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agents.baselines.e2e_drl import itm_env_steps
from agents.itm.branch import keeps
from agents.reproduce.jobs import Job, load_result, run_jobs
from agents.reproduce.keys import input_key, plan_inputs, verdicts
from agents.reproduce.report import write_manifest
from agents.reproduce.tasks import LEARNERS, SCRIPTED_PLAYERS, Budget, InstanceSet

#: the player name of each ITM ablation in tables and curves
ITM_PLAYERS = {"none": "uq_hrl", "paper_rows": "uq_hrl_paper_rows", "paper": "paper_method_first_built",
               "noIMVE": "hrl_imve", "H13": "fixed_h13", "H16": "fixed_h16", "H19": "fixed_h19",
               "ITM/UL": "itm_ul", "ITM/LL": "itm_ll", "ITM/UL&LL": "itm_ul_ll"}
#: the job functions' modules (each job is keyed on the code its module reaches)
TRAIN, BASELINES, EVAL = "agents.reproduce.train_jobs", "agents.reproduce.baseline_jobs", "agents.reproduce.eval_jobs"
#: a trained model: (scenario, ITM ablation or learner kind, seed)
Trained = tuple[str, str, int]


def slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_-]+", "-", text)


@dataclass
class Context:
    """One experiment's run: where it writes, on which seeds and budget, how its jobs run.

    :param out: ``results/EXPERIMENT``.
    :param jobs_root: the job folders (shared by experiments, so that table3 reuses table2's V20 runs).
    :param sizes: run only these of the experiment's sizes (its training sizes; table3's test sizes).
    :param keys: the input key of every job of the experiment so far, by job key (a later stage's
        jobs wait for an earlier stage's: their keys carry over).
    :param trained_by: the training job of each (scenario, ablation or learner kind, seed), which the
        evaluations of its model wait for.
    """

    experiment: str
    out: Path
    jobs_root: Path
    budget: Budget
    seeds: Sequence[int] = (0, 1, 2)
    workers: int = 1
    ray_address: str | None = None
    sizes: Sequence[str] | None = None
    started: float = field(default_factory=time.time)
    results: dict[str, dict[str, Any]] = field(default_factory=dict)
    skipped: list[str] = field(default_factory=list)
    seed_of: dict[str, int | None] = field(default_factory=dict)    # eval job key -> training seed
    keys: dict[str, str] = field(default_factory=dict)
    trained_by: dict[Trained, str] = field(default_factory=dict)

    def pick(self, default: Sequence[str]) -> list[str]:
        """The experiment's sizes: ``default``, or the chosen ones (``--sizes``) among them, in its order."""
        if self.sizes is None:
            return list(default)
        unknown = [s for s in self.sizes if s not in default]
        if unknown:
            raise ValueError(f"sizes: {self.experiment} runs {', '.join(default)}; got {', '.join(unknown)}")
        return [s for s in default if s in self.sizes]

    def plan(self, jobs: Sequence[Job]) -> dict[str, dict[str, Any]]:
        """The jobs' inputs (:func:`agents.reproduce.keys.plan_inputs`); their keys join :attr:`keys`."""
        inputs = plan_inputs(jobs, self.jobs_root, self.keys)
        self.keys.update({k: input_key(v) for k, v in inputs.items()})
        return inputs

    def run(self, jobs: Sequence[Job]) -> dict[str, dict[str, Any]]:
        """Run the jobs (reusing the ones done with the same inputs) and keep their results for the manifest."""
        inputs = self.plan(jobs)
        found = verdicts(self.jobs_root, jobs, inputs, {j.key: load_result(self.jobs_root, j.key) for j in jobs})
        self.skipped += [j.key for j in jobs if found[j.key].done]
        res = run_jobs(jobs, self.jobs_root, self.workers, self.ray_address,
                       log=lambda line: print(line, file=sys.stderr, flush=True), inputs=inputs)
        self.results.update(res)
        return res

    def finish(self, extra: dict[str, Any] | None = None) -> Path:
        extra = {**(extra or {}), **({"sizes": list(self.sizes)} if self.sizes is not None else {})}
        return write_manifest(self.out, self.experiment, self.seeds, self.budget.to_json(), self.results,
                              self.started, self.skipped, extra or None, self.keys)

    # ---- jobs --------------------------------------------------------------------------------
    def pretrain_job(self, scenario: str, seed: int) -> Job:
        return Job(f"{self.budget.tag}/{scenario}/pretrain/seed{seed}", f"{TRAIN}:pretrain_job",
                   dict(scenario=scenario, preset_name=self.budget.itm_preset, seed=seed,
                        fields=self.budget.itm_fields))

    def itm_job(self, scenario: str, ablation: str, seed: int, pretrained: Job | None = None,
                keep: str = "both") -> Job:
        """One ITM run; with ``pretrained`` (a :meth:`pretrain_job`) it starts, once that job is
        done, from a copy of its layers, ``keep`` (:func:`agents.itm.branch.keeps`): both, and only
        cross-trains, or the lower one, and runs its own phase 1 first."""
        kwargs = dict(scenario=scenario, preset_name=self.budget.itm_preset, ablation=ablation, seed=seed,
                      fields=self.budget.itm_fields)
        key = f"{self.budget.tag}/{scenario}/itm-{slug(ablation)}/seed{seed}"
        if pretrained is None:
            return Job(key, f"{TRAIN}:itm_job", kwargs)
        return Job(key, f"{TRAIN}:itm_job", {**kwargs, "pretrained": str(self.jobs_root / pretrained.key / "run"),
                                             "keep": keep}, after=(pretrained.key,))

    def learner_job(self, scenario: str, kind: str, seed: int, itm: Job | None = None) -> Job:
        """A learned baseline of :data:`~agents.reproduce.tasks.LEARNERS`: on the ITM run's
        world-step budget, warm-started by the same teacher as the ITM's lower layer (aimed at the
        nearest evader; ``--quick``: none), or (``budget="itm_wall"``) on the seconds of the full
        method's run ``itm`` of the same scenario and seed, whose job it then waits for."""
        learner = LEARNERS[kind]
        config = self.budget.itm_config(scenario)
        steps = itm_env_steps(config)["total"]
        overrides = {} if self.budget.max_steps is None else {"max_steps": self.budget.max_steps}
        kwargs: dict[str, Any] = dict(scenario=scenario, env_steps=steps, seed=seed, overrides=overrides)
        after: tuple[str, ...] = ()
        if learner.budget == "itm_wall":
            if itm is None:
                raise ValueError(f"learner {kind!r} takes the full method's wall-clock time: train the 'none' "
                                 "ablation beside it")
            warm = None
            kwargs["itm_run"], after = str(self.jobs_root / itm.key / "run"), (itm.key,)
        else:
            warm = config.lower_warm_start
        return Job(f"{self.budget.tag}/{scenario}/{kind}{'-' + warm if warm else ''}/seed{seed}",
                   f"{BASELINES}:{learner.train}", {**kwargs, "warm_start": warm}, after=after)

    def eval_job(self, spec: dict[str, Any], name: str, scenario: str, trained: str, record_h: bool = False,
                 after: tuple[str, ...] = (), instances: InstanceSet | None = None) -> Job:
        """Evaluate ``spec`` on ``scenario``'s ``instances`` (None: the fixed set); ``trained`` names
        the training (part of the key, as the set is), ``after`` its job (its input key is then
        part of the evaluation's)."""
        s = instances or self.budget.fixed
        suffix = "-h" if record_h else ""                 # a trace of H is another result
        return Job(f"{self.budget.tag}/eval/{s.name}/{scenario}/{slug(name)}/{slug(trained)}{suffix}",
                   f"{EVAL}:eval_job", dict(policy=spec, name=name, scenario=scenario, n_instances=s.n, seed=s.seed,
                                             max_steps=self.budget.max_steps, record_h=record_h), after=after)

    def training_jobs(self, scenarios: Sequence[str], ablations: Sequence[str] = ("none",),
                      learners: Sequence[str] = ()) -> tuple[list[Job], dict[Trained, Job]]:
        """The jobs that train every (scenario, ablation or learner kind, seed), in priority order,
        and the job of each triple.

        Each (scenario, seed) is pre-trained once, by a job of its own (the full method's), and
        every ablation starts from it as far as it can share it (:func:`agents.itm.branch.keeps`):
        from both layers if it pre-trains as the full method does (HRL/IMVE, fixed H, ITM/UL,
        ITM/LL), from the lower one alone, with its own phase 1, if only phase 1 differs (the
        paper's candidate rows). The learned baselines (:data:`~agents.reproduce.tasks.LEARNERS`)
        and the ablations that share neither layer are independent jobs. List order: the ITM jobs
        seed by seed, then the learned baselines (they only resume from their own, rarer checkpoints)."""
        jobs: list[Job] = []
        index: dict[Trained, Job] = {}
        for sc in scenarios:
            reference = self.budget.itm_config(sc)
            kept = {ab: keep for ab in ablations if (keep := _keeps(self.budget.itm_config(sc, ab), reference))}
            for seed in self.seeds:
                pre = self.pretrain_job(sc, seed) if kept else None
                for ab in ablations:
                    index[(sc, ab, seed)] = self.itm_job(sc, ab, seed, pre if ab in kept else None,
                                                         kept.get(ab, "both"))
                jobs += ([pre] if pre else []) + [index[(sc, ab, seed)] for ab in ablations]
        for kind in learners:
            for sc in scenarios:
                index.update({(sc, kind, seed): self.learner_job(sc, kind, seed, index.get((sc, "none", seed)))
                              for seed in self.seeds})
            jobs += [index[(sc, kind, seed)] for sc in scenarios for seed in self.seeds]
        return jobs, index

    def train(self, scenarios: Sequence[str], ablations: Sequence[str] = ("none",), learners: Sequence[str] = ()
              ) -> dict[Trained, dict[str, Any]]:
        """Run :meth:`training_jobs`; their results by (scenario, ablation or learner kind, seed)."""
        jobs, index = self.training_jobs(scenarios, ablations, learners)
        res = self.run(jobs)
        self.trained_by.update({k: j.key for k, j in index.items()})
        order = [(sc, ab, seed) for sc in scenarios for seed in self.seeds for ab in (*ablations, *learners)]
        return {k: res[index[k].key] for k in order if k in index}

    def learned_evals(self, trained: dict[Trained, dict[str, Any]], test_scenarios: Sequence[str],
                      record_h: bool = False, instances: InstanceSet | None = None) -> list[Job]:
        """Evaluation jobs of every trained model on every test scenario's ``instances`` (None: the
        fixed set); a warm-started learned baseline's key names its teacher, so that it never reuses
        the evaluation of a plain one."""
        jobs = []
        for (sc, ab, seed), r in trained.items():
            learner = LEARNERS.get(ab)
            spec = {"kind": ab, "model": r["model"]} if learner else {"kind": "itm", "run": r["run"]}
            name = learner.player if learner else ITM_PLAYERS.get(ab, slug(ab))
            label = f"{sc}-seed{seed}" + (f"-{r['warm_start']}" if learner and r.get("warm_start") else "")
            after = (self.trained_by[(sc, ab, seed)],) if (sc, ab, seed) in self.trained_by else ()
            jobs += [self.eval_job(spec, name, test, label, record_h, after, instances) for test in test_scenarios]
            self.seed_of.update({j.key: seed for j in jobs[-len(test_scenarios):]})
        return jobs

    def scripted_evals(self, test_scenarios: Sequence[str], names: Sequence[str] = SCRIPTED_PLAYERS,
                       instances: InstanceSet | None = None) -> list[Job]:
        jobs = [self.eval_job({"kind": "scripted", "name": n}, n, sc, "scripted", instances=instances)
                for sc in test_scenarios for n in names]
        self.seed_of.update({j.key: None for j in jobs})
        return jobs

    def evaluate(self, jobs: Sequence[Job]) -> list[dict[str, Any]]:
        """Run evaluation jobs; their results (``summary``, per-instance arrays) in job order."""
        res = self.run(jobs)
        return [res[j.key] for j in jobs]

    def with_seeds(self, jobs: Sequence[Job], results: Sequence[dict[str, Any]]
                   ) -> list[tuple[dict[str, Any], int | None]]:
        """Evaluation results with the training seed of each (None: a scripted policy)."""
        return [(r, self.seed_of[j.key]) for j, r in zip(jobs, results, strict=True)]


def _keeps(config: Any, reference: Any) -> str | None:
    """What ``config`` keeps of ``reference``'s pre-trained folder (:func:`agents.itm.branch.keeps`), None: nothing."""
    try:
        return keeps(config, reference)
    except ValueError:
        return None

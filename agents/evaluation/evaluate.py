"""Evaluation over fixed instance sets: Re., Ti., W.R. with 95% confidence intervals (paper Sec. V-B).

Metrics, defined once here:

- **Re.** (episode return) of an instance: the sum over the episode's steps of the team path
  reward, i.e. eq. 13's ``r_path = w2 r_int + (1 - w2) r_avo`` summed over the pursuers active at
  the start of each step (SwarmPath-v0's reward, :func:`swarm_gym.envs.lower.path_rewards`), with
  r_int (eq. 9) measured against the allocation the policy acted on. Policies without an
  allocation of their own (stand still) are measured against the greedy allocation of eq. 43
  refreshed every H steps, SwarmPath-v0's default allocator. Captures are reported beside it, not
  added to it. This is a team total: it grows with the swarm and with the episode's length.
- **Re./step** (Re. per pursuer-step) of an instance: Re. divided by the pursuer-steps that earned
  a reward (the pursuers active at the start of each step, summed over the episode): the mean
  eq. 13 reward of one pursuer in one step, on the same scale for every swarm size. The paper's
  Re. is on neither scale exactly (docs/results.md, "Re.").
- **Ti.** (decision time) of an episode: the wall seconds of all pursuers' allocation and
  path-planning decisions (building their observations and calling the two layers), the
  simulator excluded. All instances run as batched worlds by default (``batched=True``): one
  engine of up to ``chunk`` worlds (:data:`EVAL_CHUNK`; a larger set runs as several such batches
  in turn, so that memory stays bounded), so one decision call serves every world of a batch and
  Ti. per episode is its batch's total decision time divided by the batch's instances: an
  amortised figure, smaller than the paper's. The worlds of a batch are independent: every
  instance's outcome, Re. and counts are those it has alone. With
  ``batched=False`` every instance runs alone (B = 1) and Ti. is each episode's own decision time,
  the paper's measurement.
- **W.R.** (win rate): the percentage of instances won by the pursuers (rules 4-5), with a 95%
  Wilson score interval (:func:`wilson_interval`).
- captures, arrivals, collisions: per-episode means with standard errors; Re. and Ti. also get a
  normal-approximation 95% interval (mean +- 1.96 standard errors).

Seeding (the fixed instance sets): instance k of a set with base seed s is the world drawn by
``numpy.random.default_rng(s + k)``: the batched engine is seeded with
``engine.seed([s + k for k in range(n)])``, which is exactly the world ``SwarmPathEnv`` /
``SwarmHRLEnv`` produce after ``reset(seed=s + k)`` (and world k of ``SwarmPathVecEnv(seed=s)``).
The default base seed is :data:`EVAL_SEED`, so "the 100 V10 instances" are always the same.
"""

from __future__ import annotations

import csv
import io
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents.evaluation.stats import Z95, mean_sem, wilson_interval
from agents.evaluation.table import markdown_table

# the trained models' loading lives in agents.evaluation.trained; its names stay importable from here
from agents.evaluation.trained import (  # noqa: F401
    PlaySettings,
    build_policies,
    describe_play,
    hierarchical_from_paths,
    load_model,
    play_settings,
    trained_policy,
)
from agents.hrl.episode import SwarmPolicy, run_episode
from swarm_gym.constants import EVAL_SEED, MAX_INSTANCES
from swarm_gym.engine import SwarmEngine
from swarm_gym.io import atomic_write_text
from swarm_gym.scenario import ScenarioConfig, resolve
from swarm_gym.validation import check_int

#: the most worlds in one batched engine of :func:`evaluate`: every instance set of this project (at
#: most 1000 instances) runs as one batch; a larger one runs as several in turn
EVAL_CHUNK = 1000

# --------------------------------------------------------------------------------------------
@dataclass
class EvalResult:
    """Per-instance results of one policy on one instance set, and their summaries.

    :ivar returns: (n,) Re. per instance (module docstring).
    :ivar decision_time: (n,) Ti. per instance in seconds (batched: the batch total / n each).
    :ivar outcome: (n,) 1 pursuers win, -1 evaders win.
    """

    policy: str
    scenario: str
    seeds: list[int]
    batched: bool
    returns: np.ndarray
    decision_time: np.ndarray
    outcome: np.ndarray
    captures: np.ndarray
    arrivals: np.ndarray
    collisions: np.ndarray
    steps: np.ndarray
    wall_seconds: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)
    pursuer_steps: np.ndarray | None = None

    @property
    def returns_per_step(self) -> np.ndarray:
        """(n,) Re. per pursuer-step (module docstring); NaN without the pursuer-step counts."""
        if self.pursuer_steps is None:
            return np.full(self.n, np.nan)
        return self.returns / np.maximum(self.pursuer_steps, 1)

    @property
    def n(self) -> int:
        return len(self.seeds)

    @property
    def wins(self) -> int:
        return int(np.sum(self.outcome == 1))

    @property
    def win_rate(self) -> float:
        """W.R. in percent."""
        return 100.0 * self.wins / self.n

    @property
    def win_rate_ci(self) -> tuple[float, float]:
        """95% Wilson interval of W.R., in percent."""
        lo, hi = wilson_interval(self.wins, self.n)
        return 100.0 * lo, 100.0 * hi

    def ci95(self, name: str) -> tuple[float, float]:
        """Normal-approximation 95% interval of the mean of a per-instance metric."""
        m, s = mean_sem(getattr(self, name))
        return m - Z95 * s, m + Z95 * s

    def summary(self) -> dict[str, Any]:
        """One row of the comparison table (numbers, not strings)."""
        row: dict[str, Any] = {"policy": self.policy, "scenario": self.scenario, "n": self.n,
                               "batched": self.batched}
        for key, name in (("re", "returns"), ("re_step", "returns_per_step"), ("ti", "decision_time")):
            if name == "returns_per_step" and self.pursuer_steps is None:
                row.update({f"{key}_{s}": float("nan") for s in ("mean", "sem", "ci_lo", "ci_hi")})
                continue
            m, s = mean_sem(getattr(self, name))
            lo, hi = self.ci95(name)
            row.update({f"{key}_mean": m, f"{key}_sem": s, f"{key}_ci_lo": lo, f"{key}_ci_hi": hi})
        lo, hi = self.win_rate_ci
        row.update(wr=self.win_rate, wr_ci_lo=lo, wr_ci_hi=hi)
        for name in ("captures", "arrivals", "collisions", "steps"):
            m, s = mean_sem(getattr(self, name))
            row[f"{name}_mean"], row[f"{name}_sem"] = m, s
        return row


def instance_seeds(n_instances: int, seed: int = EVAL_SEED) -> list[int]:
    """The seeds of a fixed instance set: ``[seed + k for k in range(n_instances)]``."""
    n_instances = check_int("n_instances", n_instances, maximum=MAX_INSTANCES)
    seed = check_int("seed", seed, minimum=0)
    return [seed + k for k in range(n_instances)]


def _engine(config: ScenarioConfig, seeds: list[int]) -> SwarmEngine:
    eng = SwarmEngine(config, n_worlds=len(seeds))
    eng.seed(list(seeds))
    return eng


def evaluate(policy: SwarmPolicy, scenario: str | ScenarioConfig = "V10", n_instances: int = 100,
             seed: int = EVAL_SEED, batched: bool = True, name: str | None = None,
             chunk: int = EVAL_CHUNK) -> EvalResult:
    """Run ``policy`` on a fixed instance set and collect Re., Ti., W.R. and counts per instance.

    :param policy: a :class:`~agents.hrl.policy.HierarchicalPolicy`, a scripted policy from
        :data:`SCRIPTED`, or anything with the :class:`~agents.hrl.policy.SwarmPolicy` methods.
    :param scenario: preset name or ScenarioConfig.
    :param n_instances: n, the size of the instance set (instance k is seeded ``seed + k``).
    :param seed: the set's base seed.
    :param batched: engines of B = min(n, ``chunk``) worlds (fast; Ti. amortised over the batch) or
        n engines with B = 1 (Ti. per episode as the paper measures it); the per-instance results
        are the same.
    :param name: the policy's name in tables.
    :param chunk: the most worlds in one batched engine (bounds memory).
    """
    if not (hasattr(policy, "step") and hasattr(policy, "reset") and hasattr(policy, "decision_seconds")):
        raise ValueError(f"policy must have reset(engine), step(engine) and decision_seconds, "
                         f"got {type(policy).__name__}")
    config = resolve(scenario)
    seeds = instance_seeds(n_instances, seed)
    chunk = check_int("chunk", chunk)
    t0 = time.perf_counter()
    if batched:
        parts = [run_episode(policy, _engine(config, seeds[k:k + chunk])) for k in range(0, len(seeds), chunk)]
        ti = np.concatenate([np.full(p.returns.size, p.decision_seconds / p.returns.size) for p in parts])
    else:
        parts = [run_episode(policy, _engine(config, [s])) for s in seeds]
        ti = np.array([p.decision_seconds for p in parts])
    cat = lambda key: np.concatenate([getattr(p, key) for p in parts])  # noqa: E731
    return EvalResult(policy=name or type(policy).__name__, scenario=config.name, seeds=seeds, batched=batched,
                      returns=cat("returns"), decision_time=ti, outcome=cat("outcome"), captures=cat("captures"),
                      arrivals=cat("arrivals"), collisions=cat("collisions"), steps=cat("steps"),
                      wall_seconds=time.perf_counter() - t0, pursuer_steps=cat("pursuer_steps"))


# --------------------------------------------------------------------------------------------
# tables
CSV_COLUMNS = ("policy", "scenario", "n", "batched", "re_mean", "re_sem", "re_ci_lo", "re_ci_hi", "re_step_mean",
               "re_step_sem", "ti_mean",
               "ti_sem", "ti_ci_lo", "ti_ci_hi", "wr", "wr_ci_lo", "wr_ci_hi", "captures_mean", "captures_sem",
               "arrivals_mean", "arrivals_sem", "collisions_mean", "collisions_sem", "steps_mean", "steps_sem")


@dataclass
class ComparisonTable:
    """Results of several policies on one instance set, as Markdown and CSV."""

    results: list[EvalResult]

    def rows(self) -> list[dict[str, Any]]:
        return [r.summary() for r in self.results]

    def markdown(self) -> str:
        if not self.results:
            raise ValueError("ComparisonTable has no results")
        r0 = self.results[0]
        mode = "one batched engine, Ti. = batch decision time / n" if r0.batched else "one engine per instance"
        lines = [f"Scenario {r0.scenario}, {r0.n} instances (seeds {r0.seeds[0]}..{r0.seeds[-1]}; {mode}). "
                 "Re.: sum of the team path reward (eq. 13); Re./step: Re. per pursuer-step; "
                 "95% intervals: mean +- 1.96 s.e. (Re., Ti.), "
                 "Wilson (W.R.).", ""]
        cells = [[row["policy"], f"{row['re_mean']:.1f} [{row['re_ci_lo']:.1f}, {row['re_ci_hi']:.1f}]",
                  f"{row['re_step_mean']:.3f}", self._ti(row),
                  f"{row['wr']:.0f} [{row['wr_ci_lo']:.1f}, {row['wr_ci_hi']:.1f}]",
                  f"{row['captures_mean']:.2f} +- {row['captures_sem']:.2f}",
                  f"{row['arrivals_mean']:.2f} +- {row['arrivals_sem']:.2f}",
                  f"{row['collisions_mean']:.1f} +- {row['collisions_sem']:.1f}"] for row in self.rows()]
        headers = ["policy", "Re.", "Re./step", "Ti. (s)", "W.R. (%)", "captures", "arrivals", "collisions"]
        return "\n".join([*lines, *markdown_table(headers, cells)]) + "\n"

    @staticmethod
    def _ti(row: dict[str, Any]) -> str:
        if row["batched"]:                   # one batch total shared by every instance: no spread
            return f"{row['ti_mean']:.4f}"
        return f"{row['ti_mean']:.4f} [{row['ti_ci_lo']:.4f}, {row['ti_ci_hi']:.4f}]"

    def csv(self) -> str:
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=list(CSV_COLUMNS), lineterminator="\n")
        w.writeheader()
        for row in self.rows():
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items() if k in CSV_COLUMNS})
        return buf.getvalue()

    def write(self, prefix: str | os.PathLike[str]) -> tuple[Path, Path]:
        """Write ``<prefix>.md`` and ``<prefix>.csv`` atomically; returns their paths."""
        p = Path(prefix)
        md, cs = p.with_name(p.name + ".md"), p.with_name(p.name + ".csv")
        atomic_write_text(md, self.markdown())
        atomic_write_text(cs, self.csv())
        return md, cs


def compare(policies: dict[str, SwarmPolicy], scenario: str | ScenarioConfig = "V10", n_instances: int = 100,
            seed: int = EVAL_SEED, batched: bool = True, out: str | os.PathLike[str] | None = None
            ) -> ComparisonTable:
    """Evaluate several policies on the same instance set; write ``out``.md/.csv when given.

    :param policies: name -> policy (scripted ones from :func:`scripted_policy`).
    """
    if not policies:
        raise ValueError("policies must name at least one policy")
    table = ComparisonTable([evaluate(p, scenario, n_instances, seed, batched, name=k) for k, p in policies.items()])
    if out is not None:
        table.write(out)
    return table

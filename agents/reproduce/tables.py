"""Tables II and III: the four baselines, HRL/IMVE and UQ-HRL (and our scripted policies) on fixed
instance sets.

- ``table2``: trained and tested on V10 / V15 / V20 with 4 obstacles (``--quick``: V10): UQ-HRL (the
  full method), the same on the paper's candidate rows, HRL/IMVE, every learned baseline
  (:data:`~agents.reproduce.tasks.LEARNERS`) and the scripted policies;
- ``table3``: the V20 models (``--quick``: V10) played on V25 / V30 / V35 with 4 and 8 obstacles
  (``--quick``: V15 and V15-O8), against the scripted baselines on the same instances, in two column
  groups: each size under its own calibrated physics (``V30``), and under V20's capture-radius scale
  and T_l (``V30@V20``: a larger swarm only, as the paper's Table III).

Each is written on both instance sets of the budget (:data:`~agents.reproduce.tasks.FULL_SETS`): the
paper-like fixed set (100 instances from seed 10000: ``NAME.csv/md/png``) and the held-out set (1000
from seed 20000, the set of the learning measurements: ``NAME_heldout.csv/md/png``); with each,
``NAME_paired.csv/md`` / ``NAME_heldout_paired.csv/md``: UQ-HRL against every other policy, paired
by (training seed, instance), with 95% intervals (:func:`agents.reproduce.report.write_paired`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

from agents.reproduce.common import Context
from agents.reproduce.eval_jobs import same_physics
from agents.reproduce.jobs import Job
from agents.reproduce.report import write_paired, write_table
from agents.reproduce.tasks import LEARNERS, InstanceSet

#: Table II's ITM rows: the full method (``uq_hrl``), the same on the paper's candidate rows
#: (``uq_hrl_paper_rows``) and without IMVE (``hrl_imve``)
TABLE2_ABLATIONS = ("none", "paper_rows", "noIMVE")


def table2(ctx: Context) -> list[Path]:
    sizes = ctx.pick(["V10"] if ctx.budget.quick else ["V10", "V15", "V20"])
    trained = ctx.train(sizes, ablations=TABLE2_ABLATIONS, learners=tuple(LEARNERS))

    def jobs(instances: InstanceSet) -> list[Job]:
        learned = [j for sc in sizes for j in ctx.learned_evals({k: v for k, v in trained.items() if k[0] == sc}, [sc],
                                                                 instances=instances)]
        return learned + ctx.scripted_evals(sizes, instances=instances)

    paths = on_every_set(ctx, "table2", "Table II: trained and tested on the same size", sizes, jobs)
    return [*paths, ctx.finish()]


def table3(ctx: Context) -> list[Path]:
    """The models trained on V20 (``--quick``: V10) on larger swarms, in two column groups: each size
    under its own calibrated physics, and under the training size's (:func:`same_physics`)."""
    train = "V10" if ctx.budget.quick else "V20"
    sizes = ctx.pick(["V15"] if ctx.budget.quick else ["V25", "V30", "V35"])
    calibrated = [s + o for o in ("", "-O8") for s in sizes]
    same = [same_physics(t, train) for t in calibrated]
    tests = calibrated + same
    trained = ctx.train([train], ablations=("none",), learners=tuple(LEARNERS))

    def jobs(instances: InstanceSet) -> list[Job]:
        return ctx.learned_evals(trained, tests, instances=instances) + ctx.scripted_evals(tests, instances=instances)

    notes = [f"Calibrated ({', '.join(calibrated)}): a larger swarm under its own fitted physics (its preset's "
             "capture-radius scale and T_l, fitted so that the strongest of the paper's baselines wins inside the "
             "calibration's band at every size; docs/calibration.md).",
             f"Same physics ({', '.join(same)}): a larger swarm only, with {train}'s capture-radius scale and T_l, "
             "as the paper's Table III."]
    paths = on_every_set(ctx, "table3", f"Table III: models trained on {train}, played on larger swarms with 4 and "
                         "8 obstacles", tests, jobs, notes, {t: t.split("@")[0] for t in tests})
    return [*paths, ctx.finish({"trained_on": train})]


def on_every_set(ctx: Context, name: str, title: str, scenarios: Sequence[str],
                 jobs: Callable[[InstanceSet], list[Job]], notes: Sequence[str] = (),
                 paper_key: Mapping[str, str] | None = None) -> list[Path]:
    """Evaluate ``jobs(s)`` on every instance set ``s`` of the budget (in one run of jobs) and write
    each set's table and paired differences: ``NAME.*``, ``NAME_paired.*`` on the fixed set,
    ``NAME_SET.*``, ``NAME_SET_paired.*`` on another (:meth:`~agents.reproduce.tasks.InstanceSet.file`)."""
    per_set = {s: jobs(s) for s in ctx.budget.sets}
    every = [j for js in per_set.values() for j in js]
    found = {j.key: r for j, r in zip(every, ctx.evaluate(every), strict=True)}
    paths: list[Path] = []
    for s, js in per_set.items():
        evals = [found[j.key] for j in js]
        paths += write_table(ctx.out, s.file(name), [r["summary"] for r in evals], scenarios,
                             f"{title}; {s.description}", paper_key, notes)
        paths += write_paired(ctx.out, s.file(name), ctx.with_seeds(js, evals), scenarios, instances=s.description)
    return paths

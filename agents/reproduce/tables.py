"""Tables II and III: the four baselines, HRL/IMVE and UQ-HRL (and our scripted policies) on fixed
instance sets.

- ``table2``: trained and tested on V10 / V15 / V20 with 4 obstacles (``--quick``: V10): UQ-HRL (the
  full method), the same on the paper's candidate rows, HRL/IMVE, every learned baseline
  (:data:`~agents.reproduce.tasks.LEARNERS`) and the scripted policies;
- ``table3``: the V20 models (``--quick``: V10) played on V25 / V30 / V35 with 4 and 8 obstacles
  (``--quick``: V15 and V15-O8), against the scripted baselines on the same instances.

Each also writes ``NAME_paired.csv/md``: UQ-HRL against every other policy, paired by (training
seed, instance), with 95% intervals (:func:`agents.reproduce.report.write_paired`).
"""

from __future__ import annotations

from pathlib import Path

from agents.reproduce.common import Context
from agents.reproduce.report import write_paired, write_table
from agents.reproduce.tasks import LEARNERS

#: Table II's ITM rows: the full method (``uq_hrl``), the same on the paper's candidate rows
#: (``uq_hrl_paper_rows``) and without IMVE (``hrl_imve``)
TABLE2_ABLATIONS = ("none", "paper_rows", "noIMVE")


def table2(ctx: Context) -> list[Path]:
    sizes = ctx.pick(["V10"] if ctx.budget.quick else ["V10", "V15", "V20"])
    trained = ctx.train(sizes, ablations=TABLE2_ABLATIONS, learners=tuple(LEARNERS))
    jobs = [j for sc in sizes for j in ctx.learned_evals({k: v for k, v in trained.items() if k[0] == sc}, [sc])]
    jobs += ctx.scripted_evals(sizes)
    evals = ctx.evaluate(jobs)
    paths = list(write_table(ctx.out, "table2", [r["summary"] for r in evals], sizes,
                             "Table II: trained and tested on the same size"))
    paths += write_paired(ctx.out, "table2", ctx.with_seeds(jobs, evals), sizes)
    return [*paths, ctx.finish()]


def table3(ctx: Context) -> list[Path]:
    train = "V10" if ctx.budget.quick else "V20"
    sizes = ctx.pick(["V15"] if ctx.budget.quick else ["V25", "V30", "V35"])
    tests = [s + o for o in ("", "-O8") for s in sizes]
    trained = ctx.train([train], ablations=("none",), learners=tuple(LEARNERS))
    jobs = ctx.learned_evals(trained, tests) + ctx.scripted_evals(tests)
    evals = ctx.evaluate(jobs)
    paths = list(write_table(ctx.out, "table3", [r["summary"] for r in evals], tests,
                             f"Table III: models trained on {train}, played on larger swarms with 4 and 8 obstacles"))
    paths += write_paired(ctx.out, "table3", ctx.with_seeds(jobs, evals), tests)
    return [*paths, ctx.finish({"trained_on": train})]

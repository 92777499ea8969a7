"""Where the hours of ``swarm-hrl reproduce table2`` go: the recorded seconds of every job, by
kind and size, the makespan of those jobs on ``--workers`` processes, and a profile of the phases.

    python -m bench.reproduce_cost --manifest results/table2/manifest.json \
        --runs "runs/fullC_{scenario}_s{seed}" --profile V20:cross V10:lower

- ``--manifest``: a finished reproduction's ``manifest.json`` (its jobs' seconds, as run);
- ``--runs``: the full method's run folders (``{scenario}``, ``{seed}`` replaced; ``_noIMVE`` and
  ``_paper`` beside them hold its variants), whose ``state.json`` records each phase's seconds:
  the jobs that a reproduction of that method would run, built from them;
- ``--profile SCENARIO:PHASE``: run ``--episodes`` of ``PHASE`` (``cross`` from the first run's
  pre-trained layers, or ``lower``, batched episodes of the lower pre-training) under cProfile
  and split its time into parts (the IMVE targets, the ensemble's training, the upper TD step,
  the lower updates, the worlds, the guard).

The makespan is the list schedule that :func:`agents.reproduce.jobs.run_jobs` follows (the first
job in list order whose inputs are done starts on a free worker), each job taking its recorded
seconds on one core. Recorded seconds are wall time beside whatever else ran: the reproduction's
manifest says how many workers it had; the runs' pre-training ran its two layers in two processes
beside a second run, four processes on two cores.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import pstats
import re
import shutil
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from bench._common import environment_lines, markdown_table, set_threads, write_result

SIZES = ("V10", "V15", "V20")


@dataclass(frozen=True)
class CostJob:
    """One job of a reproduction: its key, kind, size, seconds and the jobs it waits for."""

    key: str
    kind: str
    scenario: str
    seconds: float
    after: tuple[str, ...] = ()


def manifest_jobs(path: Path) -> list[CostJob]:
    """The jobs of a finished reproduction with their recorded seconds (``tag/SIZE/KIND/seedS``, or
    ``tag/eval/SET/SIZE/POLICY/TRAINED``: ``tag/eval/SIZE/POLICY/TRAINED`` in a manifest of before the
    instance sets); an evaluation waits for nothing here (its model's job came first)."""
    manifest = json.loads(path.read_text())
    out = []
    for key, job in manifest["jobs"].items():
        parts = key.split("/")
        if parts[1] == "eval":
            kind = "eval-scripted" if parts[-1] == "scripted" else "eval-learned"
            scenario = parts[3] if len(parts) == 6 else parts[2]
        else:
            kind, scenario = re.sub(r"-(intercept|lead|pursuit)$", "", parts[2]), parts[1]
        out.append(CostJob(key, kind, scenario, float(job.get("seconds") or 0.0)))
    return out


def _phase_seconds(run: Path) -> dict[str, float]:
    return json.loads((run / "state.json").read_text())["wall_seconds"]


def method_jobs(pattern: str, seeds: Sequence[int], sizes: Sequence[str] = SIZES) -> list[CostJob]:
    """The training jobs of a Table II of the method in ``pattern``'s runs: per (size, seed) the
    lower and the upper pre-training (two processes), the full method's and HRL/IMVE's
    cross-training from them, and the paper's rows (phase 1 of their own on the kept lower layer,
    then cross-training), with the seconds each run recorded."""
    jobs: list[CostJob] = []
    for sc in sizes:
        for seed in seeds:
            run = Path(pattern.format(scenario=sc, seed=seed))
            if not (run / "state.json").exists():
                continue
            w = _phase_seconds(run)
            low, up = f"{sc}/lower/seed{seed}", f"{sc}/upper/seed{seed}"
            jobs += [CostJob(low, "pretrain-lower", sc, w["lower"]), CostJob(up, "pretrain-upper", sc, w["upper"]),
                     CostJob(f"{sc}/itm-none/seed{seed}", "itm-none", sc, w["cross"], (low, up))]
            if (v := Path(f"{run}_noIMVE") / "state.json").exists():
                jobs.append(CostJob(f"{sc}/itm-noIMVE/seed{seed}", "itm-noIMVE", sc, _phase_seconds(v.parent)["cross"],
                                    (low, up)))
            if (v := Path(f"{run}_paper") / "state.json").exists():
                p = _phase_seconds(v.parent)
                jobs.append(CostJob(f"{sc}/itm-paper/seed{seed}", "itm-paper", sc, p["upper"] + p["cross"], (low,)))
    return jobs


def makespan(jobs: Sequence[CostJob], workers: int) -> float:
    """Seconds until the last job ends under the list schedule of ``run_jobs`` (module docstring)."""
    free = [0.0] * workers
    end: dict[str, float] = {}
    pending = list(jobs)
    while pending:
        w = min(range(workers), key=free.__getitem__)
        now = free[w]
        ready = [j for j in pending if all(end.get(a, float("inf")) <= now for a in j.after)]
        if not ready:              # wait for the next job of another worker to end
            later = [t for t in [*free, *end.values()] if t > now]
            free[w] = min(later)
            continue
        job = ready[0]
        pending.remove(job)
        end[job.key] = free[w] = now + job.seconds
    return max([*free, *end.values()], default=0.0)


def by_kind(jobs: Sequence[CostJob], sizes: Sequence[str]) -> list[list[object]]:
    """Rows of minutes per kind and size (summed over seeds), with the kind's share of the total."""
    kinds = list(dict.fromkeys(j.kind for j in jobs))
    total = sum(j.seconds for j in jobs) or 1.0
    rows = []
    for k in kinds:
        cells = [sum(j.seconds for j in jobs if j.kind == k and j.scenario == sc) / 60 for sc in sizes]
        s = sum(j.seconds for j in jobs if j.kind == k)
        rows.append([k, *[f"{c:.0f}" for c in cells], f"{s / 60:.0f}", f"{100 * s / total:.0f}%"])
    rows.append(["all", *[f"{sum(j.seconds for j in jobs if j.scenario == sc) / 60:.0f}" for sc in sizes],
                 f"{total / 60:.0f}", "100%"])
    return rows


# --------------------------------------------------------------------------------------------
# profile
#: the parts of a phase's time: (label, the function whose cumulative time it is, minus these labels)
PARTS = {
    "cross": [("IMVE targets (eq. 27 rollouts)", "imve_dqn.py", "imve_loss", ()),
              ("ensemble training (eq. 18)", "imve_dqn.py", "train_ensemble", ()),
              ("upper TD step without IMVE", "imve_dqn.py", "train", ("IMVE targets (eq. 27 rollouts)",)),
              ("lower updates (eqs. 14-15)", "maddpg.py", "train", ()),
              ("worlds, observations, decisions", "hrl_vec.py", "step_wait", ("lower updates (eqs. 14-15)",)),
              ("guard (selection games)", "selection.py", "guard_final_upper", ())],
    "lower": [("lower updates (eqs. 14-15)", "maddpg.py", "train", ()),
              ("worlds and actor forwards (roll-outs)", "off_policy_algorithm.py", "collect_rollouts", ()),
              ("teacher roll-outs (warm start)", "pretrain.py", "behaviour_clone", ())],
}


def profile_phase(scenario: str, phase: str, episodes: int, run: Path,
                  seed: int = 0) -> tuple[float, list[list[object]]]:
    """Run ``episodes`` of ``phase`` under cProfile (``cross``: that many cross-training episodes
    from ``run``'s pre-trained layers, ``--until-episodes``; ``lower``: that many batched episodes of
    the lower pre-training); returns its CPU seconds and the parts' shares of the profiled time."""
    from agents.itm.branch import cross_train_from
    from agents.itm.config import ITMConfig
    from agents.lower.pretrain import pretrain_lower

    tmp = Path(tempfile.mkdtemp(prefix="cost-"))
    prof = cProfile.Profile()
    cpu = time.process_time()
    prof.enable()
    try:
        if phase == "cross":
            cfg = {**json.loads((run / "config.json").read_text()), "parallel_pretrain": False}
            cross_train_from(run, tmp / "run", ITMConfig(**cfg), seed, until_episodes=episodes)
        elif phase == "lower":
            pretrain_lower(scenario, episodes=episodes, n_envs=8, seed=seed, out_dir=tmp / "lower",
                           action_head="intercept", warm_start="intercept")
        else:
            raise ValueError(f"--profile: PHASE must be 'cross' or 'lower', got {phase!r}")
    finally:
        prof.disable()
        cpu = time.process_time() - cpu
        shutil.rmtree(tmp, ignore_errors=True)
    stats = pstats.Stats(prof).stats  # type: ignore[attr-defined]
    total = max(v[3] for v in stats.values())
    cum: dict[str, float] = {}
    for label, file, name, minus in PARTS[phase]:
        t = sum(v[3] for (f, _, n), v in stats.items() if f.endswith(file) and n == name)
        cum[label] = t - sum(cum.get(m, 0.0) for m in minus)
    rows: list[list[object]] = [[label, f"{t:.1f}", f"{100 * t / total:.0f}%"] for label, t in cum.items()]
    rest = total - sum(cum.values())                  # the parts are disjoint once their ``minus`` is taken off
    rows.append(["the rest (set-up, loading, callbacks)", f"{rest:.1f}", f"{100 * rest / total:.0f}%"])
    return cpu, rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--manifest", type=Path, help="a finished table2's manifest.json (the jobs as they ran)")
    p.add_argument("--runs", default="runs/fullC_{scenario}_s{seed}", help="the method's run folders")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--profile", nargs="*", default=[], metavar="SCENARIO:PHASE")
    p.add_argument("--episodes", type=int, default=8, help="episodes of each profiled phase")
    p.add_argument("--out", default=None)
    a = p.parse_args()
    set_threads(1)
    lines = environment_lines("Where the hours of a Table II go")
    groups = []
    if a.manifest is not None:
        m = json.loads(a.manifest.read_text())
        groups.append((f"The reproduction as it ran (`{a.manifest}`, commit `{str(m.get('commit'))[:7]}`)",
                       manifest_jobs(a.manifest)))
    groups.append((f"The method's training as measured (`{a.runs}`)", method_jobs(a.runs, a.seeds)))
    for title, jobs in groups:
        jobs = [j for j in jobs if j.seconds > 0]
        sizes = [s for s in dict.fromkeys(j.scenario for j in jobs)]
        lines += ["", f"## {title}", "", f"Minutes of recorded wall time, summed over seeds {a.seeds}.", "",
                  markdown_table(["job kind", *sizes, "all", "share"], by_kind(jobs, sizes)), "",
                  f"- {len(jobs)} jobs, {sum(j.seconds for j in jobs) / 3600:.1f} job-hours; list schedule on "
                  f"{a.workers} workers: **{makespan(jobs, a.workers) / 3600:.1f} h**, on one: "
                  f"{makespan(jobs, 1) / 3600:.1f} h."]
    for spec in a.profile:
        scenario, _, phase = spec.partition(":")
        run = Path(a.runs.format(scenario=scenario, seed=a.seeds[0]))
        cpu, rows = profile_phase(scenario, phase, a.episodes, run, a.seeds[0])
        lines += ["", f"## Profile: {a.episodes} episodes of {phase} at {scenario} ({cpu:.0f} CPU s)", "",
                  markdown_table(["part", "seconds", "share"], rows)]
    print(write_result("reproduce_cost", "\n".join(lines) + "\n", a.out))


if __name__ == "__main__":
    main()

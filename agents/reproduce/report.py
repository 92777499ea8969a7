"""What every experiment writes: the manifest (seeds, budgets, versions, commit, wall time, input
keys), tables aggregated over seeds beside the paper's numbers, and curves with the mean over seeds
and a shaded band (:mod:`agents.reproduce.bands`). Everything is written atomically."""

from __future__ import annotations

import json
import platform
import subprocess
import time
from collections.abc import Mapping, Sequence
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from agents.common import plots
from agents.evaluation.stats import paired_win_difference
from agents.evaluation.table import markdown_table
from agents.reproduce.bands import Band
from swarm_gym.io import atomic_write_text

#: the paper's Table II and III as (Re., Ti. in s, W.R. in %), by our policy names and scenario
PAPER: dict[str, dict[str, tuple[float, float, float]]] = {
    "expert_system": {"V10": (-1521, 8.26, 86), "V15": (-2603, 8.89, 79), "V20": (-3610, 9.67, 72),
                      "V25": (-4738, 10.25, 69), "V30": (-5763, 11.03, 66), "V35": (-6984, 12.12, 62),
                      "V25-O8": (-5392, 10.89, 67), "V30-O8": (-6499, 11.94, 65), "V35-O8": (-7841, 13.17, 60)},
    "game_theory": {"V10": (-1816, 4.39, 69), "V15": (-2809, 7.71, 72), "V20": (-3804, 10.43, 68),
                    "V25": (-4799, 14.17, 67), "V30": (-5905, 18.89, 63), "V35": (-7149, 24.32, 60),
                    "V25-O8": (-5521, 15.87, 66), "V30-O8": (-6737, 20.69, 62), "V35-O8": (-8120, 26.85, 57)},
    "heuristic": {"V10": (-1564, 6.45, 85), "V15": (-2435, 13.58, 83), "V20": (-3302, 25.30, 80),
                  "V25": (-4186, 40.82, 78), "V30": (-5094, 61.34, 76), "V35": (-6027, 88.73, 75),
                  "V25-O8": (-4849, 48.95, 80), "V30-O8": (-5855, 70.47, 75), "V35-O8": (-6834, 99.51, 73)},
    "e2e_drl": {"V10": (-1703, 0.49, 77), "V15": (-2847, 0.73, 70), "V20": (-3786, 1.06, 69),
                "V25": (-4832, 1.58, 66), "V30": (-5871, 2.10, 63), "V35": (-6758, 2.86, 65),
                "V25-O8": (-5296, 1.74, 68), "V30-O8": (-6344, 2.59, 66), "V35-O8": (-7295, 3.37, 65)},
    "hrl_imve": {"V10": (-1182, 0.86, 93), "V15": (-2091, 1.20, 90), "V20": (-3078, 1.87, 86)},
    "uq_hrl": {"V10": (-1177, 0.87, 94), "V15": (-2093, 1.22, 90), "V20": (-3071, 1.87, 87),
               "V25": (-3911, 2.41, 86), "V30": (-4862, 3.05, 84), "V35": (-5703, 4.20, 83),
               "V25-O8": (-4194, 2.88, 84), "V30-O8": (-5213, 3.61, 83), "V35-O8": (-6159, 4.93, 80)},
}
VERSIONED = ("swarm-hrl", "numpy", "torch", "stable-baselines3", "gymnasium", "numba", "matplotlib", "ray")


def package_versions() -> dict[str, str | None]:
    out: dict[str, str | None] = {"python": platform.python_version()}
    for name in VERSIONED:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def git_commit() -> str | None:
    """The repository's HEAD commit (with ``-dirty`` when the tree has changes), None outside git."""
    root = Path(__file__).resolve().parents[2]
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, check=True)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, check=True)
    except (OSError, subprocess.CalledProcessError):
        return None
    return head.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")


def write_manifest(out: Path, experiment: str, seeds: Sequence[int], budget: Mapping[str, Any],
                   jobs: Mapping[str, Mapping[str, Any]], started: float, skipped: Sequence[str],
                   extra: Mapping[str, Any] | None = None, input_keys: Mapping[str, str] | None = None) -> Path:
    """``manifest.json``: what ran, on which budgets and versions, at which commit, how long, and
    each job's input key (:mod:`agents.reproduce.keys`; ``skipped``: reused, not run).

    ``wall_seconds`` is this sitting's; ``job_seconds_total`` sums every job's seconds in the
    sitting that finished it, whichever sitting that was (a job that resumed from a checkpoint
    counts its last sitting only), and ``first_job_started_utc`` is the earliest of those
    sittings' starts (among jobs that recorded one)."""
    starts = sorted(v["job_started_utc"] for v in jobs.values() if v.get("job_started_utc"))
    manifest = {"experiment": experiment, "seeds": list(seeds), "budget": dict(budget),
                "versions": package_versions(), "commit": git_commit(),
                "wall_seconds": time.time() - started,
                "job_seconds_total": float(sum(v.get("job_wall_seconds") or 0.0 for v in jobs.values())),
                "first_job_started_utc": starts[0] if starts else None,
                "finished_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                "jobs": {k: {"seconds": v.get("job_wall_seconds"), "commit": v.get("job_commit"),
                             "skipped": k in skipped, "input_key": (input_keys or {}).get(k)}
                         for k, v in jobs.items()},
                **(extra or {})}
    return atomic_write_text(out / "manifest.json", json.dumps(manifest, indent=1))


# --------------------------------------------------------------------------------------------
# tables
def aggregate(rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Per (policy, scenario): mean and standard deviation over seeds of W.R., Re., Re./step, Ti.

    :param rows: one evaluation summary per (policy, scenario, training seed) (a scripted policy
        has one row, seed None).
    """
    groups: dict[tuple[str, str], list[Mapping[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["policy"], r["scenario"]), []).append(r)
    out = []
    for (policy, scenario), rs in groups.items():
        row: dict[str, Any] = {"policy": policy, "scenario": scenario, "n_seeds": len(rs), "n_instances": rs[0]["n"]}
        for key in ("wr", "re_mean", "re_step_mean", "ti_mean"):
            v = np.array([float(r[key]) for r in rs])
            row[key] = float(v.mean())
            row[key + "_std"] = float(v.std(ddof=1)) if v.size > 1 else 0.0
        out.append(row)
    return out


def _cell(row: Mapping[str, Any] | None, key: str, fmt: str) -> str:
    if row is None:
        return "-"
    s = format(row[key], fmt)
    return s + (f" +- {format(row[key + '_std'], fmt)}" if row["n_seeds"] > 1 else "")


def write_table(out: Path, name: str, rows: Sequence[Mapping[str, Any]], scenarios: Sequence[str],
                title: str, paper_key: Mapping[str, str] | None = None, notes: Sequence[str] = ()
                ) -> tuple[Path, Path, Path]:
    """``name.csv`` (one row per policy and scenario), ``name.md`` (one row per policy, per
    scenario Re., Re./step, Ti., W.R. and the paper's Re. / Ti. / W.R.) and ``name.png`` (W.R.
    bars with the spread over seeds).

    :param paper_key: our scenario name -> the paper's column (default: the same name).
    :param notes: lines of ``name.md`` under its opening paragraph (what a group of columns tests, say).
    """
    agg = aggregate(rows)
    cols = ["policy", "scenario", "n_seeds", "n_instances", "wr", "wr_std", "re_mean", "re_mean_std", "re_step_mean",
            "re_step_mean_std", "ti_mean", "ti_mean_std"]
    csv_path = plots.write_csv(out / f"{name}.csv", cols, [[r[c] for c in cols] for r in agg])
    by = {(r["policy"], r["scenario"]): r for r in agg}
    policies = list(dict.fromkeys(r["policy"] for r in agg))
    lines = [f"# {title}", "", "Ours: mean +- standard deviation over training seeds (scripted policies: one "
             "deterministic run); Re. is the team's summed eq. 13 reward, Re./step the same per pursuer-step "
             "(README, \"Re.\"). Paper: its Tables II-III (Re. / Ti. / W.R.), on its own Re. scale.", "",
             *(f"- {n}" for n in notes), *([""] if notes else [])]
    for sc in scenarios:
        cells = []
        for p in policies:
            r = by.get((p, sc))
            pap = PAPER.get(p, {}).get((paper_key or {}).get(sc, sc))
            cells.append([p, _cell(r, "re_mean", ".1f"), _cell(r, "re_step_mean", ".3f"), _cell(r, "ti_mean", ".4f"),
                          _cell(r, "wr", ".1f"), "-" if pap is None else f"{pap[0]:g} / {pap[1]:g} / {pap[2]:g}"])
        lines += [f"## {sc}", "", *markdown_table(["policy", "Re.", "Re./step", "Ti. (s)", "W.R. (%)",
                                                   "paper Re. / Ti. / W.R."], cells), ""]
    md_path = atomic_write_text(out / f"{name}.md", "\n".join(lines))
    return csv_path, md_path, _table_figure(out / f"{name}.png", by, policies, scenarios, title)


def write_paired(out: Path, name: str, evals: Sequence[tuple[Mapping[str, Any], int | None]],
                 scenarios: Sequence[str], reference: str = "uq_hrl", instances: str = "") -> tuple[Path, Path]:
    """``name_paired.csv/md``: per scenario, ``reference``'s W.R. minus every other policy's, in
    points, paired by (training seed, instance) with a 95% interval
    (:func:`agents.evaluation.stats.paired_win_difference`); a learned rival is paired seed by
    seed, a scripted one (seed None) with every seed's game of each instance.

    :param evals: evaluation results (``summary`` and per-instance ``outcome``) with their training
        seed (None: a scripted policy).
    :param instances: the instance set, for the heading (``100 instances from seed 10000``).
    """
    won: dict[tuple[str, str], dict[int | None, np.ndarray]] = {}
    for res, seed in evals:
        key = (res["summary"]["policy"], res["summary"]["scenario"])
        won.setdefault(key, {})[seed] = np.asarray(res["outcome"]) == 1
    rows = []
    for sc in scenarios:
        ours = won.get((reference, sc))
        if not ours:
            continue
        for (policy, s), theirs in won.items():
            if s != sc or policy == reference:
                continue
            seeds = sorted(k for k in ours if k in theirs) if None not in theirs else sorted(ours)
            if not seeds:
                continue
            a = np.stack([ours[k] for k in seeds])
            b = theirs[None] if None in theirs else np.stack([theirs[k] for k in seeds])
            mean, lo, hi = paired_win_difference(a, b)
            rows.append([sc, policy, len(seeds), a.size, 100.0 * float(np.mean(b)), mean, lo, hi])
    cols = ["scenario", "policy", "n_seeds", "n_games", "their_wr", "difference", "ci_lo", "ci_hi"]
    csv_path = plots.write_csv(out / f"{name}_paired.csv", cols, rows)
    lines = [f"# {reference} against every other policy, paired by instance" + (f" ({instances})" if instances else ""),
             "",
             f"W.R. of {reference} minus the other policy's, in points, over the (training seed, instance) games "
             "with a normal 95% interval; a scripted policy plays each instance once and is paired with every "
             "seed's game of it, a learned one seed by seed.", ""]
    for sc in scenarios:
        cells = [[r[1], r[2], r[3], f"{r[4]:.1f}", f"{r[5]:+.1f} [{r[6]:+.1f}, {r[7]:+.1f}]"]
                 for r in sorted((r for r in rows if r[0] == sc), key=lambda r: -r[4])]
        if cells:
            lines += [f"## {sc}", "", *markdown_table(["policy", "seeds", "games", "its W.R. (%)",
                                                       f"{reference} minus it, points [95% CI]"], cells), ""]
    return csv_path, atomic_write_text(out / f"{name}_paired.md", "\n".join(lines))


def _table_figure(path: Path, by: Mapping[tuple[str, str], Mapping[str, Any]], policies: Sequence[str],
                  scenarios: Sequence[str], title: str) -> Path:
    """Grouped bars of W.R. (mean, error bar: std over seeds) per scenario and policy."""
    plt = plots._pyplot()
    fig, ax = plt.subplots(figsize=(max(6.0, 1.2 * len(scenarios) * max(1, len(policies)) / 3), 4))
    width = 0.8 / max(1, len(policies))
    for k, p in enumerate(policies):
        rows = [by.get((p, sc)) for sc in scenarios]
        x = np.arange(len(scenarios)) + (k - (len(policies) - 1) / 2) * width
        ax.bar(x, [r["wr"] if r else np.nan for r in rows], width,
               yerr=[r["wr_std"] if r else 0.0 for r in rows], label=p, capsize=2)
    ax.set_xticks(np.arange(len(scenarios)), scenarios)
    ax.set_ylabel("W.R. (%)")
    ax.set_ylim(0, 105)
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=6, ncol=3)
    return plots._save(fig, path)


# --------------------------------------------------------------------------------------------
# curves
def write_curves(out: Path, name: str, series: Mapping[str, Band], xlabel: str, ylabel: str, title: str,
                 levels: Mapping[str, float] | None = None) -> tuple[Path, Path, Path]:
    """``name.csv`` (label, x, mean, lo, hi, n_seeds), ``name.png`` (per label the mean over seeds
    with its band shaded, :mod:`agents.reproduce.bands`; ``levels`` as dashed horizontal lines) and
    ``name.md`` (each curve's first and last point with its band, and what the band is)."""
    plt = plots._pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    rows = []
    for label, band in series.items():
        if not band.x.size:
            continue
        rows += [[label, float(a), float(m), float(lo), float(hi), band.n]
                 for a, m, lo, hi in zip(band.x, band.mean, band.lo, band.hi, strict=True)]
        (line,) = ax.plot(band.x, band.mean, label=f"{label} (n={band.n})")
        ax.fill_between(band.x, band.lo, band.hi, color=line.get_color(), alpha=0.2)
    for k, (label, v) in enumerate((levels or {}).items()):
        ax.axhline(v, ls="--", lw=1, color=f"C{(k + len(series)) % 10}", label=label)
        rows.append([label, float("nan"), float(v), float(v), float(v), 1])
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    csv_path = plots.write_csv(out / f"{name}.csv", ["label", "x", "mean", "lo", "hi", "n_seeds"], rows)
    kinds = sorted({b.kind for b in series.values() if b.x.size})
    md = [f"# {title}", "", f"Mean over seeds of {ylabel} against {xlabel}, shaded "
          f"{' / '.join(kinds) or '-'} (`{name}.csv`, `{name}.png`).", ""]
    cells = []
    for label, b in series.items():
        cells.append([label, b.n, _point(b, 0), _point(b, -1), f"{b.x[-1]:g}" if b.x.size else "-"])
    cells += [[label, 1, f"{v:.4g}", f"{v:.4g}", "level"] for label, v in (levels or {}).items()]
    md += markdown_table(["curve", "seeds", "first [band]", "last [band]", "last x"], cells)
    atomic_write_text(out / f"{name}.md", "\n".join(md) + "\n")
    return csv_path, plots._save(fig, out / f"{name}.png"), out / f"{name}.md"


def _point(band: Band, i: int) -> str:
    """``mean [lo, hi]`` of point ``i`` of a curve ("-" for an empty one)."""
    return f"{band.mean[i]:.4g} [{band.lo[i]:.4g}, {band.hi[i]:.4g}]" if band.x.size else "-"


def write_text(out: Path, name: str, text: str) -> Path:
    return atomic_write_text(out / f"{name}.md", text)

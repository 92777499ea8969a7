"""Wall time and peak memory of one whole paper-preset ITM run (Algorithm 1, E_pu = 300, E_pl = 20,
E_c = 60), from nothing to the final models.

    python -m bench.itm_paper --worlds 16 --seed 0

Prints the wall seconds of each phase (the two pre-trainings run at once unless
``--sequential``), the total, and the peak resident memory of this process and of the
upper pre-training's process. Appends a row to ``--out`` (Markdown).
"""

from __future__ import annotations

import argparse
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

from agents.itm.run import train_itm


def peak_rss_mib(who: int) -> float:
    """Peak resident set size in MiB (Linux reports ru_maxrss in KiB)."""
    return resource.getrusage(who).ru_maxrss / 1024


def commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--worlds", type=int, default=16)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--scenario", default="V10")
    p.add_argument("--sequential", action="store_true", help="pre-train the layers in turn, in this process")
    p.add_argument("--root", default="runs/itm_paper")
    p.add_argument("--out", default="results/bench/itm_paper.md")
    args = p.parse_args()
    run_dir = Path(args.root) / f"B{args.worlds}_s{args.seed}{'_seq' if args.sequential else ''}"
    shutil.rmtree(run_dir, ignore_errors=True)
    t0 = time.perf_counter()
    run = train_itm(args.scenario, preset="paper", seed=args.seed, out=run_dir, n_worlds=args.worlds,
                    parallel_pretrain=not args.sequential)
    total = time.perf_counter() - t0
    wall = run.state.wall_seconds
    rss_self, rss_child = peak_rss_mib(resource.RUSAGE_SELF), peak_rss_mib(resource.RUSAGE_CHILDREN)
    row = (f"| {commit()} | {args.scenario} | {args.seed} | {args.worlds} | "
           f"{'in turn' if args.sequential else 'at once'} | {wall.get('upper', 0):.0f} | {wall.get('lower', 0):.0f} | "
           f"{wall.get('pretrain', wall.get('upper', 0) + wall.get('lower', 0)):.0f} | {wall['cross']:.0f} | "
           f"{total:.0f} ({total / 60:.1f} min) | {rss_self:.0f} | {rss_child:.0f} |")
    out = Path(args.out)
    if not out.exists():
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text("# Paper-preset ITM, whole run (`python -m bench.itm_paper`)\n\n"
                       "| commit | scenario | seed | worlds B | pre-trainings | upper s | lower s "
                       "| pre-training wall s | cross s | total s | peak RSS MiB | upper process peak RSS MiB |\n"
                       "|---|---|---|---|---|---|---|---|---|---|---|---|\n")
    with out.open("a") as f:                   # a log of runs: one appended line each
        f.write(row + "\n")
    print(row)
    print(f"{sys.argv[0]}: {run_dir}", file=sys.stderr)


if __name__ == "__main__":
    main()

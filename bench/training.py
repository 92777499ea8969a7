"""Wall time of the quick ITM preset (Algorithm 1) per phase, and env steps/s during training.

Runs :func:`agents.itm.run.train_itm` (``scenario="V10"``, ``preset="quick"``, seed 0) in a temporary
folder and reads what the run records: ``run.state.wall_seconds`` per phase (upper
pre-training, lower pre-training, cross-training) and the environment steps each phase took:

- upper pre-training: SwarmAlloc-v0 steps (one allocation decision each), ``E_pu * I``;
- lower pre-training: SwarmPath-v0 world-steps (``E_pl * n_envs * T_l``, from the phase's
  ``config.json``), the behaviour-cloning warm start not counted;
- cross-training: lower world-steps taken in SwarmHRL-v0 (``state["lower_steps"]``) and upper
  decisions (``state["upper_timesteps"]``).

Steps/s are per phase wall second, so they include the gradient updates (the cost of training,
not of the simulator alone). The target of the training benchmark: the whole quick preset on V10 within 15 minutes
(900 s) on this machine.

Usage: ``python -m bench.training`` (several minutes; writes ``results/bench/training.md``);
``--quick`` runs a tiny budget (E_pu = 10, E_pl = 1, E_c = 1, 60-step episodes) as a smoke test:
its times say nothing about the target.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from bench._common import environment_lines, markdown_table, set_threads, write_result

TARGET_SECONDS = 900.0
#: the smoke-test budget of ``--quick``
QUICK_OVERRIDES: dict[str, Any] = dict(e_pu=10, e_pl=1, e_c=1, checkpoint_every=1, overrides={"max_steps": 60})


def _steps(out: Path, state: dict[str, Any], scenario: str, config: dict[str, Any]) -> dict[str, int | None]:
    """Environment steps per phase from the run's artefacts (None where a phase did not run)."""
    from swarm_gym.scenario import resolve

    sc = resolve(scenario, **config.get("overrides", {}))
    steps: dict[str, int | None] = {"upper": None, "lower": None, "cross": None, "cross_upper": None}
    if config.get("pretrain_upper", True):
        steps["upper"] = int(config["e_pu"]) * sc.n_pursuers
    meta = out / "lower_pretrain" / "config.json"
    if meta.exists():
        steps["lower"] = int(json.loads(meta.read_text())["total_timesteps"])
    if "lower_steps" in state:
        steps["cross"] = int(state["lower_steps"])
        steps["cross_upper"] = int(state.get("upper_timesteps", 0))
    return steps


def measure(scenario: str = "V10", preset: str = "quick", seed: int = 0, quick: bool = False,
            out: str | Path | None = None) -> dict[str, Any]:
    """Run the preset once; per-phase wall seconds and env steps.

    :param quick: the tiny smoke-test budget (:data:`QUICK_OVERRIDES`) instead of the preset's.
    :param out: run folder (default: a temporary folder, removed afterwards).
    """
    from agents.itm.run import train_itm

    overrides = dict(QUICK_OVERRIDES) if quick else {}
    with tempfile.TemporaryDirectory(prefix="itm_bench_") as tmp:
        folder = Path(out) if out is not None else Path(tmp) / "run"
        start = time.perf_counter()
        run = train_itm(scenario=scenario, preset=preset, out=folder, seed=seed, **overrides)
        total = time.perf_counter() - start
        state = run.state.to_json()
        config = json.loads((folder / "config.json").read_text())
        steps = _steps(folder, state, scenario, config)
    wall = {k: float(v) for k, v in state["wall_seconds"].items()}
    if not wall:
        raise ValueError("the ITM run recorded no per-phase wall seconds (state['wall_seconds'] is empty)")
    return {"wall": wall, "steps": steps, "total": total, "phase": state.get("phase"), "config": config}


def to_markdown(res: dict[str, Any], header: list[str], quick: bool) -> str:
    wall, steps = res["wall"], res["steps"]
    labels = {"upper": "1. upper pre-training (SwarmAlloc-v0 decisions)",
              "lower": "2. lower pre-training (SwarmPath-v0 world-steps)",
              "cross": "3. cross-training (SwarmHRL-v0 lower world-steps)"}
    rows = []
    for k, label in labels.items():
        sec = wall.get(k)
        n = steps.get(k)
        rate = "-" if not sec or n is None else f"{n / sec:,.0f}"
        rows.append([label, "-" if sec is None else f"{sec:.1f}", "-" if n is None else f"{n:,}", rate])
    if steps.get("cross_upper") is not None and wall.get("cross"):
        rows.append(["   cross-training, upper decisions", f"{wall['cross']:.1f}", f"{steps['cross_upper']:,}",
                     f"{steps['cross_upper'] / wall['cross']:,.1f}"])
    phases = sum(wall.values())
    meets = "yes" if res["total"] <= TARGET_SECONDS else "no"
    rows.append(["total (train_itm call)", f"{res['total']:.1f}", "-", "-"])
    body = markdown_table(["phase", "wall (s)", "env steps", "env steps/s"], rows)
    cfg = res["config"]
    notes = ["", f"Budget: E_pu = {cfg['e_pu']}, E_pl = {cfg['e_pl']} (x {cfg['lower_envs']} worlds), "
             f"E_c = {cfg['e_c']}, scenario overrides {cfg.get('overrides') or 'none'}; run ended in phase "
             f"'{res['phase']}'. Sum of the phases {phases:.1f} s; the rest of the total is set-up and artefacts.",
             f"Target: the quick preset on V10 within {TARGET_SECONDS:.0f} s: "
             + ("not applicable (--quick smoke budget)" if quick else f"{res['total']:.0f} s ({meets}, "
                f"{TARGET_SECONDS / res['total']:.2f}x of the budget left over)" if res["total"] <= TARGET_SECONDS
                else f"{res['total']:.0f} s ({meets}, {res['total'] / TARGET_SECONDS:.2f}x over)"),
             "Steps/s are per phase wall second, gradient updates included."]
    return "\n".join(header + ["", body] + notes) + "\n"


def main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="V10")
    ap.add_argument("--preset", default="quick")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--quick", action="store_true", help="tiny smoke-test budget (seconds, not minutes)")
    ap.add_argument("--out", default=None, help="markdown path (default results/bench/training.md; "
                    "with --quick the default is results/bench/training_quick.md)")
    args = ap.parse_args(argv)
    set_threads(args.threads)
    import torch as th

    print(f"torch threads: {th.get_num_threads()}", flush=True)
    header = environment_lines(f"ITM training wall time ({args.scenario}, preset {args.preset}"
                               f"{', --quick smoke budget' if args.quick else ''})",
                               argv=[sys.argv[0], *(argv if argv is not None else sys.argv[1:])])
    res = measure(args.scenario, args.preset, args.seed, quick=args.quick)
    text = to_markdown(res, header, args.quick)
    print(text)
    out = args.out
    if out is None and args.quick:
        out = str(Path(__file__).resolve().parent.parent / "results" / "bench" / "training_quick.md")
    print(f"wrote {write_result('training', text, out)}")


if __name__ == "__main__":
    main()

"""Why the warm-started end-to-end baseline wins nothing: its teacher, its clone, its trained model.

The reproduction's end-to-end DRL baseline (``agents/baselines/e2e_drl.py``) behaviour-clones the
interception teacher aimed at each pursuer's nearest evader, then trains MADDPG on the rest of
UQ-HRL's world-step budget. This plays, on the same fixed instances and through the same
evaluation:

- the teacher itself (:class:`~agents.baselines.e2e_drl.NearestTeacherPolicy`);
- its clone right after the warm start (``train_e2e`` with a budget of the warm start plus one
  vector step: no MADDPG update), per seed;
- the trained models of a reproduction, when ``--jobs`` has them (``PRESET/SCENARIO/e2e-intercept/seedN``).

    python -m bench.e2e_warm_start --seeds 0 1 2 --scenario V10 --instances 100 --jobs JOBS

Clones are kept under ``--root`` and evaluations cached, so a rerun only writes the report.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from agents.baselines.e2e_drl import EndToEndPolicy, NearestTeacherPolicy, train_e2e
from agents.lower.pretrain import WARM_START_BUDGET
from bench._common import learning_parser, write_atomic
from swarm_gym.io import atomic_write_text


def summary(cache: Path, make_policy: Any, scenario: str, n: int) -> dict[str, Any]:
    """W.R., captures and Re. of ``make_policy()`` on ``n`` fixed instances, cached in ``cache``."""
    from agents.evaluation.evaluate import evaluate

    if not cache.exists():
        res = evaluate(make_policy(), scenario, n)
        atomic_write_text(cache, json.dumps({"wins": (res.outcome == 1).astype(int).tolist(),
                                             "captures": np.asarray(res.captures, dtype=float).tolist(),
                                             "re": np.asarray(res.returns, dtype=float).tolist()}))
    return json.loads(cache.read_text())


def clone(root: Path, scenario: str, seed: int, teacher: str, n_envs: int = 8) -> Path:
    """The end-to-end model right after its warm start (no MADDPG update), trained once."""
    out = root / f"clone_{scenario}_{teacher}_s{seed}"
    if not (out / "model.zip").exists():
        steps = WARM_START_BUDGET[teacher][0] * n_envs + n_envs
        train_e2e(scenario, env_steps=steps, seed=seed, out_dir=out, n_envs=n_envs, warm_start=teacher)
    return out / "model.zip"


def row(label: str, s: dict[str, Any]) -> str:
    return (f"| {label} | {100 * np.mean(s['wins']):.1f} | {np.mean(s['captures']):.2f} | "
            f"{np.mean(s['re']):.0f} |")


def main() -> None:
    p = learning_parser(__doc__)
    p.add_argument("--teacher", default="intercept")
    p.add_argument("--jobs", default=None, help="a reproduction's job folder (its trained models)")
    p.add_argument("--preset", default="paper")
    p.set_defaults(instances=100, root="runs/e2e_warm_start", out="results/bench")
    args = p.parse_args()
    root, sc, n = Path(args.root), args.scenario, args.instances
    root.mkdir(parents=True, exist_ok=True)
    lines = [f"# The end-to-end baseline's warm start on {sc}, {n} fixed instances", "",
             "`python -m bench.e2e_warm_start " + " ".join(
                 f"--{k} {' '.join(map(str, v)) if isinstance(v, list) else 'JOBS' if k == 'jobs' else v}"
                 for k, v in vars(args).items() if v is not None) + "`", "",
             "| player | W.R. % | captures per episode | Re. |", "|---|---|---|---|"]
    lines.append(row(f"the teacher ({args.teacher}, nearest evader)", summary(
        root / f"teacher_{args.teacher}_{sc}_{n}.json", lambda: NearestTeacherPolicy(args.teacher, sc), sc, n)))
    for seed in args.seeds:
        path = clone(root, sc, seed, args.teacher)
        lines.append(row(f"its clone, seed {seed} (warm start only)", summary(
            path.parent / f"eval_{sc}_{n}.json", lambda path=path: EndToEndPolicy.load(path), sc, n)))
        print(lines[-1], flush=True)
    if args.jobs is not None:
        for seed in args.seeds:
            model = Path(args.jobs) / args.preset / sc / f"e2e-{args.teacher}" / f"seed{seed}" / "model.zip"
            if model.exists():
                lines.append(row(f"trained, seed {seed} (the reproduction's model)", summary(
                    root / f"trained_{sc}_{args.teacher}_s{seed}_{n}.json",
                    lambda model=model: EndToEndPolicy.load(model), sc, n)))
    write_atomic(Path(args.out) / f"e2e_warm_start_{sc}.md", "\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()

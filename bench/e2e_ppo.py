"""The end-to-end PPO baseline (``agents/baselines/e2e_ppo.py``) trained per seed on a budget, then
played on the held-out instances beside the paper's scripted baselines.

    python -m bench.e2e_ppo --scenario V10 --seeds 0 1 2 --from-itm runs/fullC_V10_s{seed} \\
        --instances 1000 --eval-seed 20000
    python -m bench.e2e_ppo --scenario V10 --seeds 0 --wall-minutes 3 --instances 100

The budget of each seed's run: ``--wall-minutes M``; or ``--from-itm RUN`` (``{seed}`` replaced):
UQ-HRL's training seconds of that seed's finished ITM run (:func:`~agents.baselines.e2e_ppo.itm_wall_budget`,
the pre-trainings' core-seconds plus cross-training's), so PPO gets UQ-HRL's time and as many world
steps as it buys; or ``--env-steps N``. ``--params FILE`` trains with the settings of a study's best
trial (``best.json`` of ``swarm-hrl tune --algo e2e-ppo``). Each run lives in
``--root/e2e_ppo_SCENARIO_sSEED_TAG`` and resumes from its checkpoint, and every evaluation is cached
beside it, so an interrupted measurement continues. The report is ``--out/e2e_ppo_SCENARIO.md``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from agents.evaluation.stats import wilson_interval
from bench._common import learning_parser, markdown_table, set_threads, write_atomic
from bench.imitation import HELD_OUT_SEED, PAPER_BASELINES, REFERENCE
from bench.itm_batched import cached_wins
from swarm_gym.io import atomic_write_text


def budget(args: Any, seed: int) -> tuple[dict[str, Any], str]:
    """The training budget of ``seed``'s run, and where it came from."""
    from agents.baselines.e2e_ppo import itm_wall_budget

    if args.from_itm:
        run = args.from_itm.format(seed=seed)
        seconds = itm_wall_budget(run)
        return {"wall_seconds": seconds}, f"UQ-HRL's {seconds:.0f} s ({run})"
    if args.wall_minutes is not None:
        return {"wall_seconds": 60.0 * args.wall_minutes}, f"{args.wall_minutes:g} min"
    return {"env_steps": args.env_steps}, f"{args.env_steps} world steps"


def tag(args: Any) -> str:
    """The runs' folder suffix: the budget's kind and the settings' file."""
    kind = "itm" if args.from_itm else f"w{args.wall_minutes:g}m" if args.wall_minutes is not None else \
        f"s{args.env_steps}"
    return kind + (f"_{Path(args.params).stem}" if args.params else "")


def played(cache: Path, model: str, scenario: str, n: int, seed: int) -> dict[str, list[float]]:
    """Wins, captures and arrivals per instance of the model, evaluated once and cached in ``cache``."""
    from agents.baselines.e2e_ppo import EndToEndPPOPolicy
    from agents.evaluation.evaluate import evaluate

    if not cache.exists():
        res = evaluate(EndToEndPPOPolicy.load(model), scenario, n, seed=seed)
        atomic_write_text(cache, json.dumps({"wins": (res.outcome == 1).astype(int).tolist(),
                                             "captures": np.asarray(res.captures, dtype=float).tolist(),
                                             "arrivals": np.asarray(res.arrivals, dtype=float).tolist()}))
    return json.loads(cache.read_text())


def percent_ci(wins: np.ndarray) -> str:
    lo, hi = wilson_interval(int(wins.sum()), wins.size)
    return f"{100 * wins.mean():.1f} [{100 * lo:.1f}, {100 * hi:.1f}]"


def main() -> None:
    p = learning_parser(__doc__)
    p.set_defaults(instances=1000, root="runs/e2e_ppo")
    how = p.add_mutually_exclusive_group(required=True)
    how.add_argument("--wall-minutes", type=float, default=None, help="training minutes per seed")
    how.add_argument("--from-itm", default=None, metavar="RUN", help="each seed's ITM run folder, with {seed}: "
                     "its training seconds are the budget")
    how.add_argument("--env-steps", type=int, default=None, help="world steps per seed")
    p.add_argument("--eval-seed", type=int, default=HELD_OUT_SEED, help="base seed of the evaluation instances")
    p.add_argument("--params", default=None, metavar="FILE", help="best.json of swarm-hrl tune --algo e2e-ppo")
    p.add_argument("--n-worlds", type=int, default=None, help="worlds stepped together (default the trainer's)")
    p.add_argument("--no-scripted", action="store_true", help="do not play the scripted baselines beside it")
    args = p.parse_args()
    set_threads(1)
    from agents.baselines.e2e_ppo import train_e2e_ppo
    from agents.evaluation.scripted import scripted_policy
    from agents.tune.ppo import train_kwargs

    sc, n, es = args.scenario, args.instances, args.eval_seed
    settings: dict[str, Any] = {"scenario": sc}
    if args.params:
        settings.update(json.loads(Path(args.params).read_text())["settings"])
        if settings["scenario"] != sc:
            raise SystemExit(f"--params {args.params} was tuned on {settings['scenario']}, not {sc}")
    if args.n_worlds is not None:
        settings["n_worlds"] = args.n_worlds
    rows, pooled = [], []
    for s in args.seeds:
        spend, source = budget(args, s)
        out = Path(args.root) / f"e2e_ppo_{sc}_s{s}_{tag(args)}"
        result = train_e2e_ppo(**train_kwargs(settings), seed=s, out_dir=out, **spend)
        res = played(out / f"eval_{sc}_{es}_{n}_{result['trained_steps']}.json", result["model"], sc, n, es)
        wins = np.asarray(res["wins"], dtype=float)
        pooled.append(wins)
        rows.append([str(s), source, f"{result['wall_seconds']:.0f}", str(result["trained_steps"]),
                     str(result["episodes"]), percent_ci(wins), f"{np.mean(res['captures']):.2f}",
                     f"{np.mean(res['arrivals']):.2f}"])
        print(f"seed {s}: W.R. {100 * wins.mean():.1f}% after {result['trained_steps']} world steps, "
              f"{result['wall_seconds']:.0f} s", flush=True)
    rows.append(["pooled", "", "", "", "", percent_ci(np.concatenate(pooled)), "", ""])
    lines = [f"# The end-to-end PPO baseline on {sc}", "",
             "`python -m bench.e2e_ppo --scenario {} --seeds {} {} --instances {} --eval-seed {}{}`".format(
                 sc, " ".join(map(str, args.seeds)),
                 f"--from-itm {args.from_itm}" if args.from_itm else f"--wall-minutes {args.wall_minutes:g}"
                 if args.wall_minutes is not None else f"--env-steps {args.env_steps}", n, es,
                 f" --params {args.params}" if args.params else ""), "",
             f"{n} instances from seed {es}; W.R. with its 95% Wilson interval; world steps: engine steps of one "
             f"world (every pursuer moves once); seconds: training only, on one thread.", "",
             markdown_table(["seed", "budget", "trained s", "world steps", "training episodes", "W.R. % [95% CI]",
                             "captures", "arrivals"], rows), ""]
    if not args.no_scripted:
        scripted = [[name, percent_ci(cached_wins(Path(args.root) / f"scripted_{sc}_{es}_{n}" / f"{name}.json",
                                                  lambda name=name: scripted_policy(name), sc, n, es))]
                    for name in (*PAPER_BASELINES, REFERENCE)]
        lines += ["The scripted policies on the same instances:", "",
                  markdown_table(["policy", "W.R. % [95% CI]"], scripted), ""]
    text = "\n".join(lines)
    write_atomic(Path(args.out) / f"e2e_ppo_{sc}.md", text)
    print(text)


if __name__ == "__main__":
    main()

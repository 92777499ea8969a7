"""The end-to-end baseline's update cadence: one MADDPG update per vector step of 8 worlds (ours
so far) against the reference implementation's one update per 100 environment steps.

    python -m bench.e2e_cadence --scenario V10 --seeds 0 1 2 --every 1 12 --instances 1000

Each (every, seed) trains the reproduction's end-to-end job (warm-started by the interception
teacher, on the method preset's world-step budget, :func:`agents.baselines.e2e_drl.itm_env_steps`)
with ``train_freq = every`` vector steps, under ``--root``; the trained models play the held-out
instances (seed 20000) through the same evaluation as every policy. Reports the seconds each
training took, its W.R. per seed and pooled, and each cadence against the first, paired by
(seed, instance). Runs and evaluations are cached, so an interrupted measurement resumes.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from agents.evaluation.stats import paired_win_difference
from bench._common import learning_parser, markdown_table, set_threads, write_atomic
from bench.itm_batched import cached_wins
from swarm_gym.constants import HELD_OUT_SEED


def main() -> None:
    p = learning_parser(__doc__)
    p.set_defaults(instances=1000, root="runs/e2e_cadence")
    p.add_argument("--every", type=int, nargs="+", default=[1, 12], help="train_freq values, in vector steps")
    p.add_argument("--preset", default="method")
    args = p.parse_args()
    set_threads(1)
    from agents.baselines.e2e_drl import EndToEndPolicy, itm_env_steps, train_e2e
    from agents.itm.config import make_config

    config = make_config(args.preset, scenario=args.scenario)
    steps = itm_env_steps(config)["total"]
    wins: dict[int, list[np.ndarray]] = {}
    seconds: dict[int, list[float]] = {}
    for every in args.every:
        for s in args.seeds:
            out = Path(args.root) / f"{args.scenario}_every{every}_s{s}"
            if not (out / "model.zip").exists():
                train_e2e(args.scenario, steps, s, out_dir=out, checkpoint_every=max(1, steps // 5), resume=True,
                          warm_start=config.lower_warm_start, model_kwargs={"train_freq": every})
            seconds.setdefault(every, []).append(json.loads((out / "config.json").read_text())["wall_seconds"])
            wins.setdefault(every, []).append(cached_wins(
                out / f"wins_{args.scenario}_{HELD_OUT_SEED}_{args.instances}.json",
                lambda out=out: EndToEndPolicy.load(out / "model.zip"), args.scenario, args.instances, HELD_OUT_SEED))
            print(f"every {every} seed {s}: {100 * wins[every][-1].mean():.1f}% in {seconds[every][-1] / 60:.1f} min",
                  flush=True)
    first = np.stack(wins[args.every[0]])
    rows = []
    for every in args.every:
        w = np.stack(wins[every])
        diff = "" if every == args.every[0] else "{:+.1f} [{:+.1f}, {:+.1f}]".format(*paired_win_difference(w, first))
        rows.append([every, every * 8, " / ".join(f"{100 * x.mean():.1f}" for x in w), f"{100 * w.mean():.1f}",
                     diff, " / ".join(f"{t / 60:.1f}" for t in seconds[every])])
    text = "\n".join([
        f"# The end-to-end baseline's update cadence on {args.scenario}", "",
        f"`python -m bench.e2e_cadence --scenario {args.scenario} --seeds {' '.join(map(str, args.seeds))} "
        f"--every {' '.join(map(str, args.every))} --instances {args.instances}`", "",
        f"{steps:,} world steps per run (the {args.preset} preset's ITM budget), warm start "
        f"{config.lower_warm_start}; {args.instances} held-out instances from seed {HELD_OUT_SEED}; 8 worlds per "
        "vector step. Minutes are wall time beside other work.", "",
        markdown_table(["train_freq (vector steps)", "world steps per update", "W.R. % per seed", "W.R. % pooled",
                        f"minus every {args.every[0]}, paired [95% CI]", "training minutes per seed"], rows), ""])
    write_atomic(Path(args.out) / f"e2e_cadence_{args.scenario}.md", text)
    print(text)


if __name__ == "__main__":
    main()

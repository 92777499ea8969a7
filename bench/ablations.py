"""The ablations of the integration training method, each against the full method, paired by
(seed, instance).

Every ablation of :data:`agents.itm.config.ABLATIONS` (HRL/IMVE, fixed H = 13/16/19, ITM/UL,
ITM/LL, ITM/UL&LL) cross-trains on the defaults of the paper preset, from the same pre-trained
layers as the full method (``bench.learning``'s pre-training of each seed). An ablation without a
pre-training starts that layer fresh: its copy of the pre-trained folder leaves the layer out, as
the ITM does when it skips the phase. Each is played as it was trained
(:func:`agents.reproduce.eval_jobs.trained_hrl`) on the same fixed instances, and the report gives its
W.R. per seed and the pooled difference to the full method with a 95% interval.

    python -m bench.ablations --scenario V10 --seeds 0 1 2 --instances 200

Finished runs and evaluations are cached under ``--root`` (shared with ``bench.learning``), so an
interrupted measurement resumes; ``--only`` runs some ablations and reports what is finished.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from agents.itm.branch import cross_train_from
from bench._common import learning_parser
from bench.itm_batched import cached_wins, paired, pretrained_wins
from bench.learning import pretrained, scripted_wins
from swarm_gym.io import atomic_write_text

#: the ablations in the order they run, with the names of docs/results.md
ORDER = ("none", "noIMVE", "H13", "H16", "H19", "ITM/UL", "ITM/LL", "ITM/UL&LL")
LABELS = {"pre": "pre-trained layers, H = 16", "none": "full method (UQ-HRL)", "noIMVE": "HRL/IMVE",
          "H13": "H = 13", "H16": "H = 16", "H19": "H = 19",
          "ITM/UL": "ITM/UL", "ITM/LL": "ITM/LL", "ITM/UL&LL": "ITM/UL&LL"}


def slug(ablation: str) -> str:
    return "ab-" + ablation.replace("/", "-").replace("&", "")


def ablation_run(root: Path, pre: Path, ablation: str, seed: int, scenario: str, settings: dict[str, Any]) -> Path:
    """The ablation's cross-training from a copy of the seed's pre-trained folder, less the layers
    whose pre-training it skips (:func:`agents.itm.branch.branch`)."""
    from agents.itm.run import make_config

    return cross_train_from(pre, root / f"{slug(ablation)}_{scenario}_s{seed}",
                            make_config("paper", ablation, scenario=scenario, **settings), seed).out


def main() -> None:
    from agents.itm.config import parse_overrides
    from agents.itm.run import make_config
    from agents.reproduce.eval_jobs import trained_hrl

    p = learning_parser(__doc__)
    p.add_argument("--only", nargs="+", choices=ORDER, default=list(ORDER), help="ablations to run now")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                   help="ITMConfig override for every ablation (repeatable; values are JSON)")
    args = p.parse_args()
    settings = parse_overrides(args.set)
    root, sc, n = Path(args.root), args.scenario, args.instances
    root.mkdir(parents=True, exist_ok=True)
    for ablation in [a for a in ORDER if a in args.only]:
        for seed in args.seeds:
            run_dir = ablation_run(root, pretrained(root, seed, sc, settings), ablation, seed, sc, settings)
            won = cached_wins(run_dir / f"wins_{sc}_{n}.json", lambda r=run_dir: trained_hrl(r), sc, n)
            print(f"{ablation} seed {seed}: {100 * won.mean():.1f}%", flush=True)
    refresh = make_config("paper", scenario=sc, **settings).end_on_loss
    pre_won = np.stack([pretrained_wins(pretrained(root, seed, sc, settings), sc, n, refresh_on_loss=refresh)
                        for seed in args.seeds])      # the pre-trained layers, as bench.learning plays them
    scripted = scripted_wins(root, sc, n)
    best = max(scripted, key=lambda k: scripted[k].mean())
    report = write_report(root, Path(args.out), sc, n, args.seeds, args.set, pre_won,
                          f"Strongest scripted policy on these instances: {best} {100 * scripted[best].mean():.1f}%.")
    print(report.read_text())


def write_report(root: Path, out: Path, sc: str, n: int, seeds: list[int], sets: list[str],
                 pre_won: np.ndarray, footer: str = "") -> Path:
    """The Markdown table of every finished ablation (all seeds evaluated) against the full method,
    and of the pre-trained layers (H = 16) they all start from."""
    def wins_of(ablation: str) -> np.ndarray | None:
        if ablation == "pre":
            return pre_won
        files = [root / f"{slug(ablation)}_{sc}_s{s}" / f"wins_{sc}_{n}.json" for s in seeds]
        if not all(f.exists() for f in files):
            return None
        return np.stack([np.array(json.loads(f.read_text()), dtype=float) for f in files])

    full = wins_of("none")
    cmd = f"python -m bench.ablations --scenario {sc} --seeds {' '.join(map(str, seeds))} --instances {n}" + \
        "".join(f" --set {s}" for s in sets)
    lines = [f"# Ablations on {sc}: {n} fixed instances, seeds {seeds}", "", f"`{cmd}`", "",
             "| variant | W.R. % per seed | pooled W.R. % | minus the full method, paired [95% CI] |",
             "|---|---|---|---|"]
    for ablation in ("pre", *ORDER):
        won = wins_of(ablation)
        if won is None:
            continue
        diff = "" if full is None or ablation == "none" else \
            "{:+.1f} [{:+.1f}, {:+.1f}]".format(*paired(100 * (won - full).ravel()))
        lines.append(f"| {LABELS[ablation]} | {' / '.join(f'{100 * w.mean():.1f}' for w in won)} | "
                     f"{100 * won.mean():.1f} | {diff} |")
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"ablations_{sc}.md"
    atomic_write_text(path, "\n".join(lines + ["", footer] if footer else lines) + "\n")
    return path


if __name__ == "__main__":
    main()

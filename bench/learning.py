"""Does cross-training improve the layers? Its gain over the pre-trained layers, paired by instance.

For each seed the paper preset's pre-training (phases 1-2) runs once under ``--root``; each
variant (a name and ``--set`` overrides of the ITM configuration) cross-trains from a copy of those
layers. On a fixed instance set (``--instances`` from the evaluation's base seed) it then plays:

- the full method as it was trained (both layers, H from the ensemble, re-allocating when a target
  leaves play if the run was cross-trained so: :func:`agents.reproduce.eval_jobs.trained_hrl`);
- its own pre-trained layers, H = 16, re-allocating on a lost target as the variant does;
- every scripted policy of :data:`agents.evaluation.scripted.SCRIPTED`; the yardstick is the
  strongest of them on these instances (chosen on the same instances: a bias in its favour).

It prints and writes ``--out``/VARIANT_SCENARIO.md: W.R. per seed, and the pooled differences
paired by (seed, instance) with their 95% intervals. Finished runs and evaluations are cached, so an
interrupted measurement resumes.

    python -m bench.learning outcome --seeds 0 1 2 --set round_path_weight=0 --set round_allo_weight=0 \\
        --set arrival_penalty=1 --set outcome_reward=5 --set option_discount='"option"' --set end_on_loss=true
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from agents.itm.branch import PRETRAIN_FIELDS as BRANCH_FIELDS
from agents.itm.branch import cross_train_from, pretrain_only
from bench._common import learning_parser, write_atomic
from bench.itm_batched import cached_wins, paired, pretrained_wins

#: ITMConfig fields that shape the pre-training (:data:`agents.itm.branch.PRETRAIN_FIELDS`, and the
#: switches of a skipped phase); a variant that sets one gets its own pre-trained layers
PRETRAIN_FIELDS = (*(f for f in BRANCH_FIELDS if f != "scenario"), "pretrain_upper", "pretrain_lower")


def pretrain_tag(settings: dict[str, Any]) -> tuple[str, dict[str, Any]]:
    """The folder tag of a variant's pre-trained layers and the settings that shape them: those
    of :data:`PRETRAIN_FIELDS`, dotted ones (``overrides.route_reward``) included; "paper" if none."""
    pre = {k: v for k, v in settings.items() if k.split(".")[0] in PRETRAIN_FIELDS}
    flat: dict[str, Any] = {}
    for k, v in pre.items():
        flat.update({f"{k}.{kk}": vv for kk, vv in v.items()} if isinstance(v, dict) else {k: v})
    return "_".join(f"{k}-{v}" for k, v in sorted(flat.items())) or "paper", pre


def pretrained(root: Path, seed: int, scenario: str, settings: dict[str, Any]) -> Path:
    """The seed's pre-trained layers (phases 1-2 done) for the variant's pre-training fields
    (:func:`agents.itm.branch.pretrain_only`)."""
    from agents.itm.run import make_config

    tag, pre_settings = pretrain_tag(settings)
    return pretrain_only(make_config("paper", scenario=scenario, **pre_settings),
                         root / f"pre_{scenario}_{tag}_s{seed}", seed)


def cross_trained(root: Path, pre: Path, variant: str, seed: int, scenario: str, settings: dict[str, Any]) -> Path:
    """The variant's cross-training from a copy of the pre-trained folder (:func:`agents.itm.branch.branch`)."""
    from agents.itm.run import make_config

    return cross_train_from(pre, root / f"{variant}_{scenario}_s{seed}",
                            make_config("paper", scenario=scenario, **settings), seed).out


def scripted_wins(root: Path, scenario: str, n_instances: int) -> dict[str, np.ndarray]:
    """Every scripted policy's wins on the fixed instances, cached in ``root``: the yardstick."""
    from agents.evaluation.scripted import SCRIPTED, scripted_policy

    return {name: cached_wins(root / f"wins_{name}_{scenario}_{n_instances}.json",
                              lambda name=name: scripted_policy(name), scenario, n_instances) for name in SCRIPTED}


def main() -> None:
    from agents.itm.config import parse_overrides
    from agents.reproduce.eval_jobs import trained_hrl

    p = learning_parser(__doc__)
    p.add_argument("variant", help="name of the variant (its run folders and report)")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                   help="ITMConfig override of the paper preset (repeatable; values are JSON)")
    args = p.parse_args()
    settings = parse_overrides(args.set)
    root, n, sc = Path(args.root), args.instances, args.scenario
    root.mkdir(parents=True, exist_ok=True)
    from agents.itm.run import make_config

    # the pre-trained layers re-allocate on a lost target as the variant's cross-training does
    refresh = make_config("paper", scenario=args.scenario, **settings).end_on_loss
    won: dict[tuple[Any, ...], np.ndarray] = {}
    for seed in args.seeds:
        t0 = time.perf_counter()
        pre = pretrained(root, seed, sc, settings)
        won[seed, "pre"] = pretrained_wins(pre, sc, n, refresh_on_loss=refresh)
        run_dir = cross_trained(root, pre, args.variant, seed, sc, settings)
        won[seed, "full"] = cached_wins(run_dir / f"wins_{sc}_{n}.json", lambda run_dir=run_dir: trained_hrl(run_dir),
                                        sc, n)
        print(f"seed {seed}: pre-trained {100 * won[seed, 'pre'].mean():.1f}%, full method "
              f"{100 * won[seed, 'full'].mean():.1f}% ({time.perf_counter() - t0:.0f} s)", flush=True)
    scripted = scripted_wins(root, sc, n)
    best = max(scripted, key=lambda k: scripted[k].mean())
    full = np.concatenate([won[s, "full"] for s in args.seeds])
    pre_all = np.concatenate([won[s, "pre"] for s in args.seeds])
    yard = np.tile(scripted[best], len(args.seeds))
    cmd = f"python -m bench.learning {args.variant} --seeds {' '.join(map(str, args.seeds))} --scenario {sc} " \
          f"--instances {n}" + "".join(f" --set {s}" for s in args.set)
    lines = [f"# {args.variant}: cross-training on {sc}, {n} fixed instances, seeds {args.seeds}", "", f"`{cmd}`", "",
             "| seed | pre-trained layers, H = 16 | full method | difference |", "|---|---|---|---|"]
    for s in args.seeds:
        lines.append(f"| {s} | {100 * won[s, 'pre'].mean():.1f} | {100 * won[s, 'full'].mean():.1f} | "
                     f"{100 * (won[s, 'full'].mean() - won[s, 'pre'].mean()):+.1f} |")
    lines += ["", f"Strongest scripted policy on these instances: {best} {100 * scripted[best].mean():.1f}% "
              "(" + ", ".join(f"{k} {100 * v.mean():.1f}" for k, v in scripted.items()) + ").", "",
              "| paired by (seed, instance) | W.R. points [95% CI] |", "|---|---|"]
    for label, diff in (("full method - pre-trained layers", full - pre_all), (f"full method - {best}", full - yard)):
        m, lo_, hi = paired(100 * diff)
        lines.append(f"| {label} | {m:+.1f} [{lo_:+.1f}, {hi:+.1f}] |")
    write_atomic(Path(args.out) / f"{args.variant}_{sc}.md", "\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()

"""The full method against its pre-trained layers, its variants and the scripted references, paired
by (seed, instance) on the held-out instances.

    python -m bench.full_method --scenario V10 --seeds 0 1 2 --runs runs/full_V10_s{seed}

``--runs`` names each seed's finished ITM run folder (``{seed}`` is replaced). For each seed the
report plays, on ``--instances`` instances from ``--eval-seed`` (the held-out 20000):

- the run as it was trained (:func:`agents.evaluation.trained.trained_policy`);
- its pre-trained layers before cross-training, at the run's floor h_min of eq. 21, re-allocating
  on a lost target;
- with ``--variants``, cross-trainings from the same pre-trained layers (:func:`agents.itm.branch.cross_train_from`):
  ``noIMVE`` (HRL/IMVE), ``H13`` (fixed H = 13), ``paper`` (the paper's candidate rows under the same
  imitation and cross-training: it keeps the seed's lower pre-training and runs phase 1 of its own),
  or any ``NAME:FIELD=VALUE,...`` of ITMConfig overrides (values are JSON). A variant with a phase 1
  of its own also reports its pre-trained layers; ``--pretrained-only`` stops such variants there;

- with ``--play-h H``, the trained run played at a fixed H (its own models, re-allocating on a lost
  target as trained): what the ensemble's H is worth at play time;

- with ``--against LABEL=RUNS``, other finished runs of the same seeds (another budget, say), paired
  seed by seed;

and the scripted rows of :mod:`bench.imitation` (cached under ``--root``). Every evaluation is
cached in its run folder, so an interrupted measurement resumes.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from agents.evaluation.stats import paired_win_difference as paired
from bench._common import learning_parser, markdown_table, set_threads, write_atomic
from bench.imitation import HELD_OUT_SEED, PAPER_BASELINES, REFERENCE
from bench.itm_batched import cached_wins

#: the variants by name: ITMConfig overrides of the full run's configuration
VARIANTS: dict[str, dict[str, Any]] = {"noIMVE": {"use_imve": False}, "H13": {"fixed_h": 13},
                                       "paper": {"features": "paper"}}


def parse_variant(text: str) -> tuple[str, dict[str, Any]]:
    """``NAME`` of :data:`VARIANTS` or ``NAME:FIELD=VALUE,...`` (values JSON, else strings)."""
    name, _, spec = text.partition(":")
    if not spec:
        if name not in VARIANTS:
            raise ValueError(f"unknown variant {name!r}; give NAME:FIELD=VALUE,... or one of {', '.join(VARIANTS)}")
        return name, VARIANTS[name]
    out: dict[str, Any] = {}
    for item in spec.split(","):
        key, eq, value = item.partition("=")
        if not eq:
            raise ValueError(f"variant {name!r}: {item!r} is not FIELD=VALUE")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return name, out


def pretrained_policy(run: Path) -> Any:
    """The run's pre-trained layers, at its h_min, re-allocating on a lost target."""
    from agents.deploy.model_files import load_layer
    from agents.hrl.policy import HierarchicalPolicy
    from agents.itm.config import ITMConfig

    cfg = ITMConfig(**json.loads((run / "config.json").read_text()))
    return HierarchicalPolicy(load_layer(run / "upper_pretrain" / "model.zip", "upper"),
                              load_layer(run / "lower_pretrain" / "model.zip", "lower"),
                              interaction_step=cfg.truncation_rule().h_min, refresh_on_loss=True)


def variant_run(run: Path, name: str, overrides: dict[str, Any], seed: int,
                pretrained_only: bool = False) -> tuple[Path, str]:
    """Train the variant from ``run``'s pre-trained layers (or resume it): its folder, and what it
    kept of them (:func:`agents.itm.branch.keeps`). With ``pretrained_only`` a variant that keeps
    the lower layer alone stops after its own phase 1."""
    from agents.itm.branch import cross_train_from, keeps
    from agents.itm.config import ITMConfig

    reference = ITMConfig(**json.loads((run / "config.json").read_text()))
    config = ITMConfig(**{**reference.to_json(), **overrides})
    keep = keeps(config, reference)
    out = run.with_name(f"{run.name}_{name}")
    state = out / "state.json"
    phase = json.loads(state.read_text()).get("phase") if state.exists() else None
    if phase == "done" or (pretrained_only and phase == "cross"):
        return out, keep                            # finished (perhaps by an earlier version of the code)
    cross_train_from(run, out, config, seed, keep, until_episodes=0 if pretrained_only and keep == "lower" else None)
    return out, keep


def main() -> None:
    p = learning_parser(__doc__)
    p.set_defaults(instances=1000, root="runs/imitation")
    p.add_argument("--runs", required=True, help="each seed's ITM run folder, with {seed}")
    p.add_argument("--eval-seed", type=int, default=HELD_OUT_SEED)
    p.add_argument("--variants", nargs="*", default=[], help="noIMVE, H13 or NAME:FIELD=VALUE,...")
    p.add_argument("--play-h", type=int, nargs="*", default=[], help="also play each run at these fixed H")
    p.add_argument("--pretrained-only", action="store_true",
                   help="a variant with a phase 1 of its own stops there (its pre-trained layers only)")
    p.add_argument("--tag", default="full_method", help="the report's name: OUT/TAG_SCENARIO.md")
    p.add_argument("--against", nargs="*", default=[], metavar="LABEL=RUNS",
                   help="other finished runs of each seed (RUNS with {seed}), paired seed by seed, e.g. another budget")
    args = p.parse_args()
    set_threads(1)
    from agents.evaluation.scripted import scripted_policy
    from agents.evaluation.trained import hierarchical_from_paths, trained_policy

    sc, n, es = args.scenario, args.instances, args.eval_seed
    variants = [parse_variant(v) for v in args.variants]
    scripted = {name: cached_wins(Path(args.root) / f"scripted_{sc}_{es}_{n}" / f"{name}.json",
                                  lambda name=name: scripted_policy(name), sc, n, es)
                for name in (*PAPER_BASELINES, REFERENCE)}
    rows: dict[str, list[np.ndarray]] = {"full method": [], "pre-trained layers": []}
    for name, _ in variants:
        rows.update({f"{name}, pre-trained layers": [], name: []})
    rows.update({f"full method played at H = {h}": [] for h in args.play_h})
    against = [tuple(a.split("=", 1)) for a in args.against]
    if any(len(a) != 2 for a in against):
        raise SystemExit("--against takes LABEL=RUNS, e.g. full_budget=runs/fullC_V10_s{seed}")
    rows.update({label: [] for label, _ in against})
    for s in args.seeds:
        run = Path(args.runs.format(seed=s))
        if json.loads((run / "state.json").read_text()).get("phase") != "done":
            raise SystemExit(f"{run} has not finished training (state.json phase is not 'done')")
        rows["full method"].append(cached_wins(run / f"wins_{sc}_{es}_{n}.json", lambda run=run: trained_policy(run),
                                               sc, n, es))
        rows["pre-trained layers"].append(cached_wins(run / f"wins_pre_{sc}_{es}_{n}.json",
                                                      lambda run=run: pretrained_policy(run), sc, n, es))
        for h in args.play_h:
            rows[f"full method played at H = {h}"].append(cached_wins(
                run / f"wins_h{h}_{sc}_{es}_{n}.json",
                lambda run=run, h=h: hierarchical_from_paths(run / "upper.zip", run / "lower.zip", h), sc, n, es))
        for label, pattern in against:
            other = Path(pattern.format(seed=s))
            rows[label].append(cached_wins(other / f"wins_{sc}_{es}_{n}.json", lambda o=other: trained_policy(o),
                                           sc, n, es))
        for name, overrides in variants:
            out, keep = variant_run(run, name, overrides, s, args.pretrained_only)
            if keep == "lower":
                rows[f"{name}, pre-trained layers"].append(cached_wins(
                    out / f"wins_pre_{sc}_{es}_{n}.json", lambda out=out: pretrained_policy(out), sc, n, es))
            if not (args.pretrained_only and keep == "lower"):
                rows[name].append(cached_wins(out / f"wins_{sc}_{es}_{n}.json", lambda out=out: trained_policy(out),
                                              sc, n, es))
        print(f"seed {s}: " + ", ".join(f"{k} {100 * v[-1].mean():.1f}%" for k, v in rows.items() if v), flush=True)
    full = np.stack(rows["full method"])
    best = max(PAPER_BASELINES, key=lambda k: scripted[k].mean())
    table = []
    for name, wins in ((k, v) for k, v in rows.items() if v):
        w = np.stack(wins)
        diff = "" if name == "full method" else "{:+.1f} [{:+.1f}, {:+.1f}]".format(*paired(full, w))
        table.append([name, " / ".join(f"{100 * x.mean():.1f}" for x in w), f"{100 * w.mean():.1f}", diff])
    for name, w in scripted.items():
        table.append([name, "", f"{100 * w.mean():.1f}", "{:+.1f} [{:+.1f}, {:+.1f}]".format(*paired(full, w))])
    text = "\n".join([
        f"# The full method on {sc}", "",
        f"`python -m bench.full_method --scenario {sc} --seeds {' '.join(map(str, args.seeds))} --runs {args.runs} "
        f"--instances {n} --eval-seed {es}" + (f" --variants {' '.join(args.variants)}" if args.variants else "")
        + (f" --play-h {' '.join(map(str, args.play_h))}" if args.play_h else "")
        + (" --pretrained-only" if args.pretrained_only else "")
        + (f" --against {' '.join(args.against)}" if args.against else "") + "`",
        "", f"{n} instances from seed {es}; the strongest of the paper's baselines here: {best}; lowest seed of the "
        f"full method {100 * full.mean(axis=1).min():.1f}%.", "",
        markdown_table(["policy", "W.R. % per seed", "W.R. % pooled", "full method minus it, paired [95% CI]"], table),
        ""])
    write_atomic(Path(args.out) / f"{args.tag}_{sc}.md", text)
    print(text)


if __name__ == "__main__":
    main()

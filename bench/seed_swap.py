"""Where does the spread between training seeds come from? Every seed's pre-trained upper layer
with every seed's pre-trained lower layer, on the same fixed instances.

Reads the pre-trained folders that ``bench.learning`` and ``bench.ablations`` make under ``--root``
(``pre_SCENARIO_paper_sS``), plays each pair at H = 16, re-allocating when a target leaves play
(as the pre-trained layers are compared there), and writes a matrix of W.R. with the means by
upper and by lower to ``--out``/seed_swap_SCENARIO.md. Evaluations are cached beside the folders.

    python -m bench.seed_swap --root runs/learning --scenario V10 --seeds 0 1 2 --instances 200
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bench._common import learning_parser, write_atomic
from bench.itm_batched import pretrained_wins


def main() -> None:
    p = learning_parser(__doc__)
    args = p.parse_args()
    root, sc, n, seeds = Path(args.root), args.scenario, args.instances, args.seeds
    pre = {s: root / f"pre_{sc}_paper_s{s}" for s in seeds}
    for d in pre.values():
        if not (d / "upper_pretrain" / "model.zip").exists() or not (d / "lower_pretrain" / "model.zip").exists():
            raise SystemExit(f"--root: {d} has no pre-trained upper_pretrain/ and lower_pretrain/ models")
    wr = np.zeros((len(seeds), len(seeds)))
    for i, su in enumerate(seeds):
        for j, sl in enumerate(seeds):
            wr[i, j] = 100 * pretrained_wins(pre[su], sc, n, refresh_on_loss=True, lower_from=pre[sl]).mean()
            print(f"upper s{su} x lower s{sl}: {wr[i, j]:.1f}%", flush=True)
    lines = [f"# Pre-trained layers across seeds on {sc}: {n} fixed instances, H = 16", "",
             f"`python -m bench.seed_swap --scenario {sc} --seeds {' '.join(map(str, seeds))} --instances {n}`", "",
             "| upper \\ lower | " + " | ".join(f"lower s{s}" for s in seeds) + " | mean |",
             "|---|" + "---|" * (len(seeds) + 1)]
    for i, s in enumerate(seeds):
        lines.append(f"| upper s{s} | " + " | ".join(f"{v:.1f}" for v in wr[i]) + f" | {wr[i].mean():.1f} |")
    lines.append("| mean | " + " | ".join(f"{v:.1f}" for v in wr.mean(0)) + f" | {wr.mean():.1f} |")
    write_atomic(Path(args.out) / f"seed_swap_{sc}.md", "\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()

"""The command line of the calibration: ``python -m swarm_gym.calibrate`` and ``swarm-hrl calibrate``."""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence

from swarm_gym.calibrate import fit, report, runner
from swarm_gym.calibrate.bands import band_violations
from swarm_gym.calibrate.registry import ENTRY_POINT_GROUP, POLICIES
from swarm_gym.calibrate.runner import CALIBRATION_SEED, DEFAULT_SCENARIOS
from swarm_gym.constants import MAX_INSTANCES
from swarm_gym.fitted import FITTED_PATH
from swarm_gym.scenario import FAMILIES, PRESET_OBSTACLES, preset, scenario_argument
from swarm_gym.validation import check_int

DESCRIPTION = "Calibration of the world: win rates of the scripted policies over fixed instances, and the fit."


def add_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The calibration's options on ``parser`` (``swarm-hrl calibrate`` adds them to its subcommand)."""
    parser.add_argument("--n-instances", type=int, default=100,
                        help=f"fixed instances per scenario (at most {MAX_INSTANCES})")
    parser.add_argument("--obstacles", type=int, nargs="+", default=list(PRESET_OBSTACLES),
                        help="moving obstacles per world (one table each)")
    parser.add_argument("--families", nargs="+", default=list(FAMILIES), choices=list(FAMILIES),
                        help="preset families: calibrated (the defaults) and paper (the paper's radii everywhere)")
    parser.add_argument("--density-scaled", action="store_true",
                        help="arena width and start bands scaled with sqrt(N / 10)")
    parser.add_argument("--scenarios", nargs="+", default=list(DEFAULT_SCENARIOS), type=scenario_argument,
                        help="preset names (any case), e.g. V10 V20")
    parser.add_argument("--policies", nargs="+", default=None,
                        help=f"scripted policies (default: all; built in: {', '.join(POLICIES)}, plus the "
                             f"entry points of {ENTRY_POINT_GROUP}, e.g. the paper's baselines)")
    parser.add_argument("--seed", type=int, default=CALIBRATION_SEED, help="base seed: instance k uses seed + k")
    parser.add_argument("--out", action="append", default=[],
                        help="also write the table here (.md or .csv); may be repeated")
    parser.add_argument("--check", action="store_true",
                        help="exit 1 when the calibrated family leaves the design bands")
    parser.add_argument("--fit", action="store_true",
                        help=f"first refit capture_radius_scale per preset and rewrite swarm_gym/{FITTED_PATH.name}")
    return parser


def run_from_args(args: argparse.Namespace) -> int:
    """Run the calibration as ``args`` (of :func:`add_arguments`) ask: 1 when ``--check`` finds the
    calibrated family out of band, else 0."""
    check_int("--n-instances", args.n_instances, maximum=MAX_INSTANCES)
    bad_k = [k for k in args.obstacles if k < 0]
    if bad_k:
        raise ValueError(f"--obstacles must be >= 0, got {bad_k}")
    if args.fit:
        sizes = sorted({preset(s).n_pursuers for s in args.scenarios})
        start = time.perf_counter()
        fit.fit_presets(sizes, [k for k in args.obstacles if k in PRESET_OBSTACLES], args.n_instances, args.seed)
        print(f"fitted in {time.perf_counter() - start:.1f} s; wrote {FITTED_PATH.name}")
    start = time.perf_counter()
    arena = "density-scaled arena" if args.density_scaled else "the paper's arena (40 x 20 m)"
    all_rows, bad = [], []
    for family in args.families:
        for k in args.obstacles:
            rows = runner.calibration_table(args.scenarios, args.n_instances, k, args.density_scaled, args.policies,
                                            args.seed, family)
            all_rows += rows
            print(f"\n{family} presets, {k} obstacles, {arena}, {args.n_instances} instances from seed {args.seed}; "
                  "W.R. [95% CI] (captured / arrived fraction / collisions), strongest in bold:")
            print(report.to_markdown(rows), end="")
            for line in band_violations(rows):
                print(f"band: {family}: {line}")
                bad += [line] if family == "calibrated" else []
    print(f"({time.perf_counter() - start:.1f} s)")
    for path in args.out:
        report.write_table(all_rows, path)
        print(f"wrote {path}")
    return 1 if (args.check and bad) else 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m swarm_gym.calibrate ARGS``: the exit status."""
    parser = argparse.ArgumentParser(prog="python -m swarm_gym.calibrate", description=DESCRIPTION)
    parser = add_arguments(parser)
    return run_from_args(parser.parse_args(argv))

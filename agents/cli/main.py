"""The ``swarm-hrl`` command line.

Built-in subcommands:

- ``swarm-hrl demo --out DIR``: the main job on its embedded defaults: quick ITM on V10, then 100
  fixed V10 instances for UQ-HRL and the scripted policies (Re., Ti., W.R. with 95% intervals), an
  episode GIF and a trajectory figure in the style of the paper's Fig. 6, and the learning curves.
- ``swarm-hrl calibrate``: the calibration table (same options as ``python -m swarm_gym.calibrate``).

The other subcommands live beside their code: :data:`SUBCOMMANDS` names, for each one, the module
whose ``add_cli(subparsers)`` adds it. Registration is explicit and fails loudly: a module that
cannot be imported, has no ``add_cli``, or does not add the subcommands registered to it raises.
Subcommands set ``func`` with ``set_defaults``; an integer it returns is the exit status.

The subcommand modules import their libraries (torch, SB3, matplotlib, Optuna) inside their
functions, and add the options that need them with :func:`agents.common.cli.defer_arguments`, so
that ``swarm-hrl --version`` and ``swarm-hrl --help`` import none of them
(``tests/test_cli_fast.py``).
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from agents.common.cli import OneLineParser, SubcommandParser, run_parsed
from agents.common.json_files import read_json_object
from swarm_gym.constants import EVAL_SEED, MAX_INSTANCES
from swarm_gym.scenario import scenario_argument

#: subcommand -> the module whose ``add_cli(subparsers)`` adds it
SUBCOMMANDS: dict[str, str] = {
    "pretrain-lower": "agents.cli.pretrain_lower",
    "render": "agents.cli.render",
    "pretrain-upper": "agents.cli.pretrain_upper",
    "train": "agents.cli.train",
    "eval": "agents.cli.eval",
    "reproduce": "agents.cli.reproduce",
    "export": "agents.cli.export",
    "tune": "agents.cli.tune",
    "zoo": "agents.cli.zoo",
}
#: the subcommands that this module adds itself
BUILTIN_SUBCOMMANDS = ("demo", "calibrate")
DEMO_SCENARIO = "V10"
DEMO_SEED = EVAL_SEED


def register_subcommands(subparsers: Any, registry: Mapping[str, str] = SUBCOMMANDS) -> list[str]:
    """Import each module of ``registry`` and call its ``add_cli(subparsers)`` once.

    :return: the modules imported, in order.
    :raises ImportError: a registered module cannot be imported.
    :raises RuntimeError: a module has no ``add_cli``, or its ``add_cli`` did not add a subcommand
        registered to it.
    """
    modules: dict[str, list[str]] = {}
    for command, name in registry.items():
        modules.setdefault(name, []).append(command)
    for name, commands in modules.items():
        mod = importlib.import_module(name)
        add_cli = getattr(mod, "add_cli", None)
        if add_cli is None:
            raise RuntimeError(f"CLI module {name} has no add_cli(subparsers)")
        add_cli(subparsers)
        missing = [c for c in commands if c not in subparsers.choices]
        if missing:
            raise RuntimeError(f"CLI module {name} did not add its subcommand(s) {', '.join(missing)}")
    return list(modules)


# --------------------------------------------------------------------------------------------
def film_episode(policy: Any = None, scenario: str = DEMO_SCENARIO, seed: int = DEMO_SEED, frame_every: int = 2,
                 fps: float = 12.0, size: tuple[int, int] = (640, 360),
                 progress: bool = False) -> tuple[list[np.ndarray], list[dict[str, Any]], Any]:
    """Play one episode of ``policy`` (``reset(engine)``, ``step(engine) -> (velocities, allocation)``;
    default: greedy pursuit) on instance ``seed``.

    :return: the frames (every ``frame_every``-th step, the last held for a second), the
        per-step snapshots and the scenario.
    """
    from agents.evaluation.figures import episode_steps
    from agents.evaluation.scripted import greedy_pursuit_policy
    from swarm_gym import render
    from swarm_gym.engine import ONGOING
    from swarm_gym.scenario import preset
    from swarm_gym.validation import check_int

    check_int("frame_every", frame_every)
    check_int("--seed", seed, minimum=0)
    policy = greedy_pursuit_policy() if policy is None else policy
    cfg = preset(scenario)
    history: list[dict[str, Any]] = []
    frames: list[np.ndarray] = []
    trail_len = 60
    from tqdm.auto import tqdm

    with tqdm(total=cfg.max_steps, desc="episode", unit="step", disable=not progress) as bar:
        for engine, alloc in episode_steps(policy, cfg, seed):
            history.append(render.snapshot(engine, 0, alloc))
            if len(history) == 1:                          # the start
                frames.append(render.render_frame(engine, 0, alloc, size=size))
                continue
            bar.update(1)
            if len(history) % frame_every == 0 or engine.outcome[0] != ONGOING:
                trails = render.trails_from_history(history, trail_len)
                frames.append(render.render_frame(engine, 0, alloc, trails=trails, size=size))
    frames.extend([frames[-1]] * int(fps))                     # hold the last frame for a second
    return frames, history, cfg


def episode_title(cfg: Any, label: str, seed: int, last: dict[str, Any]) -> str:
    from swarm_gym import render

    n_j = cfg.n_evaders
    n_capt, n_arr = int(last["e_captured"].sum()), int(last["e_arrived"].sum())
    return (f"{cfg.name}, {label}, instance seed {seed}: {render.outcome_word(last['outcome'])} at step "
            f"{int(last['t'])} (captured {n_capt}/{n_j}, arrived {n_arr}/{n_j})")


def run_demo_episode(out: Path, policy: Any = None, label: str = "greedy allocation (eq. 43) + pure pursuit",
                     scenario: str = DEMO_SCENARIO, seed: int = DEMO_SEED, frame_every: int = 2, fps: float = 12.0,
                     size: tuple[int, int] = (640, 360)) -> dict[str, Any]:
    """Play one episode of ``policy`` (default: greedy pursuit) and write ``episode.gif`` and
    ``trajectory.png`` (Fig. 6 style) into ``out``."""
    from agents.evaluation import figures

    frames, history, cfg = film_episode(policy, scenario, seed, frame_every, fps, size)
    out.mkdir(parents=True, exist_ok=True)
    gif = figures.write_gif(frames, out / "episode.gif", fps=fps)
    last = history[-1]
    png = figures.trajectory_figure(history, out / "trajectory.png", panels=4,
                                    title=episode_title(cfg, label, seed, last))
    return {"gif": gif, "png": png, "steps": int(last["t"]), "outcome": int(last["outcome"]),
            "captures": int(last["e_captured"].sum()), "arrivals": int(last["e_arrived"].sum()),
            "frames": len(frames)}


def uq_hrl_policy(itm_dir: Path) -> Any:
    """The trained UQ-HRL of an ITM folder (or of a bundle folder, ``swarm-hrl export``): both
    layers, played as the run played them (:func:`agents.evaluation.trained.trained_policy`: H from
    the ensemble when it has one, re-allocation on a lost target if it was cross-trained so)."""
    from agents.evaluation.trained import trained_policy

    return trained_policy(itm_dir)


def uq_hrl_name(itm_dir: Path) -> str:
    """The table name of an ITM folder's trained policy: ``UQ-HRL`` for the full method (upper
    cross-trained, IMVE on, H from the ensemble), else ``UQ-HRL [...]`` naming what is off."""
    try:                                    # a damaged one: the policy's loader names it (uq_hrl_policy)
        config = read_json_object(itm_dir / "config.json", "run config")
    except (OSError, ValueError):
        return "UQ-HRL"
    off = []
    if not config.get("cross_train_upper", True):
        off.append("upper not cross-trained")
    if not config.get("use_imve", True):
        off.append("no IMVE")
    if config.get("fixed_h") is not None:
        off.append(f"H = {config['fixed_h']}")
    return "UQ-HRL" + (f" [{', '.join(off)}]" if off else "")


def _cmd_demo(args: argparse.Namespace) -> int:
    from agents.evaluation.evaluate import compare
    from agents.evaluation.scripted import DEFAULT_SCRIPTED, scripted_policy
    from agents.itm.run import train_itm
    from swarm_gym.scenario import resolve
    from swarm_gym.validation import check_int

    check_int("--n-instances", args.n_instances, minimum=0, maximum=MAX_INSTANCES)
    resolve(args.scenario)

    start = time.perf_counter()
    out = Path(args.out)
    itm_dir = out / "itm"
    if args.train:
        resume = (itm_dir / "state.json").exists()
        print(f"[1/3] quick ITM on {args.scenario} into {itm_dir}" + (" (resuming)" if resume else ""))
        run = train_itm(args.scenario, args.preset, seed=args.train_seed, out=itm_dir, resume=resume,
                        progress_bar=not args.no_progress, tensorboard_log=args.tensorboard_log)
        walls = run.state.wall_seconds
        print("      wall seconds per phase: " + ", ".join(f"{k} {v:.0f}" for k, v in walls.items()))
    policies: dict[str, Any] = {}
    if (itm_dir / "upper.zip").exists() or (itm_dir / "manifest.json").exists():   # a run, or a bundle
        policies[uq_hrl_name(itm_dir)] = uq_hrl_policy(itm_dir)
    for name in DEFAULT_SCRIPTED:
        policies[name] = scripted_policy(name)
    if args.n_instances > 0:
        print(f"[2/3] {args.n_instances} fixed {args.scenario} instances (seeds {DEMO_SEED}..): "
              + ", ".join(policies))
        table = compare(policies, args.scenario, n_instances=args.n_instances, seed=DEMO_SEED, out=out / "results")
        print(table.markdown(), end="")
        print(f"      wrote {out / 'results.md'} and {out / 'results.csv'}")
    trained = next((k for k in policies if k.startswith("UQ-HRL")), None)
    name = trained or "greedy_pursuit"
    label = f"{trained} (IMVEDQN + MADDPG)" if trained else "greedy pursuit"
    policy = uq_hrl_policy(itm_dir) if trained else scripted_policy(name)
    ep = run_demo_episode(out, policy, label, args.scenario, DEMO_SEED)
    print(f"[3/3] episode of {name} on instance 0: {ep['steps']} steps, outcome {ep['outcome']:+d}, "
          f"captured {ep['captures']}, arrived {ep['arrivals']}; wrote {ep['gif']} and {ep['png']}")
    curves = [p for p in (itm_dir / "upper_pretrain" / "learning_curve.png", itm_dir / "lower_pretrain" /
                          "learning_curve.png", itm_dir / "cross_curve.png", itm_dir / "h_over_time.png") if p.exists()]
    if curves:
        print("      learning curves: " + ", ".join(str(p) for p in curves))
    print(f"demo took {time.perf_counter() - start:.0f} s")
    return 0


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from swarm_gym.calibrate import run_from_args

    return run_from_args(args)


def build_parser(registry: Mapping[str, str] = SUBCOMMANDS) -> argparse.ArgumentParser:
    from swarm_gym.calibrate import add_arguments

    parser = OneLineParser(prog="swarm-hrl", description="UQ-HRL swarm confrontation: environments, "
                           "training and evaluation")
    parser.add_argument("--version", action="version", version=f"%(prog)s {package_version()}")
    parser.add_argument("--debug", action="store_true",
                        help="show the Python traceback of an error instead of its one-line message")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=SubcommandParser)
    demo = sub.add_parser("demo", help="quick ITM on V10, evaluation against the scripted policies, results table, "
                          "episode GIF and Fig. 6-style PNG")
    demo.add_argument("--out", default="results/demo", help="output folder (default results/demo)")
    demo.add_argument("--scenario", default=DEMO_SCENARIO, type=scenario_argument, help="scenario (default V10)")
    demo.add_argument("--preset", default="quick", help="ITM budget preset (default quick)")
    demo.add_argument("--train-seed", type=int, default=0, help="seed of the training run")
    demo.add_argument("--n-instances", type=int, default=100,
                      help=f"evaluation instances (default 100, at most {MAX_INSTANCES}; 0: none)")
    demo.add_argument("--no-train", dest="train", action="store_false",
                      help="evaluate the models already in OUT/itm, a run or a bundle (or only the scripted policies)")
    demo.add_argument("--no-progress", action="store_true", help="no progress bars")
    demo.add_argument("--tensorboard-log", default=None, metavar="DIR", help="TensorBoard root (default OUT/itm/tb)")
    demo.set_defaults(func=_cmd_demo)
    cal = sub.add_parser("calibrate", help="pursuer win rates of the scripted policies (python -m swarm_gym.calibrate)")
    add_arguments(cal)
    cal.set_defaults(func=_cmd_calibrate)
    register_subcommands(sub, registry)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)              # --version and --help end here, before torch is imported
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:                     # the scripted commands need no torch
        pass
    np.set_printoptions(precision=4, suppress=True)
    return run_parsed(parser, args, debug=args.debug)


def package_version() -> str:
    """The installed distribution's version (the source tree's when it is not installed)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("swarm-hrl")
    except PackageNotFoundError:
        from swarm_gym import __version__

        return __version__


if __name__ == "__main__":
    sys.exit(main())

"""The ``swarm-hrl`` command line.

Built-in subcommands:

- ``swarm-hrl demo --out DIR``: a greedy-pursuit episode on V10 (greedy allocation on eq. 43 every
  H steps, pure pursuit) written as an episode GIF and a trajectory figure in the style of the
  paper's Fig. 6, then the calibration table of the scripted policies for V10 .. V35.
- ``swarm-hrl calibrate``: the calibration table (same options as ``python -m swarm_gym.calibrate``).

Other modules add their own subcommands: each module of :data:`PLUGIN_MODULES` that exists is
imported and its ``add_cli(subparsers)`` called (a module that is not there is skipped; any other
error while importing it propagates). Subcommands set ``func`` with ``set_defaults``; an integer
it returns is the exit status.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

PLUGIN_MODULES = ["agents.maddpg.pretrain", "agents.pretrain_upper", "agents.itm", "agents.evaluate"]
DEMO_SCENARIO = "V10"
DEMO_SEED = 10_000


def _module_missing(exc: ModuleNotFoundError, name: str) -> bool:
    """Whether ``exc`` says that ``name`` itself (or a package above it) does not exist."""
    missing = exc.name or ""
    return missing == name or name.startswith(missing + ".")


def load_plugins(subparsers: Any, modules: Sequence[str] = PLUGIN_MODULES) -> list[str]:
    """Import each plugin module that exists and call its ``add_cli(subparsers)``.

    :return: the names of the modules that added subcommands.
    """
    loaded = []
    for name in modules:
        try:
            mod = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if _module_missing(exc, name):
                continue
            raise
        add_cli = getattr(mod, "add_cli", None)
        if add_cli is None:
            raise AttributeError(f"plugin module {name} has no add_cli(subparsers)")
        add_cli(subparsers)
        loaded.append(name)
    return loaded


# --------------------------------------------------------------------------------------------
def run_demo_episode(out: Path, scenario: str = DEMO_SCENARIO, seed: int = DEMO_SEED, frame_every: int = 2,
                     fps: float = 12.0, size: tuple[int, int] = (640, 360)) -> dict[str, Any]:
    """Play one greedy-pursuit episode and write ``episode.gif`` and ``trajectory.png`` into ``out``."""
    from swarm_gym import render
    from swarm_gym.engine import ONGOING, SwarmEngine
    from swarm_gym.policies import GreedyPursuit
    from swarm_gym.scenario import preset

    if frame_every < 1:
        raise ValueError(f"frame_every must be >= 1, got {frame_every}")
    cfg = preset(scenario)
    engine = SwarmEngine(cfg, n_worlds=1)
    engine.seed([seed])
    engine.reset()
    policy = GreedyPursuit()
    history = [render.snapshot(engine, 0, policy.allocate(engine))]
    frames = [render.render_frame(engine, 0, policy.allocation, size=size)]
    trail_len = 60
    while engine.outcome[0] == ONGOING:
        engine.step(policy(engine))
        history.append(render.snapshot(engine, 0, policy.allocation))
        if len(history) % frame_every == 0 or engine.outcome[0] != ONGOING:
            trails = render.trails_from_history(history, trail_len)
            frames.append(render.render_frame(engine, 0, policy.allocation, trails=trails, size=size))
    frames.extend([frames[-1]] * int(fps))                     # hold the last frame for a second
    out.mkdir(parents=True, exist_ok=True)
    gif = render.write_gif(frames, out / "episode.gif", fps=fps)
    title = (f"{cfg.name}, greedy allocation (eq. 43) + pure pursuit, seed {seed}: ")
    last = history[-1]
    n_j = cfg.n_evaders
    title += (f"{render._outcome_word(last['outcome'])} at step {int(last['t'])} (captured "
              f"{int(last['e_captured'].sum())}/{n_j}, arrived {int(last['e_arrived'].sum())}/{n_j})")
    png = render.trajectory_figure(history, out / "trajectory.png", panels=4, title=title)
    return {"gif": gif, "png": png, "steps": int(last["t"]), "outcome": int(last["outcome"]),
            "captures": int(last["e_captured"].sum()), "arrivals": int(last["e_arrived"].sum()),
            "frames": len(frames)}


def _cmd_demo(args: argparse.Namespace) -> int:
    from swarm_gym.calibrate import DEFAULT_SCENARIOS, band_violations, calibration_table, to_markdown, write_table

    start = time.perf_counter()
    out = Path(args.out)
    ep = run_demo_episode(out, args.scenario, args.seed)
    print(f"episode ({args.scenario}, seed {args.seed}): {ep['steps']} steps, outcome {ep['outcome']:+d}, "
          f"captured {ep['captures']}, arrived {ep['arrivals']}")
    print(f"wrote {ep['gif']} ({ep['frames']} frames) and {ep['png']}")
    if args.n_instances > 0:
        rows = calibration_table(DEFAULT_SCENARIOS, args.n_instances, n_obstacles=4)
        print(f"Calibration: pursuer win rates over {args.n_instances} fixed instances per scenario, 4 obstacles, "
              "paper's arena:")
        print(to_markdown(rows), end="")
        write_table(rows, out / "calibration.md")
        write_table(rows, out / "calibration.csv")
        print(f"wrote {out / 'calibration.md'} and {out / 'calibration.csv'}")
        for line in band_violations(rows):
            print(f"band: {line}")
    print(f"demo took {time.perf_counter() - start:.0f} s")
    return 0


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from swarm_gym.calibrate import run_from_args

    return run_from_args(args)


def build_parser(plugins: Sequence[str] = PLUGIN_MODULES) -> argparse.ArgumentParser:
    from swarm_gym.calibrate import add_arguments

    parser = argparse.ArgumentParser(prog="swarm-hrl", description="UQ-HRL swarm confrontation: environments, "
                                     "training and evaluation")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    demo = sub.add_parser("demo", help="scripted-policy episode (GIF + Fig. 6-style PNG) and the calibration table")
    demo.add_argument("--out", default="results/demo", help="output folder (default results/demo)")
    demo.add_argument("--scenario", default=DEMO_SCENARIO, help="scenario of the episode (default V10)")
    demo.add_argument("--seed", type=int, default=DEMO_SEED, help="seed of the episode")
    demo.add_argument("--n-instances", type=int, default=100,
                      help="calibration instances per scenario (0: skip the table)")
    demo.set_defaults(func=_cmd_demo)
    cal = sub.add_parser("calibrate", help="pursuer win rates of the scripted policies (python -m swarm_gym.calibrate)")
    add_arguments(cal)
    cal.set_defaults(func=_cmd_calibrate)
    load_plugins(sub, plugins)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:                     # the scripted commands need no torch
        pass
    np.set_printoptions(precision=4, suppress=True)
    args = build_parser().parse_args(argv)
    result = args.func(args)
    return result if isinstance(result, int) else 0


if __name__ == "__main__":
    sys.exit(main())

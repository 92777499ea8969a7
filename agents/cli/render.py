"""``swarm-hrl render [RUN_DIR] --scenario V10 --seed S --out episode.mp4``: one episode of a trained
run or of its bundle (``swarm-hrl export``), played as the run played it, or of greedy pursuit
without RUN_DIR, as an MP4 or a GIF, with its Fig. 6-style PNG beside it."""

from __future__ import annotations

import argparse
from pathlib import Path

from agents.cli.main import DEMO_SCENARIO, DEMO_SEED, episode_title, film_episode, uq_hrl_policy
from swarm_gym.scenario import scenario_argument

#: the files of a run folder that render needs
RUN_FILES = ("upper.zip", "lower.zip", "config.json")
FORMATS = (".mp4", ".gif")


def _cli(args: argparse.Namespace) -> int:
    from agents.evaluation import figures
    from swarm_gym.scenario import resolve

    out = Path(args.out)
    if out.suffix.lower() not in FORMATS:
        raise ValueError(f"--out must end in .mp4 or .gif, got {args.out!r}")
    resolve(args.scenario)
    if args.run_dir is not None:
        run = Path(args.run_dir)
        missing = [f for f in RUN_FILES if not (run / f).is_file()]
        if missing and not (run / "manifest.json").is_file():              # a bundle holds both layers too
            raise ValueError(f"RUN_DIR {str(run)!r} is not a run folder of swarm-hrl train (no "
                             f"{', '.join(missing)}) or a bundle of swarm-hrl export")
        policy, label = uq_hrl_policy(run), "UQ-HRL"
    else:
        policy, label = None, "greedy pursuit"
    frames, history, cfg = film_episode(policy, args.scenario, args.seed, args.frame_every, args.fps,
                                        progress=not args.no_progress)
    out.parent.mkdir(parents=True, exist_ok=True)
    write = figures.write_mp4 if out.suffix.lower() == ".mp4" else figures.write_gif
    video = write(frames, out, fps=args.fps)
    png = figures.trajectory_figure(history, out.with_suffix(".png"), panels=4,
                                    title=episode_title(cfg, label, args.seed, history[-1]))
    print(f"{label} on {cfg.name}, instance seed {args.seed}: {int(history[-1]['t'])} steps; wrote {video} "
          f"({len(frames)} frames at {args.fps:g} fps) and {png}")
    return 0


def add_cli(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("render", help="one episode as MP4 or GIF (and a Fig. 6-style PNG)")
    p.add_argument("run_dir", nargs="?", default=None, metavar="RUN_DIR",
                   help="folder of a finished swarm-hrl train run, or its bundle (swarm-hrl export); default: "
                        "greedy pursuit, no model")
    p.add_argument("--scenario", default=DEMO_SCENARIO, type=scenario_argument,
                   help=f"scenario (default {DEMO_SCENARIO})")
    p.add_argument("--seed", type=int, default=DEMO_SEED, help=f"instance seed (default {DEMO_SEED})")
    p.add_argument("--out", default="episode.mp4", help="episode.mp4 or episode.gif (default episode.mp4)")
    p.add_argument("--fps", type=float, default=12.0, help="frames per second of the video (default 12)")
    p.add_argument("--frame-every", type=int, default=2, help="a frame every this many steps (default 2)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cli)

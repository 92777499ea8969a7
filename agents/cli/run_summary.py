"""What ``swarm-hrl train`` prints when it ends: where the models are, how to bundle them, the wall
time of each phase, and (for a finished run) the win rate on a few fixed instances."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from agents.common.cli import one_line
from swarm_gym.constants import EVAL_SEED

if TYPE_CHECKING:
    from agents.itm.run import ITMRun

#: the instances of the closing W.R. (``swarm-hrl train --eval-instances``; a few seconds on V10)
SUMMARY_INSTANCES = 20


def seconds_text(seconds: float) -> str:
    """``42 s``, ``12 min 05 s``, ``3 h 07 min``."""
    s = int(round(seconds))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {s % 3600 // 60:02d} min"


def wall_time_text(walls: dict[str, float]) -> str:
    """The phases' wall times: the two pre-trainings (at once, in two processes, where ``pretrain``
    holds the time of both), cross-training, and their sum."""
    parts, total = [], 0.0
    if "pretrain" in walls:
        at_once = " and ".join(f"{k} {seconds_text(walls[k])}" for k in ("upper", "lower") if k in walls)
        parts.append(f"pre-training {seconds_text(walls['pretrain'])}" + (f" ({at_once}, at once)" if at_once else ""))
        total += walls["pretrain"]
    else:
        for key in ("upper", "lower"):
            if key in walls:
                parts.append(f"{key} pre-training {seconds_text(walls[key])}")
                total += walls[key]
    if "cross" in walls:
        parts.append(f"cross-training {seconds_text(walls['cross'])}")
        total += walls["cross"]
    return ", ".join(parts) + f"; {seconds_text(total)} in all" if parts else "none yet"


def win_rate_line(run_dir: Path, scenario: Any, n_instances: int) -> str:
    """W.R. with its 95 % interval of the run's trained policy (as ``swarm-hrl eval`` plays it) on
    ``n_instances`` fixed instances from :data:`EVAL_SEED`."""
    from agents.evaluation.evaluate import evaluate
    from agents.evaluation.trained import trained_policy

    res = evaluate(trained_policy(run_dir), scenario, n_instances, EVAL_SEED)
    lo, hi = res.win_rate_ci
    return (f"W.R. on {n_instances} {res.scenario} instances (seeds {EVAL_SEED}..{EVAL_SEED + n_instances - 1}): "
            f"{res.win_rate:.1f}% [{lo:.1f}, {hi:.1f}] (more: swarm-hrl eval; --eval-instances 0 skips this)")


def summary(run: ITMRun, eval_instances: int = SUMMARY_INSTANCES) -> list[str]:
    """The closing lines of ``swarm-hrl train`` for ``run`` (finished, budgeted or interrupted)."""
    from swarm_gym.scenario import resolve

    out, cfg, state = run.out, run.config, run.state
    scenario = resolve(cfg.scenario, **cfg.overrides)
    episodes = f"{state.cross_episodes} of {cfg.e_c} cross-training episodes"
    lines = []
    if state.phase == "done":
        lines.append(f"trained {out} ({scenario.name}, seed {run.seed}): {episodes}")
        lines.append(f"  models: {out / 'upper.zip'} and {out / 'lower.zip'}; a bundle for SwarmCommander and ONNX: "
                     f"swarm-hrl export {out} --out {out.with_name(out.name + '-bundle')}")
    elif state.phase == "cross":
        layers = [p for p in (out / f"{k}_pretrain" / "model.zip" for k in ("upper", "lower")) if p.is_file()]
        lines.append(f"stopped {out} ({scenario.name}, seed {run.seed}) at {episodes}; the same command with "
                     "--resume continues it")
        if layers:
            lines.append("  pre-trained layers: " + " and ".join(str(p) for p in layers))
    else:
        lines.append(f"stopped {out} in its pre-training; the same command with --resume runs it again")
    lines.append(f"  wall time: {wall_time_text(state.wall_seconds)}")
    if state.phase == "done" and eval_instances > 0:
        try:
            lines.append("  " + win_rate_line(out, scenario, eval_instances))
        except (ValueError, OSError) as exc:       # the run is trained all the same: say why, exit 0
            lines.append(f"  W.R.: not measured ({one_line(str(exc))})")
    lines.append(f"  run state: {run.state_path}")
    return lines

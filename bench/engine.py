"""Engine throughput beside its peers: env-steps/s and agent-steps/s, ratios measured in one run.

Our :class:`swarm_gym.engine.SwarmEngine` (every available step backend, plus the step as first
written, ``bench/reference/engine.py``, as "before") against PettingZoo MPE ``simple_tag``
(package ``mpe2``) and VMAS ``simple_tag`` on CPU, at matching sizes: N pursuers vs N evaders
(MPE/VMAS: N adversaries vs N good agents) and 4 obstacles (landmarks), for V10, V20 and V35 at
B = 1, 64 and 256 worlds. MPE has no batching: it is timed at B = 1 only (B worlds stepped one
after another give the same env-steps/s). Peers that are not installed are reported as such.

Only the step is timed: the pursuers' policy (zero velocity, or each pursuer chasing its
nearest active evader in a straight line at v_max) and the resets of finished worlds run
outside the timed region; peers get zero actions. agent-steps/s counts pursuers and evaders.

Usage::

    python -m bench.engine            # full run, writes results/bench/engine.md
    python -m bench.engine --quick    # short run (a few seconds per row)
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from bench._common import (
    environment_lines,
    fmt_rate,
    fmt_ratio,
    markdown_table,
    set_threads,
    time_interleaved,
    write_result,
)
from bench.reference.engine import ReferenceEngine
from swarm_gym.engine import SwarmEngine, resolve_backend
from swarm_gym.scenario import ScenarioConfig, preset

# the engine's reference figures (another day, another load): the numba prototype at
# V10 B=256, and the peers it was measured beside; the peers measured in this run rescale it
NUMBA_REFERENCE_B256_V10 = 480_000.0
QUOTED_MPE_V10, QUOTED_VMAS_V10_B256 = 90.0, 2_000.0
MPE_TARGET, VMAS_TARGET = 30.0, 100.0  # V10: B=1 vs MPE, B=256 vs VMAS-CPU at 256 envs
MPE, VMAS = "MPE simple_tag (mpe2)", "VMAS simple_tag (CPU)"


@dataclass
class Row:
    scenario: str
    n_agents: int
    batch: int
    impl: str
    env_steps: float | None      # env-steps/s (None: not measured)
    note: str = ""

    @property
    def agent_steps(self) -> float | None:
        return None if self.env_steps is None else self.env_steps * self.n_agents

    @property
    def us_per_world_step(self) -> float | None:
        return None if not self.env_steps else 1e6 / self.env_steps


# ---------------------------------------------------------------------------------------------
def chase_policy(eng: SwarmEngine) -> np.ndarray:
    """Each pursuer heads for its nearest active evader at v_max, (B, I, 2)."""
    dx = eng.e_pos[:, None, :, 0] - eng.p_pos[:, :, None, 0]
    dy = eng.e_pos[:, None, :, 1] - eng.p_pos[:, :, None, 1]
    d2 = np.where(eng.e_active[:, None, :], dx * dx + dy * dy, np.inf)
    j = np.argmin(d2, axis=2)[..., None]
    vx, vy = np.take_along_axis(dx, j, axis=2)[..., 0], np.take_along_axis(dy, j, axis=2)[..., 0]
    norm = np.maximum(np.sqrt(vx * vx + vy * vy), 1e-9)
    has = np.isfinite(np.take_along_axis(d2, j, axis=2)[..., 0])
    scale = np.where(has, eng.p_vmax / norm, 0.0)
    return np.stack([vx * scale, vy * scale], axis=-1)


def zero_policy(eng: SwarmEngine) -> np.ndarray:
    return np.zeros((eng.n_worlds, eng.n_pursuers, 2))


POLICIES: dict[str, Callable[[SwarmEngine], np.ndarray]] = {"chase": chase_policy, "zero": zero_policy}


def make_engine(impl: str, cfg: ScenarioConfig, batch: int, seed: int) -> SwarmEngine:
    """``reference``: the step as first written; ``numba-parallel``: the compiled step with the
    worlds spread over numba's threads (the engine's "numba reference"); else a
    :class:`SwarmEngine` backend."""
    if impl == "reference":
        return ReferenceEngine(cfg, n_worlds=batch, seed=seed)
    if impl == "numba-parallel":
        from swarm_gym import _engine_numba

        eng = SwarmEngine(cfg, n_worlds=batch, seed=seed, backend="numba")
        eng._kernel = _engine_numba.step_worlds_parallel
        return eng
    return SwarmEngine(cfg, n_worlds=batch, seed=seed, backend=impl)


Case = tuple[Callable[[], object], bool]   # (call, returns its own timed seconds)


def case_ours(impl: str, cfg: ScenarioConfig, batch: int, policy: str, seed: int = 0) -> Case:
    """One ``SwarmEngine.step`` per call; the policy and the resets of finished worlds are untimed."""
    eng = make_engine(impl, cfg, batch, seed)
    eng.reset()
    act = POLICIES[policy]

    def call() -> float:
        v = act(eng)
        t0 = time.perf_counter()
        eng.step(v)
        dt = time.perf_counter() - t0
        done = np.flatnonzero(eng.outcome != 0)
        if done.size:
            eng.reset(done)
        return dt

    return call, True


def case_mpe(n: int, n_obstacles: int) -> Case:
    """PettingZoo MPE simple_tag (parallel API, continuous zero actions), one env step per call."""
    import importlib

    try:                                   # mpe2 1.2 renamed the env's version
        simple_tag = importlib.import_module("mpe2.simple_tag_v4")
    except ImportError:
        simple_tag = importlib.import_module("mpe2.simple_tag_v3")
    env = simple_tag.parallel_env(num_good=n, num_adversaries=n, num_obstacles=n_obstacles,
                                     max_cycles=10**9, continuous_actions=True)
    env.reset(seed=0)
    actions = {a: np.zeros(env.action_space(a).shape, dtype=np.float32) for a in env.agents}
    return (lambda: env.step(actions)), False


def case_vmas(n: int, n_obstacles: int, batch: int) -> Case:
    """VMAS simple_tag on CPU with ``batch`` vectorized envs (zero actions, no autograd)."""
    import torch
    import vmas

    env = vmas.make_env("simple_tag", num_envs=batch, device="cpu", continuous_actions=True, seed=0,
                        num_good_agents=n, num_adversaries=n, num_landmarks=n_obstacles)
    actions = [torch.zeros(batch, env.get_agent_action_size(a)) for a in env.agents]

    def call() -> None:
        with torch.no_grad():
            env.step(actions)

    return call, False


def peer_status() -> dict[str, str]:
    out = {}
    for name, mod in (("MPE simple_tag", "mpe2"), ("VMAS simple_tag", "vmas")):
        try:
            m = __import__(mod)
            out[name] = f"{mod} {getattr(m, '__version__', '?')}"
        except ImportError:
            out[name] = "not installed"
    return out


# ---------------------------------------------------------------------------------------------
def numba_threads() -> str:
    try:
        import numba
    except ImportError:
        return "?"
    return str(numba.get_num_threads())


def growth_exponent(t_small: float | None, t_big: float | None, n_small: int, n_big: int) -> float | None:
    """k in cost ~ N^k from two per-env-step times."""
    if not t_small or not t_big:
        return None
    return math.log(t_big / t_small) / math.log(n_big / n_small)


def run(args: argparse.Namespace) -> str:
    set_threads(args.threads)
    impls = ["numba", "numpy", "reference"] if resolve_backend("auto") == "numba" else ["numpy", "reference"]
    if "numba" in impls and not args.quick:
        impls.insert(1, "numba-parallel")
    if args.impls:
        impls = [s for s in args.impls.split(",") if s]
    peers = peer_status()
    lines = environment_lines("Engine throughput vs PettingZoo MPE and VMAS (simple_tag)")
    lines += [f"- pursuer policy: {args.policy}; obstacles: {args.obstacles}; timing: median of {args.repeats} "
              f"batches of >= {args.min_time} s each, taken round-robin over all rows",
              f"- engine implementations: {', '.join(impls)} (`reference`: the step as first written; "
              "`numba-parallel`: the compiled step spread over numba's threads, the engine's numba reference)"]
    lines += [f"- {k}: {v}" for k, v in peers.items()]
    print("\n".join(lines), flush=True)

    cases: dict[tuple[str, int, str], Case] = {}
    n_agents: dict[str, int] = {}
    have_vmas = "not installed" not in peers["VMAS simple_tag"] and not args.no_peers
    have_mpe = "not installed" not in peers["MPE simple_tag"] and not args.no_peers
    for name in args.scenarios:
        cfg = preset(name, n_obstacles=args.obstacles)
        n_agents[name] = cfg.n_pursuers + cfg.n_evaders
        if cfg.n_pursuers != cfg.n_evaders:
            raise ValueError(f"scenario {name} has unequal teams; the peers need N vs N")
        for batch in args.batches:
            for impl in impls:
                if impl == "reference" and batch > 64 and name != "V10" and args.quick:
                    continue                      # the old step is slow; V10 B=256 keeps the before/after
                if impl == "numba-parallel" and batch == 1:
                    continue
                cases[(name, batch, f"ours ({impl})")] = case_ours(impl, cfg, batch, args.policy)
            if have_vmas:
                cases[(name, batch, VMAS)] = case_vmas(cfg.n_pursuers, args.obstacles, batch)
        if have_mpe and 1 in args.batches:
            cases[(name, 1, MPE)] = case_mpe(cfg.n_pursuers, args.obstacles)

    def progress(key: tuple[str, int, str], r: int) -> None:
        if r == 0:
            print(f"  round 1: {key[0]} B={key[1]:<4d} {key[2]}", flush=True)

    timings = time_interleaved(cases, min_time=args.min_time, repeats=args.repeats, warmup=3, progress=progress)
    rows: list[Row] = []
    mpe: dict[str, float | None] = {}
    vmas_rate: dict[tuple[str, int], float | None] = {}
    for name in args.scenarios:
        for batch in args.batches:
            for key in [k for k in cases if k[0] == name and k[1] == batch]:
                rate = batch / timings[key].median
                rows.append(Row(name, n_agents[name], batch, key[2], rate))
                if key[2] == VMAS:
                    vmas_rate[(name, batch)] = rate
                if key[2] == MPE:
                    mpe[name] = rate
            if not have_vmas:
                rows.append(Row(name, n_agents[name], batch, VMAS, None, peers["VMAS simple_tag"]))
            if batch == 1 and not have_mpe:
                rows.append(Row(name, n_agents[name], 1, MPE, None, peers["MPE simple_tag"]))

    # --- the throughput table with ratios against the peers of the same scenario
    table = []
    for r in rows:
        vs_mpe = r.env_steps / mpe[r.scenario] if r.env_steps and mpe.get(r.scenario) else None
        v = vmas_rate.get((r.scenario, r.batch))
        vs_vmas = r.env_steps / v if r.env_steps and v else None
        table.append([r.scenario, r.batch, r.impl, fmt_rate(r.env_steps) if r.env_steps else (r.note or "-"),
                      fmt_rate(r.agent_steps), "-" if r.us_per_world_step is None else f"{r.us_per_world_step:,.1f}",
                      fmt_ratio(vs_mpe), fmt_ratio(vs_vmas)])
    out = lines + ["", "## Throughput", "",
                   "us/world-step = 1e6 / env-steps/s. Ratios are against MPE at B = 1 (it has no batching) and "
                   "VMAS at the same B, both measured in this run.", "",
                   markdown_table(["scenario", "B", "implementation", "env-steps/s", "agent-steps/s",
                                   "us/world-step", "vs MPE", "vs VMAS"], table)]

    # --- how the cost per world-step grows with N
    by = {(r.scenario, r.batch, r.impl): r.us_per_world_step for r in rows}
    names = [s for s in args.scenarios]
    sizes = {s: preset(s).n_pursuers for s in names}
    growth = []
    for impl in sorted({r.impl for r in rows}):
        for batch in args.batches:
            ts = [by.get((s, batch, impl)) for s in names]
            if all(t is None for t in ts):
                continue
            k = growth_exponent(ts[0], ts[-1], sizes[names[0]], sizes[names[-1]]) if len(names) > 1 else None
            growth.append([impl, batch] + ["-" if t is None else f"{t:,.1f}" for t in ts]
                          + ["-" if k is None else f"{k:.2f}"])
    out += ["", "## Cost growth with N", "",
            f"us per world-step at each size; k fits cost ~ N^k between {names[0]} and {names[-1]} "
            "(all-pairs work is k = 2).", "",
            markdown_table(["implementation", "B"] + names + ["k"], growth)]

    # --- the engine's speed targets (V10)
    best = "numba" if "numba" in impls else impls[0]
    ours1 = by.get(("V10", 1, f"ours ({best})"))
    ours256 = by.get(("V10", 256, f"ours ({best})"))
    targets = []
    if ours1 is not None:
        m = mpe.get("V10")
        r = (1e6 / ours1) / m if m else None
        targets.append([f"V10 B=1: ours ({best}) vs MPE", f">= {MPE_TARGET:.0f}x", fmt_ratio(r),
                        "-" if r is None else ("met" if r >= MPE_TARGET else "NOT met")])
        targets.append([f"V10 B=1: ours ({best}) us/step", "<= 50 us", f"{ours1:,.1f} us",
                        "met" if ours1 <= 50 else "NOT met"])
    if ours256 is not None:
        v = vmas_rate.get(("V10", 256))
        r = (1e6 / ours256) / v if v else None
        targets.append([f"V10 B=256: ours ({best}) vs VMAS B=256", f">= {VMAS_TARGET:.0f}x", fmt_ratio(r),
                        "-" if r is None else ("met" if r >= VMAS_TARGET else "NOT met")])
        par = by.get(("V10", 256, "ours (numba-parallel)"))
        if par:
            r = par / ours256
            targets.append([f"V10 B=256: ours ({best}) vs numba reference (numba-parallel, {numba_threads()} "
                            "threads, this run)", ">= 0.5x", fmt_ratio(r), "met" if r >= 0.5 else "NOT met"])
        r = (1e6 / ours256) / NUMBA_REFERENCE_B256_V10
        targets.append([f"V10 B=256: ours ({best}) vs the numba prototype's figure "
                        f"({NUMBA_REFERENCE_B256_V10:,.0f}/s, measured under another load), as is", ">= 0.5x",
                        f"{r:.2f}x", "met" if r >= 0.5 else "NOT met"])
        for peer, here, quoted in (("MPE B=1", mpe.get("V10"), QUOTED_MPE_V10),
                                   ("VMAS B=256", v, QUOTED_VMAS_V10_B256)):
            if here:
                scaled = NUMBA_REFERENCE_B256_V10 * here / quoted
                r = (1e6 / ours256) / scaled
                targets.append([f"V10 B=256: ours ({best}) vs the numba prototype's figure rescaled by {peer} "
                                f"({quoted:,.0f}/s quoted, {fmt_rate(here)}/s here: {fmt_rate(scaled)}/s)",
                                ">= 0.5x", f"{r:.2f}x", "met" if r >= 0.5 else "NOT met"])
        ref = by.get(("V10", 256, "ours (reference)"))
        if ref:
            targets.append([f"V10 B=256: ours ({best}) vs reference numpy step (before)", "-",
                            fmt_ratio(ref / ours256), "-"])
    ref1 = by.get(("V10", 1, "ours (reference)"))
    if ref1 and ours1:
        targets.append([f"V10 B=1: ours ({best}) vs reference numpy step (before)", "-", fmt_ratio(ref1 / ours1), "-"])
    out += ["", "## Targets (V10)", "", markdown_table(["check", "target", "measured", "status"], targets), ""]
    return "\n".join(out)


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="short run: 0.2 s per batch, 3 batches")
    p.add_argument("--scenarios", default="V10,V20,V35", help="comma-separated presets (N vs N)")
    p.add_argument("--batches", default="1,64,256", help="comma-separated numbers of worlds B")
    p.add_argument("--obstacles", type=int, default=4)
    p.add_argument("--policy", choices=sorted(POLICIES), default="chase")
    p.add_argument("--impls", default="", help="engine backends to time (default: all available + reference)")
    p.add_argument("--min-time", type=float, default=None, help="seconds per timing batch")
    p.add_argument("--repeats", type=int, default=None, help="timing batches (the median is reported)")
    p.add_argument("--threads", type=int, default=1, help="torch threads (the project's default is 1)")
    p.add_argument("--no-peers", action="store_true", help="skip MPE and VMAS")
    p.add_argument("--out", default=None, help="markdown output (default results/bench/engine.md)")
    args = p.parse_args(argv)
    args.scenarios = [s for s in args.scenarios.split(",") if s]
    try:
        args.batches = [int(b) for b in args.batches.split(",") if b]
    except ValueError as exc:
        raise ValueError(f"--batches must be comma-separated integers, got {args.batches!r}") from exc
    if not args.batches or min(args.batches) < 1:
        raise ValueError(f"--batches must be positive integers, got {args.batches!r}")
    args.min_time = args.min_time or (0.2 if args.quick else 1.0)
    args.repeats = args.repeats or (3 if args.quick else 5)
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse(argv)
    text = run(args)
    print(text[text.index("## Throughput"):])
    path = write_result("engine", text + "\n", args.out)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Env-level throughput beside the peers' env steps: an env step against an env step, one run.

Rows (zero actions; V10, V20 and V35, 4 obstacles):

- ``gym.make("SwarmPath-v0")``, one world, through Gymnasium's wrappers, against PettingZoo MPE
  ``simple_tag`` (``mpe2``, parallel API, N adversaries vs N good agents, 4 landmarks);
- ``SwarmPathVecEnv(B)`` for B = 64 and 256 (one ``VecEnv.step`` with SB3's auto-reset) against
  VMAS ``simple_tag`` on CPU with B vectorized envs;
- ``gym.make("SwarmAlloc-v0")`` (one allocation decision): no peer, rates only;
- ``SwarmHRLVecEnv(64)`` and ``(256)`` (one upper decision in each world; a round's last decision
  runs H lower steps) against ``gym.make("SwarmHRL-v0")`` with the same lower policy, a torch MLP
  of the MADDPG actor's shape (16-64-64-2, random weights; ``--lower lead`` for lead pursuit):
  upper decisions per second.

A world-step is one env step of one world, so a VecEnv of B worlds makes B world-steps per call.
Every case is timed round-robin with the others (``_common.time_interleaved``), so the ratios
compare like with like under the same machine load. Single-world envs are reset outside the timed
region when an episode ends; the VecEnv's auto-reset is inside it (it is part of its step).
The engine-only breakdown is ``bench/engine.py``.

    python -m bench.envs [--quick] [--sizes 10 20 35]      # writes results/bench/envs.md
"""

from __future__ import annotations

import argparse
import sys
import time

import gymnasium as gym
import numpy as np

import swarm_gym  # noqa: F401  (registers the envs)
from bench._common import (
    environment_lines,
    fmt_rate,
    fmt_ratio,
    markdown_table,
    set_threads,
    time_interleaved,
    write_result,
)
from bench.engine import case_mpe, case_vmas, peer_status
from swarm_gym.envs import SwarmHRLVecEnv, SwarmPathVecEnv
from swarm_gym.policies import LeadPursuit

MPE_TARGET, VMAS_TARGET = 100.0, 100.0          # the env step's targets at V10 (B = 1 vs MPE, 256 vs VMAS)
HRL_TARGET, HRL_BATCHES = 20.0, (64, 256)       # SwarmHRLVecEnv(64) vs SwarmHRL-v0, upper decisions/s


def case_gym(env_id: str, scenario: str, **kwargs: object):
    """One ``env.step`` per call (zero action, the first unmasked evader for the upper envs); the
    reset at an episode's end runs outside the timed region."""
    env = gym.make(env_id, scenario=scenario, **kwargs)
    obs, _ = env.reset(seed=0)
    state = {"obs": obs}
    box = isinstance(env.action_space, gym.spaces.Box)
    zero = np.zeros(env.action_space.shape, dtype=np.float32) if box else None

    def call() -> float:
        action = zero if box else int(np.flatnonzero(state["obs"]["action_mask"])[0])
        t0 = time.perf_counter()
        obs, _, terminated, truncated, _ = env.step(action)
        dt = time.perf_counter() - t0
        state["obs"] = env.reset()[0] if (terminated or truncated) else obs
        return dt

    return call, True


def case_vec(scenario: str, batch: int):
    venv = SwarmPathVecEnv(n_envs=batch, scenario=scenario, seed=0)
    venv.reset()
    zero = np.zeros((batch, *venv.action_space.shape), dtype=np.float32)
    return (lambda: venv.step(zero)), False


def lower_policy(kind: str):
    """The lower policy of the options rows: lead pursuit, or an MLP of the MADDPG actor's shape."""
    if kind == "lead":
        return LeadPursuit()
    import torch

    torch.manual_seed(0)
    net = torch.nn.Sequential(torch.nn.Linear(16, 64), torch.nn.ReLU(), torch.nn.Linear(64, 64), torch.nn.ReLU(),
                              torch.nn.Linear(64, 2), torch.nn.Tanh())

    def act(obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return net(torch.as_tensor(obs, dtype=torch.float32)).numpy()

    return act


def case_hrl_vec(scenario: str, batch: int, lower: str):
    """One ``SwarmHRLVecEnv.step`` per call: each world allocates its pursuer to the first evader
    in play (the same choice as the single-env case)."""
    venv = SwarmHRLVecEnv(batch, scenario=scenario, lower_policy=lower_policy(lower), seed=0)
    state = {"obs": venv.reset()}

    def call() -> None:
        state["obs"] = venv.step(np.argmax(state["obs"]["action_mask"], axis=1))[0]

    return call, False


def run(args: argparse.Namespace) -> str:
    set_threads(1)
    peers = peer_status()
    have_mpe = "not installed" not in peers["MPE simple_tag"] and not args.no_peers
    have_vmas = "not installed" not in peers["VMAS simple_tag"] and not args.no_peers
    cases, meta = {}, {}
    for n in args.sizes:
        v = f"V{n}"
        cases[(v, "path1")] = case_gym("SwarmPath-v0", v)
        meta[(v, "path1")] = ("`gym.make(\"SwarmPath-v0\")`", 1, "mpe" if have_mpe else None)
        if have_mpe:
            cases[(v, "mpe")] = case_mpe(n, 4)
        for b in args.batches:
            cases[(v, f"vec{b}")] = case_vec(v, b)
            meta[(v, f"vec{b}")] = (f"`SwarmPathVecEnv({b})`", b, f"vmas{b}" if have_vmas else None)
            if have_vmas:
                cases[(v, f"vmas{b}")] = case_vmas(n, 4, b)
        cases[(v, "alloc")] = case_gym("SwarmAlloc-v0", v)
        meta[(v, "alloc")] = ("`gym.make(\"SwarmAlloc-v0\")` (decisions)", 1, None)
        cases[(v, "hrl")] = case_gym("SwarmHRL-v0", v, lower_policy=lower_policy(args.lower))
        meta[(v, "hrl")] = ("`gym.make(\"SwarmHRL-v0\")` (upper decisions)", 1, None)
        for b in HRL_BATCHES:
            cases[(v, f"hrlvec{b}")] = case_hrl_vec(v, b, args.lower)
            meta[(v, f"hrlvec{b}")] = (f"`SwarmHRLVecEnv({b})` (upper decisions)", b, "hrl")
    start = time.perf_counter()
    def progress(key: object, r: int) -> None:
        if args.verbose:
            print(f"  round {r + 1}: {key}", flush=True)

    timing = time_interleaved(cases, min_time=args.min_time, repeats=args.repeats, progress=progress)
    peer_name = {"mpe": "MPE simple_tag (mpe2), 1 env", "hrl": f"`gym.make(\"SwarmHRL-v0\")`, same {args.lower} policy"}
    peer_name |= {f"vmas{b}": f"VMAS simple_tag (CPU), {b} envs" for b in args.batches}
    rows, summary = [], []
    for (v, kind), (label, batch, peer) in meta.items():
        t = timing[(v, kind)]
        rate = batch / t.median
        cells = [v, label, fmt_rate(rate), f"{t.median / batch * 1e6:.2f}"]
        if peer is not None:
            p = timing[(v, peer)]
            peer_rate = (int(peer[4:]) if peer.startswith("vmas") else 1) / p.median
            ratio = rate / peer_rate
            cells += [peer_name[peer], fmt_rate(peer_rate), fmt_ratio(ratio)]
            if v == "V10" and kind in ("path1", "vec256", "hrlvec64"):
                target = {"path1": MPE_TARGET, "vec256": VMAS_TARGET, "hrlvec64": HRL_TARGET}[kind]
                summary.append(f"- {label} at V10: {ratio:.1f}x {peer_name[peer]} (target {target:.0f}x: "
                               f"{'met' if ratio >= target else 'missed'})")
        else:
            cells += ["-", "-", "-"]
        rows.append(cells)
    lines = environment_lines("Env-level throughput against the peers' env steps")
    lines += ["", f"({time.perf_counter() - start:.0f} s; world-steps/s = env-steps/s x worlds per step; "
              "median of interleaved rounds)", ""]
    lines.append(markdown_table(["scenario", "ours", "world-steps/s", "us / world-step", "peer", "peer world-steps/s",
                                 "ratio"], rows))
    lines += ["", "Rows marked (decisions) count upper decisions per world as its steps."]
    lines += ["", *summary, ""]
    return "\n".join(lines)


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true", help="short batches (about a minute in all)")
    p.add_argument("--sizes", type=int, nargs="+", default=[10, 20, 35])
    p.add_argument("--batches", type=int, nargs="+", default=[64, 256])
    p.add_argument("--no-peers", action="store_true")
    p.add_argument("--lower", choices=["mlp", "lead"], default="mlp", help="lower policy of the options rows")
    p.add_argument("--verbose", action="store_true")
    p.add_argument("--out", default=None, help="result file (default results/bench/envs.md)")
    args = p.parse_args(argv)
    args.min_time, args.repeats = (0.2, 3) if args.quick else (0.5, 5)
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse(argv)
    text = run(args)
    print(text)
    print(f"wrote {write_result('envs', text, args.out)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

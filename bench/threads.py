"""Training time at torch's default thread count against one thread: IMVEDQN, SB3's DQN and MADDPG.

Every case builds a fresh model (seed 0, not timed) and times ``learn(N)`` with torch's intra-op
thread count set, before the call, to each of: one thread, torch's default in this process (one
per core, or ``OMP_NUM_THREADS``), and the ``--threads`` counts (more threads than cores emulate a
loaded or oversubscribed machine). The cases run in turn within each round, so a change of the
machine's load falls on all of them alike; the median of the rounds is reported, and each case's
ratio to its own one-thread time.

- IMVEDQN before: the Q-network that concatenated the pooled context to every candidate row
  (``bench/reference/concat_qnet.py``) and ``n_threads=None`` (torch's setting left alone).
- IMVEDQN, ``n_threads=None``: today's network (the context term computed once per world), the
  thread count as set.
- IMVEDQN, defaults: ``n_threads=1``, which ``learn`` applies whatever the caller set: what a
  user of the library gets.
- SB3 ``DQN("MultiInputPolicy")`` on the same env with IMVEDQN's update schedule (batch 120,
  ``learning_starts`` 200, one update per step), so the two differ in the network only.
- MADDPG on ``SwarmPathVecEnv(4)``, batch 256, with ``n_threads=None`` and with its default.

Below the table: the aten ops of one update of IMVEDQN and of the DQN, and how many act on more
than ATen's grain of 32,768 elements (the only ones that run on more than one thread); one update
of each IMVEDQN network at one thread, timed in turn; and ``OMP_WAIT_POLICY`` (run the bench with
``OMP_WAIT_POLICY=passive`` to see what libgomp's busy-waiting costs).

Usage: ``python -m bench.threads [--steps 300] [--threads 4 8] [--repeats 1] [--maddpg-steps 512]``
(writes ``results/bench/threads.md``)
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import time
from collections.abc import Callable

import gymnasium as gym
import torch as th
from stable_baselines3 import DQN
from stable_baselines3.common.base_class import BaseAlgorithm

import swarm_gym  # noqa: F401  (registers SwarmAlloc-v0)
from agents.lower import MADDPG
from agents.upper import IMVEDQN
from bench._common import environment_lines, fmt_ratio, markdown_table, time_interleaved, write_result
from bench.reference.concat_qnet import ConcatQPolicy
from swarm_gym.envs.path import SwarmPathVecEnv

GRAIN = 32_768  # at::internal::GRAIN_SIZE: an element-wise op on fewer elements runs on one thread
UPPER = dict(learning_starts=200, batch_size=120, train_freq=1, gradient_steps=1, seed=0)
BEFORE, AFTER, DEFAULTS = "IMVEDQN before (concatenated context, n_threads=None)", \
    "IMVEDQN, n_threads=None", "IMVEDQN, defaults (n_threads=1)"
DQN_CASE = "SB3 DQN (MultiInputPolicy), same updates"


def cases(steps: int, maddpg_steps: int) -> dict[str, tuple[Callable[[], BaseAlgorithm], int]]:
    """name -> (model builder, learn budget)."""
    alloc = lambda: gym.make("SwarmAlloc-v0", scenario="V10")  # noqa: E731
    out: dict[str, tuple[Callable[[], BaseAlgorithm], int]] = {
        BEFORE: (lambda: IMVEDQN(ConcatQPolicy, alloc(), n_threads=None, **UPPER), steps),
        AFTER: (lambda: IMVEDQN("SwarmQPolicy", alloc(), n_threads=None, **UPPER), steps),
        DEFAULTS: (lambda: IMVEDQN("SwarmQPolicy", alloc(), **UPPER), steps),
        DQN_CASE: (lambda: DQN("MultiInputPolicy", alloc(), **UPPER), steps),
    }
    if maddpg_steps > 0:
        path = lambda: SwarmPathVecEnv(4, scenario="V10", seed=0)  # noqa: E731
        kw = dict(batch_size=256, learning_starts=256, buffer_size=4 * maddpg_steps, seed=0)
        out["MADDPG, n_threads=None"] = (lambda: MADDPG("MlpPolicy", path(), n_threads=None, **kw), maddpg_steps)
        out["MADDPG, defaults (n_threads=1)"] = (lambda: MADDPG("MlpPolicy", path(), **kw), maddpg_steps)
    return out


def warm_up(todo: dict[str, tuple[Callable[[], BaseAlgorithm], int]]) -> None:
    """One short untimed run of every case at one thread (imports, compiled kernels, allocator)."""
    th.set_num_threads(1)
    for build, _ in todo.values():
        model = build()
        model.learn(model.learning_starts + 20)


def op_census(build: Callable[[], BaseAlgorithm], updates: int = 10) -> tuple[float, float]:
    """(top-level aten ops, those with an operand above ATen's grain of 32,768 elements) per
    update of ``build()``'s ``train``, after a short ``learn``; only the latter can go parallel."""
    from torch.profiler import ProfilerActivity, profile

    model = build()
    model.learn(model.learning_starts + 20)
    th.set_num_threads(1)
    with profile(activities=[ProfilerActivity.CPU], record_shapes=True) as prof:
        model.train(gradient_steps=updates, batch_size=model.batch_size)
    total = big = 0
    for e in prof.events():
        if not e.name.startswith("aten::") or (e.cpu_parent is not None and e.cpu_parent.name.startswith("aten::")):
            continue
        total += 1
        sizes = [math.prod(shape) for shape in e.input_shapes if shape]
        big += max(sizes, default=0) > GRAIN
    return total / updates, big / updates


def update_times(todo: dict[str, tuple[Callable[[], BaseAlgorithm], int]], repeats: int = 5) -> dict[str, float]:
    """Milliseconds per IMVEDQN update at one thread, the concatenated network against today's,
    timed in turn on the buffers of a short run each (:func:`bench._common.time_interleaved`)."""
    th.set_num_threads(1)
    models = {name: todo[name][0]() for name in (BEFORE, AFTER)}
    for model in models.values():
        model.learn(model.learning_starts + 50)
    steps = 5
    cases = {name: ((lambda m=m: m.train(gradient_steps=steps, batch_size=m.batch_size)), False)
             for name, m in models.items()}
    timed = time_interleaved(cases, min_time=1.0, repeats=repeats)
    return {name: 1e3 * t.median / steps for name, t in timed.items()}


def time_learn(build: Callable[[], BaseAlgorithm], steps: int, threads: int) -> float:
    """Seconds of ``build().learn(steps)`` with torch set to ``threads`` threads beforehand."""
    model = build()
    th.set_num_threads(threads)
    t0 = time.perf_counter()
    model.learn(steps)
    seconds = time.perf_counter() - t0
    if th.get_num_threads() != threads:
        raise RuntimeError(f"learn() left torch at {th.get_num_threads()} threads, not the caller's {threads}")
    return seconds


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=300, help="learn(N) of the upper-layer cases")
    parser.add_argument("--threads", type=int, nargs="*", default=[4], help="more thread counts to time")
    parser.add_argument("--repeats", type=int, default=1, help="rounds (the median is reported)")
    parser.add_argument("--maddpg-steps", type=int, default=512, help="MADDPG's learn(N), 4 worlds (0: skip)")
    parser.add_argument("--out", default=None, help="markdown path (default results/bench/threads.md)")
    args = parser.parse_args(argv)
    default = th.get_num_threads()          # torch's own choice: nothing here has set it yet
    counts = list(dict.fromkeys([1, default, *args.threads]))
    todo = cases(args.steps, args.maddpg_steps)
    header = environment_lines("Training time at torch's default threads against one thread",
                               argv=[sys.argv[0], *(argv if argv is not None else sys.argv[1:])])
    census = {name: op_census(todo[name][0]) for name in (AFTER, DQN_CASE)}
    warm_up(todo)
    per_update = update_times(todo)
    times: dict[tuple[str, int], list[float]] = {}
    for r in range(args.repeats):
        for n in counts:
            for name, (build, steps) in todo.items():
                s = time_learn(build, steps, n)
                times.setdefault((name, n), []).append(s)
                print(f"round {r + 1}, {n} thread(s): {name}: {s:.1f} s", flush=True)
    th.set_num_threads(default)
    med = {k: statistics.median(v) for k, v in times.items()}
    heads = ["case", "learn(N)", "1 thread (s)"]
    for n in counts[1:]:
        label = f"{n} (torch default)" if n == default else str(n)
        heads += [f"{label} threads (s)", "ratio to 1 thread"]
    rows = []
    for name, (_, steps) in todo.items():
        row: list[object] = [name, steps, f"{med[name, 1]:.1f}"]
        for n in counts[1:]:
            row += [f"{med[name, n]:.1f}", fmt_ratio(med[name, n] / med[name, 1])]
        rows.append(row)
    lines = [*header, "",
             f"Seconds of `learn(N)` (model built untimed, seed 0), torch set to the column's threads before "
             f"the call; median of {args.repeats} round(s), the cases timed in turn. Upper layer: "
             "SwarmAlloc-v0 V10, batch 120, learning_starts 200, one update per decision. MADDPG: "
             "SwarmPathVecEnv(4) V10, batch 256, learning_starts 256. `n_threads=1` rows run at one "
             "thread whatever the column says (the algorithm sets it for learn() and restores it).", "",
             markdown_table(heads, rows), "",
             f"- OMP_WAIT_POLICY: {os.environ.get('OMP_WAIT_POLICY', 'unset')} (unset: libgomp's idle threads "
             "spin up to 300,000 times before they sleep, 1,000 when there are more threads than CPUs)",
             *[f"- {name}: {c[0]:.0f} aten ops per update, {c[1]:.0f} of them on more than {GRAIN:,} elements "
               "(ATen's grain: only those run on more than one thread)" for name, c in census.items()],
             f"- the network change at one thread (before / now, both n_threads=None): learn(N) "
             f"{fmt_ratio(med[BEFORE, 1] / med[AFTER, 1])}; per update, timed in turn: {per_update[BEFORE]:.1f} ms "
             f"before, {per_update[AFTER]:.1f} ms now, {fmt_ratio(per_update[BEFORE] / per_update[AFTER])}",
             f"- torch's default ({default} threads), before / what a user gets now (defaults): "
             f"{fmt_ratio(med[BEFORE, default] / med[DEFAULTS, default])}"]
    text = "\n".join(lines) + "\n"
    print(text)
    print(f"wrote {write_result('threads', text, args.out)}")


if __name__ == "__main__":
    main()

"""Milliseconds per MADDPG update (eqs. 14-15): batched (stacked weights) against a per-agent loop.

Both implementations do the same work per update on the same replay buffer: sample a batch,
one critic step for every agent (targets from the target actors and critics), one actor step for
every agent (its own action from its actor, the others from the batch), polyak updates. The
batched one is ``MADDPG.train`` (``share_actor="per_agent"``, one actor and critic per agent as
in the paper); the reference keeps one ``nn.Sequential`` actor and critic per agent and loops
over agents in Python, as most MADDPG code does.

Both run float32 first, checked equal to rounding after one step from the same weights and batch;
then the batched update is also timed with ``train_dtype="bfloat16"`` (mixed precision, the
``"auto"`` choice on a CPU with AMX; see :func:`agents.lower.nn.resolve_train_dtype`).

Every agent count is timed twice: first with the C library's allocator as the process found it,
then after :func:`agents.common.memory.retain_freed_memory` (what ``MADDPG(retain_memory=True)``, the
default, does; it cannot be undone in a process, hence this order). Both settings apply to the
loop and the batched update alike; the page faults per update are printed beside the times.

Usage: ``python -m bench.maddpg_update [--agents 10 20] [--batch 1256] [--repeats 20]`` (writes
``results/bench/maddpg_update.md``)
"""

from __future__ import annotations

import argparse
import resource
import sys
from collections.abc import Callable

import numpy as np
import torch as th

from agents.common.memory import retain_freed_memory
from agents.lower import MADDPG
from agents.lower.nn import native_bf16_matmul
from bench._common import environment_lines, markdown_table, set_threads, time_interleaved, write_result
from bench.reference.maddpg_loop import LoopMADDPG, check_same_update, fill_buffer
from swarm_gym.envs.path import SwarmPathVecEnv


def measure(n_agents: int, batch: int, hidden: list[int], repeats: int) -> dict[str, float]:
    """Check the batched float32 update against the loop, then time the loop and both batched dtypes."""
    from stable_baselines3.common.logger import Logger

    scenario = f"V{n_agents}" if n_agents in (10, 15, 20, 25, 30, 35) else "V10"
    env = SwarmPathVecEnv(1, scenario=scenario, n_pursuers=n_agents, n_evaders=n_agents)

    def make(train_dtype: str) -> MADDPG:
        m = MADDPG("MlpPolicy", env, batch_size=batch, buffer_size=4 * batch, seed=0, retain_memory=False,
                   policy_kwargs=dict(net_arch=hidden, share_actor="per_agent", train_dtype=train_dtype))
        fill_buffer(m, 2 * batch, np.random.default_rng(0))
        m.set_logger(Logger(folder=None, output_formats=[]))
        return m

    model = make("float32")
    n_i, d = model.observation_space.shape
    ref = LoopMADDPG(n_i, d, 2, hidden, lr=model.learning_rate, gamma=model.gamma, tau=model.tau,
                     max_grad_norm=float(model.max_grad_norm or 1e9))
    gap = check_same_update(model, ref, batch)
    if not gap < 1e-4:
        raise ValueError(f"batched and per-agent loop updates disagree: max weight difference {gap:.3g}")
    fns: dict[str, Callable[[], None]] = {
        "loop": lambda: ref.update(model.replay_buffer.sample(batch)),
        "float32": lambda: model.train(gradient_steps=1, batch_size=batch),
    }
    if native_bf16_matmul("cpu"):
        model_bf16 = make("bfloat16")
        fns["bfloat16"] = lambda: model_bf16.train(gradient_steps=1, batch_size=batch)
    faults = dict.fromkeys(fns, 0)

    def counted(key: str) -> Callable[[], None]:
        def run() -> None:
            before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
            fns[key]()
            faults[key] += resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before
        return run

    for fn in fns.values():  # warm-up, not counted
        fn()
    # one call per batch, the cases in turn (a load change hits all of them alike)
    timed = time_interleaved({k: (counted(k), False) for k in fns}, min_time=1e-9, repeats=repeats, warmup=0)
    out = {k: 1000.0 * t.median for k, t in timed.items()}
    out.update({f"faults_{k}": faults[k] / max(timed[k].calls, 1) for k in fns})
    out["gap"] = gap
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agents", type=int, nargs="+", default=[10, 20])
    parser.add_argument("--batch", type=int, default=1256)
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--hidden", type=int, nargs="+", default=[64, 64])
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", default=None, help="markdown path (default results/bench/maddpg_update.md)")
    args = parser.parse_args(argv)
    set_threads(args.threads)
    th.manual_seed(0)
    bf16 = native_bf16_matmul("cpu")
    rows = []
    settings = [("as found", False), ("freed memory retained", True)]
    for setting, retain in settings:
        if retain and not retain_freed_memory():
            print("retain_freed_memory() does not apply here (not glibc): second setting skipped", flush=True)
            break
        for n in args.agents:
            ms = measure(n, args.batch, args.hidden, args.repeats)
            row = [n, setting, f"{ms['loop']:.1f}", f"{ms['float32']:.1f}", f"{ms['loop'] / ms['float32']:.2f}x"]
            row += [f"{ms['bfloat16']:.1f}", f"{ms['loop'] / ms['bfloat16']:.2f}x"] if bf16 else ["-", "-"]
            faults = [f"{ms['faults_' + k]:.0f}" for k in ("loop", "float32", "bfloat16") if "faults_" + k in ms]
            row += [" / ".join(faults)]
            rows.append([*row, f"{ms['gap']:.1e}"])
            print(f"{n} agents, allocator {setting}: loop {ms['loop']:.1f} ms, batched float32 {ms['float32']:.1f} ms"
                  + (f", batched bfloat16 {ms['bfloat16']:.1f} ms" if bf16 else ""), flush=True)
    header = environment_lines("MADDPG update: batched against a per-agent loop",
                               argv=[sys.argv[0], *(argv if argv is not None else sys.argv[1:])])
    lines = [*header, "",
             f"ms per update (sample, eq. 14 critic step and eq. 15 actor step of every agent, polyak), batch "
             f"{args.batch}, hidden {args.hidden}, one actor and critic per agent, median of {args.repeats} "
             "(the three timed in turn); the same-update check runs one float32 step of each from the same "
             "weights and batch with clipping. Allocator: glibc's malloc as the process found it, then "
             "with freed memory retained (agents.common.memory.retain_freed_memory, the MADDPG default "
             "retain_memory=True), for the loop and the batched update alike.", "",
             markdown_table(["agents", "allocator", "per-agent loop (float32)", "batched float32", "ratio",
                             "batched bfloat16 ('auto')", "ratio", "page faults per update (loop / f32 / bf16)",
                             "same-update max weight difference"], rows)]
    if not bf16:
        lines += ["", "No native bfloat16 matmul on this CPU: train_dtype='auto' is float32 here."]
    text = "\n".join(lines) + "\n"
    print(text)
    print(f"wrote {write_result('maddpg_update', text, args.out)}")


if __name__ == "__main__":
    main()

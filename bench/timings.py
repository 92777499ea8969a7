"""Timings that used to be test assertions: the exact allocation solver at V10 and a rendered
frame at V35 after the first (the figure is reused). Tests check what these compute; how fast
they are depends on the machine and its load, so it is measured here and never asserted.

Run: ``python -m bench.timings``.
"""

from __future__ import annotations

import sys

from bench._common import environment_lines, markdown_table, set_threads, time_per_call


def main(argv: list[str] | None = None) -> int:
    set_threads(1)
    from agents.evaluation.upper import instance_engine
    from agents.upper.solvers import solve_exact
    from swarm_gym import render
    from swarm_gym.engine import SwarmEngine
    from swarm_gym.observe import capture_matrix
    from swarm_gym.policies import greedy_allocation
    from swarm_gym.scenario import preset

    eng = instance_engine("V10", [1, 2, 3, 4, 5])
    q = capture_matrix(eng)
    exact = time_per_call(lambda: [solve_exact(q[b], eng.e_vmax) for b in range(5)], min_time=1.0)
    v35 = SwarmEngine(preset("V35"), n_worlds=1, seed=0)
    v35.reset()
    alloc = greedy_allocation(v35)
    frame = time_per_call(lambda: render.render_frame(v35, 0, alloc), min_time=1.0)
    print("\n".join(environment_lines("timings", sys.argv if argv is None else ["bench/timings.py", *argv])))
    print(markdown_table(["what", "median s", "range s"], [
        ["solve_exact, 5 V10 instances", f"{exact.median:.3f}", f"{exact.low:.3f}-{exact.high:.3f}"],
        ["render_frame V35 (figure reused)", f"{frame.median:.4f}", f"{frame.low:.4f}-{frame.high:.4f}"]]))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Which physical knob can hold the strongest scripted policy in band at every swarm size?

Not a timing: the measurement behind the calibration's choice of ``capture_radius_scale``
(docs/calibration.md). Each candidate knob of the paper-constant family is swept at V10, V20 and V35
(4 obstacles) on the 100 fixed evaluation instances, and the strongest scripted policy's win rate
is printed with its captured and arrived fractions. A usable knob moves that rate through the
60-80% band at every size, monotonically.

    python -m bench.calibration_knobs [--n-instances 100] [--out results/calibration/knobs.md]
"""

from __future__ import annotations

import argparse
import time

from swarm_gym.calibrate import CALIBRATION_SEED, FLOOR, run_instances, scenario_config, scripted_policies
from swarm_gym.engine import PURSUERS_WIN
from swarm_gym.io import atomic_write_text

#: knob -> (description, values, overrides for a value)
KNOBS = {
    "max_steps": ("time limit T_l (steps)", (300, 450, 600), lambda v: {"max_steps": int(v)}),
    "evader_speed": ("evader v_max x", (1.0, 1.3, 1.6, 2.0), lambda v: {"evader_vmax_range": (0.6 * v, 1.0 * v)}),
    "pursuer_speed": ("pursuer v_max (m/s)", (0.5, 0.4, 0.3, 0.2), lambda v: {"pursuer_vmax_range": (v, v)}),
    "start_distance": ("D3 (m)", (30.0, 20.0, 15.0), lambda v: {"evader_start_x": -12.0 + v}),
    "influence_range": ("evaders' APF range (m)", (2.0, 1.0), lambda v: {"influence_range": v}),
    "capture_radius": ("rho_c x", (1.0, 0.8, 0.7, 0.6, 0.5, 0.4), lambda v: {"capture_radius_scale": v}),
}


def strongest(cfg, n: int) -> tuple[str, float, float, float]:
    best = ("", -1.0, 0.0, 0.0)
    for name, make in scripted_policies().items():
        if name == FLOOR:
            continue
        res = run_instances(cfg, make(), n, CALIBRATION_SEED)
        rate = float((res["outcome"] == PURSUERS_WIN).mean())
        if rate > best[1]:
            best = (name, rate, float(res["captures"].mean()) / cfg.n_evaders,
                    float(res["arrivals"].mean()) / cfg.n_evaders)
    return best


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--n-instances", type=int, default=100)
    p.add_argument("--out", default="results/calibration/knobs.md")
    args = p.parse_args()
    start = time.perf_counter()
    lines = ["| knob | value | V10 | V20 | V35 |", "|---|---|---|---|---|"]
    for desc, values, overrides in KNOBS.values():
        for v in values:
            cells = []
            for size in (10, 20, 35):
                cfg = scenario_config(f"V{size}", 4, family="paper", **overrides(v))
                pol, rate, capt, arr = strongest(cfg, args.n_instances)
                cells.append(f"{rate:.0%} {pol} ({capt:.2f} / {arr:.2f})")
            lines.append(f"| {desc} | {v:g} | " + " | ".join(cells) + " |")
            print(lines[-1], flush=True)
    text = (f"Strongest scripted policy's W.R. (captured / arrived fraction), paper family, 4 obstacles, "
            f"{args.n_instances} instances from seed {CALIBRATION_SEED}:\n\n" + "\n".join(lines) + "\n")
    atomic_write_text(args.out, text)
    print(f"wrote {args.out} ({time.perf_counter() - start:.0f} s)")


if __name__ == "__main__":
    main()

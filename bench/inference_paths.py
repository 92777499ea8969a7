"""The three inference paths of the same networks, per decision of one world (B = 1).

The trained layers run through (a) the numpy forwards of :mod:`agents.inference` (what
:class:`~agents.hrl.policy.HierarchicalPolicy` and :class:`~agents.deploy.commander.SwarmCommander`
use), (b) the torch modules' own ``forward`` under ``torch.inference_mode`` (their fallback) and
(c) onnxruntime on the bundle's ONNX graphs. For each network and swarm size it prints the
seconds per call and each path's time over the numpy path's, interleaved so that a change of
machine load falls on all three alike, plus the time and memory of importing each runtime in a
fresh interpreter (what a robot's process pays before its first decision).

``python -m bench.inference_paths --run runs/fullC_V10_s0`` (a finished ITM run: it is exported
to a temporary bundle).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from bench._common import environment_lines, markdown_table, set_threads, time_interleaved, write_result

#: (J, I): V10, V20 and V35's swarm sizes
SIZES = ((10, 10), (20, 20), (35, 35))
#: what each runtime's first import costs, in a fresh interpreter
IMPORTS = {"numpy + safetensors": "import numpy, safetensors.numpy", "torch": "import torch",
           "onnxruntime": "import onnxruntime"}


def import_cost(statement: str) -> tuple[float, float]:
    """(seconds, peak RSS MiB) of ``statement`` in a fresh interpreter (median of 3 wall times)."""
    # VmHWM: the peak since exec (ru_maxrss would include the forking parent's)
    code = ("import time; t = time.perf_counter(); " + statement + "; s = time.perf_counter() - t; "
            "hwm = [ln for ln in open('/proc/self/status') if ln.startswith('VmHWM')][0].split()[1]; "
            "print(s, int(hwm) / 1024)")
    runs = [subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
            for _ in range(3)]
    return float(np.median([float(r[0]) for r in runs])), float(np.median([float(r[1]) for r in runs]))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--run", required=True, help="a finished ITM run folder")
    p.add_argument("--min-time", type=float, default=0.3, help="seconds per timed batch")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--out", default=None, help="the report (default results/bench/inference_paths.md)")
    args = p.parse_args()
    set_threads(1)
    import onnxruntime as ort
    import torch as th

    from agents.deploy.bundle import read_bundle
    from agents.deploy.export import export_run
    from agents.deploy.model_files import load_layer
    from agents.inference import TorchActorForward, TorchQForward

    run = Path(args.run)
    upper, lower = load_layer(run / "upper.zip", "upper"), load_layer(run / "lower.zip", "lower")
    so = ort.SessionOptions()
    so.intra_op_num_threads = so.inter_op_num_threads = 1
    with tempfile.TemporaryDirectory() as tmp:
        bundle_dir = export_run(run, Path(tmp) / "bundle")
        bundle = read_bundle(bundle_dir)
        sessions = {n: ort.InferenceSession(str(bundle_dir / f"{n}.onnx"), so, providers=["CPUExecutionProvider"])
                    for n in ("upper", "lower", "ensemble")}
    q_np, act_np, vhat_np = bundle.forward("upper"), bundle.forward("lower"), bundle.forward("ensemble")
    q_th = TorchQForward(upper.policy.q_net)
    act_th = TorchActorForward(lower.policy.actor, lower.policy.groups_for)
    ens = upper.upper_model

    def vhat_th(c: np.ndarray, m: np.ndarray, a: np.ndarray) -> np.ndarray:
        with th.inference_mode():
            return ens.uncertainty(th.as_tensor(c), th.as_tensor(m), th.as_tensor(a)).numpy()

    rng = np.random.default_rng(0)
    f, d = upper.observation_space["candidates"].shape[-1], lower.policy.obs_dim
    rows, worst = [], {}
    def size_cases(n_j: int, n_i: int) -> dict:
        """The nine timed calls at one swarm size: each network through each path."""
        cand = rng.normal(size=(1, n_j, f)).astype(np.float32)
        mask = np.ones((1, n_j), np.float32)
        acts = np.zeros(1, np.int64)
        obs = rng.normal(size=(1, n_i, d)).astype(np.float32)
        groups = lower.policy.groups_for(n_i).astype(np.int64)
        return {
            ("Q-network", "numpy"): (lambda: q_np.act(cand, mask), False),
            ("Q-network", "torch"): (lambda: q_th.act(cand, mask), False),
            ("Q-network", "onnxruntime"): (lambda: sessions["upper"].run(None, {"candidates": cand,
                                                                               "action_mask": mask}), False),
            ("actors", "numpy"): (lambda: act_np(obs), False),
            ("actors", "torch"): (lambda: act_th(obs), False),
            ("actors", "onnxruntime"): (lambda: sessions["lower"].run(None, {"obs": obs, "groups": groups}), False),
            ("ensemble V-hat", "numpy"): (lambda: vhat_np(cand, mask, acts), False),
            ("ensemble V-hat", "torch"): (lambda: vhat_th(cand, mask, acts), False),
            ("ensemble V-hat", "onnxruntime"): (lambda: sessions["ensemble"].run(
                None, {"candidates": cand, "action_mask": mask, "actions": acts}), False),
        }

    for n_j, n_i in SIZES:
        cases = size_cases(n_j, n_i)
        t = time_interleaved(cases, min_time=args.min_time, repeats=args.repeats)
        for net in ("Q-network", "actors", "ensemble V-hat"):
            base = t[(net, "numpy")].median
            for path in ("numpy", "torch", "onnxruntime"):
                ratio = t[(net, path)].median / base
                worst[path] = min(worst.get(path, np.inf), ratio)
                rows.append([net, f"J = {n_j}, I = {n_i}", path, f"{1e6 * t[(net, path)].median:.1f}",
                             f"{ratio:.2f}x"])
    imports = [[name, f"{s:.2f}", f"{mib:.0f}"] for name, (s, mib) in
               ((name, import_cost(stmt)) for name, stmt in IMPORTS.items())]
    text = "\n".join([
        *environment_lines("Inference paths: numpy, torch and onnxruntime on the same networks"), "",
        f"Run `{run}`; random inputs of the run's widths (candidate rows F = {f}, lower rows D = {d}); "
        "one world, one thread everywhere.", "",
        markdown_table(["network", "size", "path", "us per call (median)", "over numpy"], rows), "",
        f"Fastest ratio over numpy across sizes and networks: torch {worst['torch']:.2f}x, onnxruntime "
        f"{worst['onnxruntime']:.2f}x.", "",
        "Importing each runtime in a fresh interpreter (median of 3):", "",
        markdown_table(["runtime", "import seconds", "peak RSS MiB"], imports), ""])
    path = write_result("inference_paths", text, args.out)
    print(text)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()

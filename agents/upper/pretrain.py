"""Upper-layer pre-training (Algorithm 1, lines 1-5) and the allocation-quality check.

:func:`pretrain_upper` trains :class:`~agents.upper.IMVEDQN` on SwarmAlloc-v0 for ``E_pu``
episodes (one allocation round each, ``T_u = I`` steps) drawn from a pool of randomly generated
instances (the paper: E_pu = 300 episodes over 100 instances), with the static reward of eq. 4
and the loss of eq. 5. It writes the model (``.zip``, atomically), the learning curve of Fig. 4(a)
(PNG and CSV) and TensorBoard logs.

:func:`evaluate_allocation` measures the learned allocation against the exact optimum of eq. 43
(:func:`agents.upper.solvers.solve_exact`) on fixed instances, beside sequential greedy and
random allocation, and :func:`allocation_table` prints it as Markdown.

CLI: ``swarm-hrl pretrain-upper --scenario V10 --episodes 300 --out runs/upper`` (see :func:`add_cli`).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.monitor import Monitor

import swarm_gym  # noqa: F401  (registers the envs)
from agents.common import plots
from agents.common.cli import subcommand_main
from agents.upper import IMVEDQN
from agents.upper.solvers import solve_exact, solve_greedy, solve_random
from swarm_gym import rewards as R
from swarm_gym.constants import UPPER_EVAL_SEED
from swarm_gym.engine import SwarmEngine
from swarm_gym.io import atomic_write
from swarm_gym.observe import alloc_features, capture_matrix
from swarm_gym.scenario import ScenarioConfig, resolve
from swarm_gym.validation import check_int

#: hyperparameters of the pre-training run (Table I where it speaks; the rest ours, see docs/differences.md)
PRETRAIN_DEFAULTS: dict[str, Any] = dict(
    learning_rate=1e-4, gamma=0.95, tau=1e-2, batch_size=120, buffer_size=100_000, learning_starts=200,
    train_freq=1, gradient_steps=4, target_update_interval=1, exploration_fraction=0.3,
    exploration_final_eps=0.02, policy_kwargs=dict(net_arch=[64, 64]),
)


class InstancePool(gym.Wrapper):
    """Resets the wrapped env on a fixed pool of instance seeds, drawn at random each episode
    (the paper's "E_pu episodes in 100 randomly generated instances").

    :param env: the environment.
    :param seeds: the instance seeds.
    :param seed: seed of the draw.
    """

    def __init__(self, env: gym.Env, seeds: list[int] | np.ndarray, seed: int | None = None) -> None:
        super().__init__(env)
        if len(seeds) == 0:
            raise ValueError("seeds must not be empty")
        self.seeds = [int(s) for s in seeds]
        self._rng = np.random.default_rng(seed)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        return self.env.reset(seed=self.seeds[int(self._rng.integers(len(self.seeds)))], options=options)


def save_learning_curve(returns: np.ndarray, path: str | Path, window: int = 20, title: str = "") -> None:
    """Fig. 4(a): episode return (eq. 4 summed over the round) per episode, moving mean +- std; PNG + CSV."""
    r = np.asarray(returns, dtype=np.float64)
    if r.ndim != 1 or r.size == 0:
        raise ValueError(f"returns must be a non-empty 1-D array, got shape {r.shape}")
    w = max(1, min(window, r.size))
    mean, std = plots.trailing_mean_std(r, w)
    plots.save_learning_curve(path, r, w, "episode return (eq. 4)",
                              title or "Upper-layer pre-training (target allocation)")
    plots.write_csv(Path(path).with_suffix(".csv"), ["episode", "return", "moving_mean", "moving_std"],
                    zip(np.arange(1, r.size + 1), r, mean, std, strict=True))


def pretrain_upper(scenario: str | ScenarioConfig = "V10", episodes: int = 300, n_instances: int = 100,
                   seed: int = 0, out_dir: str | Path | None = "runs/pretrain_upper", use_ensemble: bool = False,
                   hyperparams: dict[str, Any] | None = None, verbose: int = 0,
                   env_kwargs: dict[str, Any] | None = None) -> IMVEDQN:
    """Algorithm 1, lines 1-5: pre-train the upper layer for ``episodes`` (E_pu) allocation rounds.

    :param scenario: preset name or ScenarioConfig (V10 in the paper's Fig. 4a).
    :param episodes: E_pu, episodes of ``T_u = I`` allocation steps each.
    :param n_instances: size of the pool of random training instances (0: a fresh instance every episode).
    :param seed: seed of the model, the instance pool and its draw.
    :param out_dir: where ``model.zip``, ``learning_curve.png/.csv`` and ``tb/`` go (None: write nothing).
    :param use_ensemble: train the ensemble and use IMVE during pre-training (the paper does not).
    :param hyperparams: overrides of :data:`PRETRAIN_DEFAULTS` (IMVEDQN keyword arguments).
    :param env_kwargs: extra ``SwarmAlloc-v0`` arguments, e.g. ``random_start=150``.
    :return: the trained model.
    """
    check_int("episodes", episodes)
    check_int("n_instances", n_instances, minimum=0)
    cfg = resolve(scenario)
    th.set_num_threads(1)
    env: gym.Env = gym.make("SwarmAlloc-v0", scenario=cfg, **(env_kwargs or {}))
    if n_instances:
        pool = np.random.default_rng(seed).integers(0, 2**31 - 1, n_instances)
        env = InstancePool(env, pool, seed=seed + 1)
    env = Monitor(env)
    kwargs = {**PRETRAIN_DEFAULTS, **(hyperparams or {})}
    out = Path(out_dir) if out_dir is not None else None
    model = IMVEDQN("SwarmQPolicy", env, use_ensemble=use_ensemble, seed=seed, verbose=verbose,
                    tensorboard_log=str(out / "tb") if out is not None else None, **kwargs)
    model.learn(total_timesteps=episodes * cfg.n_pursuers, tb_log_name="IMVEDQN_pretrain")
    if out is not None:
        atomic_write(out / "model.zip", lambda tmp: model.save(tmp))
        returns = np.asarray(env.get_episode_rewards(), dtype=np.float64)
        if returns.size:
            save_learning_curve(returns, out / "learning_curve.png", title=f"Upper-layer pre-training, {cfg.name}")
    return model


def instance_engine(scenario: str | ScenarioConfig, seeds: list[int] | np.ndarray) -> SwarmEngine:
    """A batched engine whose world b is the instance ``SwarmAlloc-v0.reset(seed=seeds[b])`` draws."""
    cfg = resolve(scenario)
    eng = SwarmEngine(cfg, n_worlds=len(seeds))
    eng.seed([int(s) for s in seeds])
    eng.reset()
    return eng


def learned_allocation(model: Any, engine: SwarmEngine) -> np.ndarray:
    """Roll the model's greedy policy through one allocation round in every world at once.

    :return: allocation (B, I, J) bool.
    """
    b, n_i, n_j = engine.n_worlds, engine.n_pursuers, engine.n_evaders
    q = capture_matrix(engine)
    alloc = np.zeros((b, n_i, n_j), dtype=bool)
    for i in range(n_i):                                   # the round is sequential by definition
        feats, mask = alloc_features(engine, np.full(b, i), alloc, q)
        act, _ = model.predict({"candidates": feats, "action_mask": mask}, deterministic=True)
        act = np.asarray(act).reshape(b)
        if not mask[np.arange(b), act].all():
            raise ValueError("the model chose a masked evader")
        alloc[np.arange(b), i, act] = True
    return alloc


def evaluate_allocation(model: Any, scenario: str | ScenarioConfig = "V10", n_instances: int = 100,
                        seed: int = UPPER_EVAL_SEED) -> dict[str, dict[str, float]]:
    """Eq. 43 of the learned, exact, greedy and random allocations on ``n_instances`` fixed instances.

    :return: per method: ``effectiveness`` (mean E), ``ratio`` (mean of E / E_opt), ``min_ratio``,
        ``optimal`` (fraction of instances within 1e-9 of the optimum), ``gap_closed`` (mean E minus
        random's, over the exact optimum's minus random's: how much of the room above random is used).
    """
    seeds = seed + np.arange(n_instances)
    eng = instance_engine(scenario, seeds)
    q = capture_matrix(eng)
    vmax = eng.e_vmax
    rng = np.random.default_rng(seed)
    values: dict[str, np.ndarray] = {
        "exact": np.array([solve_exact(q[b], vmax)[0] for b in range(n_instances)]),
        "learned (IMVEDQN)": R.effectiveness(q, learned_allocation(model, eng), vmax),
        "greedy": np.array([solve_greedy(q[b], vmax)[0] for b in range(n_instances)]),
        "random": np.array([solve_random(q[b], vmax, rng=rng)[0] for b in range(n_instances)]),
    }
    opt, rand = values["exact"], values["random"]
    room = float(opt.mean() - rand.mean())
    return {k: {"effectiveness": float(v.mean()), "ratio": float(np.mean(v / opt)),
                "min_ratio": float(np.min(v / opt)), "optimal": float(np.mean(v >= opt - 1e-9)),
                "gap_closed": float((v.mean() - rand.mean()) / room) if room > 0 else float("nan")}
            for k, v in values.items()}


def allocation_table(results: dict[str, dict[str, float]], title: str = "") -> str:
    """Markdown table of :func:`evaluate_allocation`."""
    lines = [f"**{title}**", ""] if title else []
    lines += ["| allocation | mean E (eq. 43) | mean % of exact optimum | worst % | instances at optimum "
              "| % of the random-to-optimum gap closed |",
              "|---|---:|---:|---:|---:|---:|"]
    for name, r in results.items():
        lines.append(f"| {name} | {r['effectiveness']:.4f} | {100 * r['ratio']:.2f} | {100 * r['min_ratio']:.2f} "
                     f"| {100 * r['optimal']:.0f}% | {100 * r['gap_closed']:.1f} |")
    return "\n".join(lines)


def _cli(args: argparse.Namespace) -> None:
    hp: dict[str, Any] = {}
    if args.gradient_steps is not None:
        hp["gradient_steps"] = args.gradient_steps
    model = pretrain_upper(args.scenario, episodes=args.episodes, n_instances=args.instances, seed=args.seed,
                           out_dir=args.out, use_ensemble=args.ensemble, hyperparams=hp, verbose=args.verbose)
    if args.eval_instances > 0:
        res = evaluate_allocation(model, args.scenario, n_instances=args.eval_instances)
        print(allocation_table(res, f"{args.scenario}: {args.eval_instances} fixed instances, "
                                    f"after E_pu = {args.episodes} episodes (seed {args.seed})"))


def add_cli(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``pretrain-upper`` subcommand."""
    p = subparsers.add_parser("pretrain-upper", help="pre-train the upper layer on SwarmAlloc-v0 (Algorithm 1, 1-5)",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenario", default="V10", help="scenario preset (default V10)")
    p.add_argument("--episodes", type=int, default=300, help="E_pu, allocation rounds (default 300)")
    p.add_argument("--instances", type=int, default=100, help="random training instances (default 100)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="runs/pretrain_upper", help="output directory")
    p.add_argument("--ensemble", action="store_true", help="also train the ensemble and use IMVE")
    p.add_argument("--gradient-steps", type=int, default=None, help="gradient steps per env step")
    p.add_argument("--eval-instances", type=int, default=100,
                   help="fixed instances of the allocation-quality table (0: skip)")
    p.add_argument("--verbose", type=int, default=0)
    p.set_defaults(func=_cli)


def main(argv: list[str] | None = None) -> int:
    """``python -m agents.upper.pretrain ARGS`` = ``swarm-hrl pretrain-upper ARGS``."""
    return subcommand_main(add_cli, "pretrain-upper", argv)


if __name__ == "__main__":
    raise SystemExit(main())

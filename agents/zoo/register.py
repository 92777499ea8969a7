"""Registration of the two layers in rl-zoo3's tables and the hand-over to its own scripts."""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from typing import Any

from stable_baselines3.common.base_class import BaseAlgorithm

from agents.lower import MADDPG
from agents.upper import IMVEDQN
from agents.zoo.safety import guarded
from agents.zoo.samplers import (
    convert_imvedqn_params,
    convert_maddpg_params,
    sample_imvedqn_params,
    sample_maddpg_params,
)

#: rl-zoo3 ``--algo`` name -> algorithm class
ALGOS: dict[str, type[BaseAlgorithm]] = {"imvedqn": IMVEDQN, "maddpg": MADDPG}
#: ``--algo`` name -> Optuna sampler of ``-optimize``
SAMPLERS: dict[str, Callable[..., dict[str, Any]]] = {"imvedqn": sample_imvedqn_params,
                                                      "maddpg": sample_maddpg_params}
#: ``--algo`` name -> conversion of a trial's params to keywords (``--trial-id``)
CONVERTERS: dict[str, Callable[[dict[str, Any]], dict[str, Any]]] = {"imvedqn": convert_imvedqn_params,
                                                                    "maddpg": convert_maddpg_params}
#: the rl-zoo3 scripts the launcher hands over to
SCRIPTS = ("train", "enjoy")


def register() -> None:
    """Add IMVEDQN and MADDPG to ``rl_zoo3.ALGOS``, ``HYPERPARAMS_SAMPLER`` and ``HYPERPARAMS_CONVERTER``.

    rl-zoo3's scripts read these dicts when they run (``--algo`` choices, model class, sampler),
    so entries added before the hand-over are theirs. Idempotent.
    """
    import rl_zoo3
    import rl_zoo3.hyperparams_opt as opt

    rl_zoo3.ALGOS.update(ALGOS)
    opt.HYPERPARAMS_SAMPLER.update(SAMPLERS)
    opt.HYPERPARAMS_CONVERTER.update(CONVERTERS)


def run(argv: Sequence[str]) -> int:
    """``train|enjoy|optimize ARGS``: register, then run rl-zoo3's script with ``ARGS`` as its argv.

    ``optimize ARGS`` is ``train -optimize ARGS``. rl-zoo3 parses ``sys.argv`` itself, so it is set
    for the call and restored after. The call runs under :func:`agents.zoo.safety.guarded`: no run
    file, conf file or argument runs as code, and models load only through the safe loader.

    :raises ValueError: no script or an unknown one; a file or argument that rl-zoo3 would have run
        as code (``ConfigError``, ``UnsafeModelError``).
    """
    argv = list(argv)
    if not argv or argv[0] not in (*SCRIPTS, "optimize"):
        raise ValueError(f"expected one of {', '.join((*SCRIPTS, 'optimize'))} and rl-zoo3's arguments, "
                         f"got {' '.join(argv) or 'nothing'}")
    script, rest = argv[0], argv[1:]
    if script == "optimize":
        script, rest = "train", ["-optimize", *rest]
    register()
    if script == "train":
        from rl_zoo3.train import train as entry
    else:
        from rl_zoo3.enjoy import enjoy as entry
    saved = sys.argv
    sys.argv = [f"rl_zoo3 {script}", *rest]
    try:
        with guarded(ALGOS):
            entry()
    finally:
        sys.argv = saved
    return 0

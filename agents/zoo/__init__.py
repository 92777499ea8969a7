"""rl-baselines3-zoo (``rl_zoo3``) for the two layers: IMVEDQN and MADDPG registered in its algorithm
table, with Optuna samplers for its ``-optimize`` mode.

``python -m agents.zoo train --algo imvedqn --env SwarmAlloc-v0 --gym-packages swarm_gym
--conf-file imvedqn.yml`` is rl-zoo3's own ``train`` (likewise ``enjoy``), run after
:func:`register`, under :func:`agents.zoo.safety.guarded` (nothing in a run folder, a conf file or
an argument runs as code; a conf file's name with no file there names a packaged config,
``zoo_configs/``). Importing this package needs ``rl_zoo3`` (the ``zoo`` extra).
"""

from agents.zoo.register import ALGOS, CONVERTERS, SAMPLERS, register, run
from agents.zoo.samplers import (
    convert_imvedqn_params,
    convert_maddpg_params,
    sample_imvedqn_params,
    sample_maddpg_params,
)

__all__ = ["ALGOS", "CONVERTERS", "SAMPLERS", "convert_imvedqn_params", "convert_maddpg_params", "register", "run",
           "sample_imvedqn_params", "sample_maddpg_params"]

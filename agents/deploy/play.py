"""How a trained run played its upper layer (H fixed or from the ensemble, re-allocation on a
lost target), read from the run or bundle beside the model, so that every path that plays it
(evaluation, export, cross-training's guard) plays it the same way."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from agents.common.json_files import read_json_object
from swarm_gym.validation import check_int


@dataclass(frozen=True)
class PlaySettings:
    """How a trained run played its upper layer, so that an evaluation plays it the same way.

    :ivar fixed_h: the run's fixed H (the fixed-H ablation); None: H from the model's ensemble by
        eq. 21 when it has one (else :data:`~swarm_gym.constants.H_FIXED`).
    :ivar refresh_on_loss: re-allocate a world as soon as an allocated evader leaves play (the
        run's ``ITMConfig.end_on_loss``; its options ended so in cross-training).
    :ivar source: the file the settings were read from; None: no run beside the model (defaults).
    """

    fixed_h: int | None = None
    refresh_on_loss: bool = False
    source: str | None = None


def play_settings(upper: str | os.PathLike[str]) -> PlaySettings:
    """The :class:`PlaySettings` of the run that trained ``upper``.

    - a bundle folder (``swarm-hrl export``): its ``config.json``
      (:func:`agents.deploy.commander.bundle_settings`);
    - the ``upper.zip`` of an ITM run folder: the run's ``config.json`` beside it (``fixed_h``,
      ``end_on_loss``), as the reproduction and the demo play a run;
    - any other file (a pre-trained ``model.zip``, a checkpoint): the defaults (H from the
      ensemble when the model has one, the paper's fixed rounds of H steps).

    ValueError naming the file and the key when the run's config is not readable or a key is not
    of its type.
    """
    path = Path(upper)
    if path.is_dir():
        from agents.deploy.bundle import read_bundle
        from agents.deploy.commander import bundle_settings

        fixed_h, refresh = bundle_settings(read_bundle(path))
        return PlaySettings(fixed_h, refresh, str(path / "config.json"))
    run_config = path.parent / "config.json"
    if path.name != "upper.zip" or not run_config.is_file():
        return PlaySettings()
    cfg = read_json_object(run_config, "run config")
    fixed_h = cfg.get("fixed_h")
    if fixed_h is not None:
        fixed_h = check_int(f"{run_config}: fixed_h", fixed_h)
    refresh = cfg.get("end_on_loss", False)
    if not isinstance(refresh, bool):
        raise ValueError(f"{run_config}: end_on_loss must be true or false, got {refresh!r}")
    return PlaySettings(fixed_h, refresh, str(run_config))

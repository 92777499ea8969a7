"""Trained models for evaluation, played as the run that trained them played them.

``swarm-hrl eval``, the reproduction (:func:`agents.reproduce.eval_jobs.trained_hrl`), the demo and
``swarm-hrl render`` build a trained UQ-HRL here, through one code path: the layers are loaded
without running code from the files (SB3 zips through :func:`agents.deploy.model_files.load_layer`,
bundles through :func:`agents.deploy.bundle.read_bundle`), and the settings that decide how
the run played them are read from the run: H (fixed, or from the ensemble by eq. 21) and whether
the upper layer re-allocates when an allocated evader leaves play (``ITMConfig.end_on_loss``).
A trained method is evaluated as it was trained.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from agents.deploy.play import PlaySettings, play_settings
from agents.evaluation.scripted import scripted_policy
from agents.hrl.episode import SwarmPolicy
from agents.hrl.policy import HierarchicalPolicy
from swarm_gym.constants import H_FIXED
from swarm_gym.policies import greedy_allocation


def load_model(path: str | os.PathLike[str], kind: str) -> Any:
    """Load a trained layer: ``kind="upper"`` (IMVEDQN) or ``"lower"`` (MADDPG) from an SB3 ``.zip``, or
    that layer's numpy forward from a bundle folder (``swarm-hrl export``).

    Neither runs code from the file: the zip goes through :func:`agents.deploy.model_files.load_layer`
    (every pickled entry rebuilt from its readable fields, or refused), the bundle through
    :func:`agents.deploy.bundle.read_bundle` (JSON and safetensors, sha256-checked).
    """
    if kind not in ("upper", "lower"):
        raise ValueError(f"kind must be 'upper' or 'lower', got {kind!r}")
    if not Path(path).exists():
        raise ValueError(f"{kind} model file {str(path)!r} does not exist")
    if Path(path).is_dir():
        from agents.deploy.bundle import read_bundle

        return read_bundle(path).forward(kind)
    from agents.deploy.model_files import load_layer

    return load_layer(path, kind)




def _ensemble_h(upper: str | os.PathLike[str], model: Any) -> Any:
    """H by eq. 21 from the upper layer's ensemble: a bundle's (numpy) or an IMVEDQN's; None
    without one."""
    if Path(upper).is_dir():
        from agents.deploy.bundle import read_bundle
        from agents.deploy.commander import bundle_h_fn

        return bundle_h_fn(read_bundle(upper))
    if getattr(model, "upper_model", None) is None:
        return None
    from agents.hrl.policy import ensemble_h_fn

    return ensemble_h_fn(model)


def hierarchical_from_paths(upper: str | os.PathLike[str] | None, lower: str | os.PathLike[str] | None,
                            interaction_step: int | None = None, refresh_on_loss: bool | None = None
                            ) -> HierarchicalPolicy:
    """UQ-HRL from saved models, played as the run that trained them played them
    (:func:`play_settings`); a missing layer falls back to its scripted stand-in (greedy allocation
    on eq. 43 above, straight-line pursuit below).

    :param upper: an SB3 ``.zip`` or a bundle folder. :param lower: likewise.
    :param interaction_step: a fixed H; None (default): the run's fixed H, else H from the upper
        layer's ensemble (eq. 21) when it has one, as it was cross-trained, else
        :data:`~swarm_gym.constants.H_FIXED`.
    :param refresh_on_loss: also re-allocate when an allocated evader leaves play; None (default):
        as the run was cross-trained (its ``end_on_loss``), off without a run.
    """
    from swarm_gym.policies import StraightLinePursuit

    settings = play_settings(upper) if upper else PlaySettings()
    up = load_model(upper, "upper") if upper else greedy_allocation
    lo = load_model(lower, "lower") if lower else StraightLinePursuit()
    refresh = settings.refresh_on_loss if refresh_on_loss is None else bool(refresh_on_loss)
    h = settings.fixed_h if interaction_step is None else interaction_step
    h_fn = _ensemble_h(upper, up) if upper and h is None else None
    if h_fn is not None:
        return HierarchicalPolicy(up, lo, h_fn=h_fn, refresh_on_loss=refresh)
    return HierarchicalPolicy(up, lo, interaction_step=H_FIXED if h is None else h, refresh_on_loss=refresh)


def trained_policy(folder: str | os.PathLike[str]) -> HierarchicalPolicy:
    """Both trained layers of an ITM run folder (``upper.zip``, ``lower.zip``, ``config.json``) or of
    a bundle folder (``swarm-hrl export``), played as the run played them: one code path for
    ``swarm-hrl eval``, the reproduction, the demo and ``swarm-hrl render``."""
    folder = Path(folder)
    if folder.is_dir() and (folder / "manifest.json").is_file():       # a bundle holds both layers
        return hierarchical_from_paths(folder, folder)
    return hierarchical_from_paths(folder / "upper.zip", folder / "lower.zip")


def describe_play(policy: HierarchicalPolicy) -> str:
    """How a :class:`HierarchicalPolicy` plays, in words (what ``swarm-hrl eval`` prints)."""
    h = "H from the ensemble (eq. 21)" if policy.h_fn is not None else f"fixed H = {policy.interaction_step}"
    loss = "re-allocating when a target leaves play" if policy.refresh_on_loss else "rounds of H steps"
    return f"{h}, {loss}"


def build_policies(names: Iterable[str], upper: str | None = None, lower: str | None = None,
                   interaction_step: int | None = None, refresh_on_loss: bool | None = None
                   ) -> dict[str, SwarmPolicy]:
    """Policies by name: the scripted ones of :data:`SCRIPTED`, and ``uq_hrl`` (from the model paths,
    added whenever a path is given; a layer without a path falls back to its scripted stand-in),
    played as its run played it unless ``interaction_step`` / ``refresh_on_loss`` say otherwise
    (:func:`hierarchical_from_paths`)."""
    out: dict[str, SwarmPolicy] = {}
    for n in names:
        if n == "uq_hrl":
            if not (upper or lower):
                raise ValueError("policy 'uq_hrl' needs a trained model: give --upper and/or --lower")
            out[n] = hierarchical_from_paths(upper, lower, interaction_step, refresh_on_loss)
        else:
            out[n] = scripted_policy(n)
    if (upper or lower) and "uq_hrl" not in out:
        out["uq_hrl"] = hierarchical_from_paths(upper, lower, interaction_step, refresh_on_loss)
    return out

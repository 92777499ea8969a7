"""``swarm-hrl export``: an ITM run folder as a deployment bundle (:mod:`agents.deploy.bundle`).

The bundle holds both layers' inference networks (the Q-network of the upper layer, the MADDPG
actors of the lower layer), the ensemble's V-hat network when H comes from it (eq. 20-21), and
the configuration that :class:`~agents.deploy.commander.SwarmCommander` needs to act as the trained
:class:`~agents.hrl.policy.HierarchicalPolicy` does: the scenario, the fixed H or the truncation
constants of eq. 21, whether the upper layer re-allocates when a target leaves play (the run's
``end_on_loss``), and whether the actors read the ability features. Each network also goes out
as ONNX (``torch.onnx.export``), for runtimes other than this package; onnxruntime reproduces the
torch module to float32 rounding (``tests/test_bundle.py``).
"""

from __future__ import annotations

import dataclasses
import io
import os
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from agents.common.extras import require
from agents.common.json_files import read_json_object
from agents.deploy.bundle import read_bundle, write_bundle
from agents.deploy.model_files import load_layer
from agents.deploy.play import play_settings
from agents.inference import ActorForward, EnsembleVHat, QNetForward, lean_lower
from swarm_gym.constants import H_FIXED

ONNX_OPSET = 17


def _arrays(fwd: Any) -> dict[str, np.ndarray]:
    return {k: np.array(v, copy=True) for k, v in fwd.params.items()}


def _onnx_bytes(module: Any, args: tuple[Any, ...], names: list[str], dynamic: dict[str, dict[int, str]]) -> bytes:
    import torch as th

    buf = io.BytesIO()
    module.eval()
    with th.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")                  # the exporter's notes on opsets and tracing
        th.onnx.export(module, args, buf, input_names=names, output_names=["output"], dynamic_axes=dynamic,
                       opset_version=ONNX_OPSET, dynamo=False)
    return buf.getvalue()


def lower_onnx(lower: Any) -> bytes:
    """The ONNX graph of a MADDPG model's actors, (obs, groups) -> actions (n, N, 2) in [-1, 1]
    (eq. 8), every action head included: the ``"intercept"`` head's teacher (eq. 7 geometry,
    float64 inside) is part of the graph, its parameters constants in it.

    Inputs, for ``n`` swarms of ``N`` pursuers (both dynamic):

    - ``obs``, float32 (n, N, D): each pursuer's observation (eq. 7; D = 16, or 18 with the
      ability features, the bundle's ``ability_obs``).
    - ``groups``, int64 (N,): which of the actors' weight sets drives each pursuer slot, the same
      for every swarm of the batch. It follows from the lower network's ``share_actor`` and
      ``n_ability_levels`` in the bundle's ``spec.json``: ``"level"`` (one actor per ability level)
      ``groups[i] = i % n_ability_levels``, pursuer i's ability level
      (:meth:`~swarm_gym.scenario.ScenarioConfig.pursuer_levels`); ``"all"`` (one actor) all 0;
      ``"per_agent"`` ``groups[i] = i``, for the trained swarm size only. A value outside
      ``[0, number of weight sets)`` is an error of the runtime.
      :func:`agents.common.sharing.actor_groups` computes it."""
    import torch as th
    from torch import nn

    pol = lower.policy
    actor = pol.actor

    class Actor(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.actor = actor

        def forward(self, obs: th.Tensor, groups: th.Tensor) -> th.Tensor:
            return self.actor(obs, groups)

    n = pol.n_agents
    groups = th.as_tensor(pol.groups_for(n))
    return _onnx_bytes(Actor(), (th.zeros(2, n, pol.obs_dim), groups), ["obs", "groups"],
                       {"obs": {0: "n", 1: "N"}, "groups": {0: "N"}, "output": {0: "n", 1: "N"}})


def onnx_networks(upper: Any, lower: Any, with_ensemble: bool) -> dict[str, bytes]:
    """ONNX graphs of the networks: ``upper.onnx`` (candidates, action_mask) -> Q (n, J) with -inf on
    masked rows; ``lower.onnx`` (obs (n, N, D) float32, groups (N,) int64: each pursuer's actor
    weight set, :func:`lower_onnx`) -> actions (n, N, 2); ``ensemble.onnx`` (candidates,
    action_mask, actions (n,) int64) -> V-hat (n,)."""
    import torch as th
    from torch import nn

    q_net = upper.policy.q_net

    class QNet(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.q_net = q_net

        def forward(self, candidates: th.Tensor, action_mask: th.Tensor) -> th.Tensor:
            return self.q_net({"candidates": candidates, "action_mask": action_mask})

    n_j, f = 5, q_net.encoder[0].in_features
    cand, mask = th.zeros(2, n_j, f), th.ones(2, n_j)
    out = {"upper.onnx": _onnx_bytes(QNet(), (cand, mask), ["candidates", "action_mask"],
                                     {"candidates": {0: "n", 1: "J"}, "action_mask": {0: "n", 1: "J"},
                                      "output": {0: "n", 1: "J"}}),
           "lower.onnx": lower_onnx(lower)}
    if with_ensemble:
        model = upper.upper_model

        class VHat(nn.Module):
            def __init__(self) -> None:
                super().__init__()
                self.ensemble = model.ensemble

            def forward(self, candidates: th.Tensor, action_mask: th.Tensor, actions: th.Tensor) -> th.Tensor:
                return model.uncertainty(candidates, action_mask, actions)

        out["ensemble.onnx"] = _onnx_bytes(VHat(), (cand, mask, th.zeros(2, dtype=th.long)),
                                           ["candidates", "action_mask", "actions"],
                                           {"candidates": {0: "n", 1: "J"}, "action_mask": {0: "n", 1: "J"},
                                            "actions": {0: "n"}, "output": {0: "n"}})
    return out


def bundle_networks(upper: Any, lower: Any, with_ensemble: bool) -> dict[str, tuple[dict[str, np.ndarray], dict]]:
    """(arrays, spec) of each network, from the numpy forwards that are checked against the modules."""
    try:
        q = QNetForward.from_module(upper.policy.q_net)
    except ValueError as exc:
        raise ValueError(f"the upper model cannot be exported: {exc}") from None
    a = lean_lower(lower)
    if not isinstance(a, ActorForward):
        raise ValueError("the lower model cannot be exported: its actors are not ones the numpy forward knows")
    nets = {"upper": (_arrays(q), q.spec()), "lower": (_arrays(a), a.spec())}
    if with_ensemble:
        e = EnsembleVHat.from_module(upper.upper_model)
        nets["ensemble"] = (_arrays(e), e.spec())
    return nets


def export_run(run_dir: str | os.PathLike[str], out: str | os.PathLike[str], onnx: bool = True) -> Path:
    """Write the bundle of a finished ITM run (``upper.zip``, ``lower.zip``, ``config.json``) to ``out``.

    :param onnx: also write one ONNX graph per network.
    :return: the bundle's path (a folder).
    :raises MissingPackageError: safetensors, or onnx with ``onnx``, is not installed (the ``deploy``
        extra); checked before anything is read or written.
    """
    run = Path(run_dir)
    if onnx:                                           # before anything is loaded or written
        require("a bundle with ONNX graphs", "safetensors", "onnx", extra="deploy")
    else:
        require("a bundle", "safetensors", extra="deploy")
    for name in ("upper.zip", "lower.zip", "config.json"):
        if not (run / name).is_file():
            raise ValueError(f"{run} is not a finished ITM run: {name} is missing (run swarm-hrl train first)")
    itm = read_json_object(run / "config.json", "run config")
    play = play_settings(run / "upper.zip")              # fixed_h and end_on_loss, checked
    upper, lower = load_layer(run / "upper.zip", "upper"), load_layer(run / "lower.zip", "lower")
    fixed_h = play.fixed_h
    with_ensemble = not fixed_h and getattr(upper, "upper_model", None) is not None
    nets = bundle_networks(upper, lower, with_ensemble)
    config = {"scenario": itm.get("scenario", "V10"), "overrides": itm.get("overrides", {}),
              "interaction_step": int(fixed_h or H_FIXED), "h_from_ensemble": with_ensemble,
              "refresh_on_loss": play.refresh_on_loss,
              "truncation": dataclasses.asdict(upper.truncation), "ability_obs": nets["lower"][1]["obs_dim"] == 18,
              "itm_config": itm}
    extra = onnx_networks(upper, lower, with_ensemble) if onnx else {}
    path = write_bundle(out, nets, config, extra)
    read_bundle(path)                                  # what was written loads
    return path


__all__ = ["export_run", "lower_onnx", "onnx_networks"]

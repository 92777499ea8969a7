"""Lean inference of the two UQ-HRL layers: the networks' forward passes without SB3's ``predict``.

SB3's ``predict`` re-sets training mode, re-checks the observation against the space, converts it
to a tensor and back on every call; for one world (B = 1) and networks of two 64-unit layers that
wrapper, and torch's per-operation overhead, cost far more than the arithmetic. The decision time
of the paper (Ti., Sec. V-B) is dominated by it. This package runs the same forward passes in numpy:

- :class:`QNetForward`: the size-free Q-network of the upper layer
  (:class:`agents.upper.policies.SwarmQNetwork`: row encoder phi, masked mean/max context,
  scorer psi; invalid candidates get Q = -inf) and its greedy masked argmax (eqs. 2-4).
- :class:`ActorForward`: the MADDPG actors pi_beta^i(z^i) of the lower layer (eq. 15) with their
  sharing groups and action head (``"tanh"`` or ``"polar"``).

Both are built from a plain mapping ``name -> array`` (the module's ``state_dict`` names) and a
JSON-able ``spec`` (:meth:`QNetForward.spec`, :meth:`ActorForward.spec`): the pieces of the
pickle-free deployment bundle (:mod:`agents.deploy.bundle`: safetensors for the arrays, JSON
for the spec, ``swarm-hrl export`` writes it). Built from a live
module (:meth:`QNetForward.from_module`, :meth:`ActorForward.from_module`) the arrays are views
of the module's CPU parameters (no copy), so in-place updates (optimizer steps, ``load_state_dict``,
polyak averaging) are seen at once.

:func:`lean_upper` and :func:`lean_lower` take an SB3 model (or its policy) and return the numpy
forward after checking it against the module's own forward on a random probe (to float32
tolerance); where the module is not one this module knows (another activation, a GPU device, a
changed layer layout, a mismatch on the probe) they return :class:`TorchActorForward` /
:class:`TorchQForward`, which call the module's ``forward`` directly under
``torch.inference_mode`` -- still without SB3's wrapper, and correct for any later change of the
networks. Either way the result equals SB3's deterministic ``predict`` to float tolerance.

Why a numpy path beside torch and the bundle's ONNX graphs: per call at B = 1 it is 1.1-12x faster
than onnxruntime and 2.3-55x faster than the torch modules, and it needs numpy and safetensors
alone (``bench/inference_paths.py``; docs/performance.md, "Three inference paths").
"""

from __future__ import annotations

from typing import Any

import numpy as np

from agents.inference.actor import ActorForward
from agents.inference.ensemble import EnsembleVHat, lean_vhat
from agents.inference.qnet import QNetForward
from agents.inference.torch_forward import TorchActorForward, TorchQForward

__all__ = ["ActorForward", "EnsembleVHat", "QNetForward", "TorchActorForward", "TorchQForward", "lean_lower",
           "lean_upper", "lean_vhat"]


def _policy(model: Any) -> Any:
    return getattr(model, "policy", model)


def lean_upper(model: Any, check: bool = True, seed: int = 0) -> QNetForward | TorchQForward | None:
    """The lean forward of an IMVEDQN model or :class:`SwarmQPolicy` (None: not one).

    :param check: compare the numpy forward with the module's own on a random probe and fall back
        to :class:`TorchQForward` on a mismatch (a network changed since this module was written).
    """
    q_net = getattr(_policy(model), "q_net", None)
    if q_net is None or not hasattr(q_net, "q_values"):
        return None
    try:
        fwd: QNetForward | TorchQForward = QNetForward.from_module(q_net)
    except ValueError:
        return TorchQForward(q_net)
    if check:
        rng = np.random.default_rng(seed)
        cand = rng.normal(size=(3, 7, fwd.n_features)).astype(np.float32)
        mask = (rng.uniform(size=(3, 7)) > 0.3).astype(np.float32)
        mask[0] = 0.0
        ref = TorchQForward(q_net).q_values(cand, mask)
        got = fwd.q_values(cand, mask)
        finite = ~np.isinf(ref)
        if not (np.array_equal(finite, ~np.isinf(got)) and np.allclose(ref[finite], got[finite], rtol=1e-4, atol=1e-5)):
            return TorchQForward(q_net)
    return fwd


def lean_lower(model: Any, check: bool = True, seed: int = 0) -> ActorForward | TorchActorForward | None:
    """The lean forward of a MADDPG model or :class:`MADDPGPolicy` (None: not one).

    :param check: compare the numpy forward with the actor module's own forward on a random probe
        and fall back to :class:`TorchActorForward` on a mismatch.
    """
    pol = _policy(model)
    actor = getattr(pol, "actor", None)
    if actor is None or not hasattr(pol, "groups_for") or not hasattr(actor, "layers"):
        return None
    try:
        fwd: ActorForward | TorchActorForward = ActorForward.from_module(
            actor, pol.share_actor, pol.n_ability_levels, pol.n_agents)
    except (ValueError, AttributeError):
        return TorchActorForward(actor, pol.groups_for)
    if check:
        obs = np.random.default_rng(seed).normal(size=(2, pol.n_agents, pol.obs_dim)).astype(np.float32)
        obs[:, 0, 2:4] = 0.0                                  # a pursuer without a target (eq. 7 columns 2-3)
        ref = TorchActorForward(actor, pol.groups_for)(obs)
        got = fwd(obs)
        if ref.shape != got.shape or not np.allclose(ref, got, rtol=1e-4, atol=1e-5):
            return TorchActorForward(actor, pol.groups_for)
    return fwd

"""Numpy forward of the upper layer's size-free Q-network (:class:`agents.upper.policies.SwarmQNetwork`)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from agents.inference.kernels import ACT_CODE, KERNELS, compiled_kernels
from agents.inference.params import (
    ACTIVATIONS,
    LAYER_KEY,
    activate,
    activation_name,
    as_f32,
    param_arrays,
    spec_activation,
)


class QNetForward:
    """Numpy forward of :class:`~agents.upper.policies.SwarmQNetwork` (upper layer, paper IV-A).

    ``h_k = phi(row_k)``, ``c = [masked mean_k h_k, masked max_k h_k]``, ``Q(s, k) = psi([h_k, c])``;
    invalid candidates (``action_mask <= 0.5``) get -inf. psi's first layer is applied as
    ``h_k W_h + c W_c`` (the same sum as on the concatenation, without building it).

    :param params: ``encoder.<k>.weight`` (out, in), ``encoder.<k>.bias``, ``scorer.<k>.weight``,
        ``scorer.<k>.bias`` for the Linear layers (torch's ``state_dict`` names), float32.
    :param spec: ``{"kind": "swarm_q", "activation": "relu" | "tanh", "pooling": "meanmax" | "none"}``.
    """

    KIND = "swarm_q"

    def __init__(self, params: Mapping[str, np.ndarray], spec: Mapping[str, Any]) -> None:
        self.activation = spec_activation(spec, self.KIND, "relu", ACTIVATIONS.values())
        self.pooling = str(spec.get("pooling", "meanmax"))
        if self.pooling not in ("meanmax", "none"):
            raise ValueError(f"spec['pooling'] must be 'meanmax' or 'none', got {self.pooling!r}")
        layers: dict[str, dict[int, dict[str, np.ndarray]]] = {"encoder": {}, "scorer": {}}
        for name, arr in params.items():
            m = LAYER_KEY.match(name)
            if m is None or m["seq"] not in layers:
                raise ValueError(f"unexpected parameter {name!r} for a SwarmQNetwork")
            layers[m["seq"]].setdefault(int(m["idx"]), {})[m["kind"]] = as_f32(name, arr)
        self.params = dict(params)
        self.encoder = [self._linear(layers["encoder"], k, "encoder") for k in sorted(layers["encoder"])]
        scorer = [self._linear(layers["scorer"], k, "scorer") for k in sorted(layers["scorer"])]
        if not self.encoder or len(scorer) < 2:
            raise ValueError(f"a SwarmQNetwork needs encoder and scorer layers, got {sorted(params)}")
        d = self.encoder[-1][0].shape[1]
        w0, b0 = scorer[0]
        ctx = 2 * d if self.pooling == "meanmax" else 0
        if w0.shape[0] != d + ctx:
            raise ValueError(f"scorer.0 takes {w0.shape[0]} inputs, expected {d + ctx} (pooling {self.pooling!r})")
        chain = [w for w, _ in self.encoder]
        for k in range(1, len(chain)):
            if chain[k - 1].shape[1] != chain[k].shape[0]:
                raise ValueError(f"encoder sizes do not chain: {chain[k - 1].shape} then {chain[k].shape}")
        chain = [w for w, _ in scorer]
        for k in range(1, len(chain)):
            if chain[k - 1].shape[1] != chain[k].shape[0]:
                raise ValueError(f"scorer sizes do not chain: {chain[k - 1].shape} then {chain[k].shape}")
        if scorer[-1][0].shape[1] != 1:
            raise ValueError(f"the scorer must end in one output, got {scorer[-1][0].shape}")
        self.scorer_h, self.scorer_c, self.scorer_b = w0[:d], w0[d:], b0
        self.scorer_rest = scorer[1:]
        self.n_features = int(self.encoder[0][0].shape[0])
        # the compiled path reads the (out, in) arrays themselves (views of live parameters stay current)
        self._enc_w = tuple(np.ascontiguousarray(w.T) for w, _ in self.encoder)
        self._enc_b = tuple(np.ascontiguousarray(b) for _, b in self.encoder)
        self._sc_w = tuple(np.ascontiguousarray(w.T) for w, _ in scorer)
        self._sc_b = tuple(np.ascontiguousarray(b) for _, b in scorer)
        self.compiled = compiled_kernels() is not None

    @staticmethod
    def _linear(layers: dict[int, dict[str, np.ndarray]], k: int, seq: str) -> tuple[np.ndarray, np.ndarray]:
        ent = layers[k]
        if set(ent) != {"weight", "bias"}:
            raise ValueError(f"{seq}.{k} needs a weight and a bias, got {sorted(ent)}")
        w, b = ent["weight"], ent["bias"]
        if w.ndim != 2 or b.shape != (w.shape[0],):
            raise ValueError(f"{seq}.{k}: weight (out, in) and bias (out,) expected, got {w.shape}, {b.shape}")
        return w.T, b                                  # (in, out) view: x @ W.T as torch's Linear

    @classmethod
    def from_module(cls, q_net: Any) -> QNetForward:
        """From a live :class:`SwarmQNetwork` (views of its CPU parameters; ValueError otherwise)."""
        params = param_arrays(q_net)
        act = activation_name(q_net)
        if params is None or act is None:
            raise ValueError("QNetForward needs a CPU SwarmQNetwork with a ReLU or Tanh activation")
        return cls(params, {"kind": cls.KIND, "activation": act, "pooling": q_net.pooling})

    def spec(self) -> dict[str, Any]:
        """The JSON-able description that, with :attr:`params`, rebuilds this forward."""
        return {"kind": self.KIND, "activation": self.activation, "pooling": self.pooling,
                "n_features": self.n_features}

    def q_values(self, candidates: np.ndarray, action_mask: np.ndarray, check: bool = True) -> np.ndarray:
        """Q (n, J) float32, -inf on invalid candidates.

        :param candidates: (n, J, F) candidate rows (eq. 3). :param action_mask: (n, J), > 0.5 valid.
        :param check: check shapes and finiteness (off for rows built by
            :func:`swarm_gym.observe.alloc_features` from a finite engine state).
        """
        x = np.asarray(candidates, dtype=np.float32)
        mask = np.asarray(action_mask)
        if check:
            if x.ndim != 3 or x.shape[-1] != self.n_features:
                raise ValueError(f"candidates must have shape (n, J, {self.n_features}), got {x.shape}")
            if mask.shape != x.shape[:2]:
                raise ValueError(f"action_mask must have shape {x.shape[:2]}, got {mask.shape}")
            if not np.isfinite(x).all():
                raise ValueError("candidates contain NaN or inf")
        n, n_j, _ = x.shape
        valid = mask > 0.5
        if self.compiled:
            q = np.empty((n, n_j), np.float32)
            KERNELS["qnet"](np.ascontiguousarray(x), valid, self._enc_w, self._enc_b, self._sc_w, self._sc_b,
                             ACT_CODE[self.activation], self.pooling == "meanmax", q)
            if np.isnan(q).any():
                raise ValueError("Q-values contain NaN (non-finite weights or inputs)")
            return q
        h = x.reshape(n * n_j, -1)
        for w, b in self.encoder:
            h = activate(h @ w + b, self.activation)
        z = h @ self.scorer_h + self.scorer_b                            # (n J, d)
        if self.pooling == "meanmax":
            h3 = h.reshape(n, n_j, -1)
            m = valid[..., None]
            count = np.maximum(valid.sum(axis=1, dtype=np.float32), 1.0)[:, None]
            mean = np.where(m, h3, np.float32(0.0)).sum(axis=1) / count
            mx = np.where(m, h3, np.float32(-np.inf)).max(axis=1)
            mx[~np.isfinite(mx)] = 0.0
            ctx = np.concatenate([mean, mx], axis=1) @ self.scorer_c      # (n, d)
            z = (z.reshape(n, n_j, -1) + ctx[:, None, :]).reshape(n * n_j, -1)
        for w, b in self.scorer_rest:
            z = activate(z, self.activation) @ w + b
        q = np.where(valid, z.reshape(n, n_j), np.float32(-np.inf))
        if np.isnan(q).any():
            raise ValueError("Q-values contain NaN (non-finite weights or inputs)")
        return q

    def act(self, candidates: np.ndarray, action_mask: np.ndarray, check: bool = True) -> np.ndarray:
        """Greedy masked actions (n,) int64 (SB3's deterministic ``predict``)."""
        return np.argmax(self.q_values(candidates, action_mask, check), axis=1)

    def predict(self, observation: Mapping[str, np.ndarray], state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """SB3-style ``predict`` on SwarmAlloc-v0's Dict observation, (J, F) or (n, J, F) (greedy only)."""
        if not deterministic:
            raise ValueError("QNetForward.predict is greedy only: pass deterministic=True")
        cand, mask = np.asarray(observation["candidates"]), np.asarray(observation["action_mask"])
        if cand.ndim == 2:
            return self.act(cand[None], mask[None])[0], state
        return self.act(cand, mask), state

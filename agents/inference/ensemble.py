"""Numpy V-hat (eq. 20) of the upper layer's ensemble transition model, for H at decision time."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from agents.inference.params import LAYER_KEY, param_arrays, spec_activation


def _softplus(x: np.ndarray) -> np.ndarray:
    """torch's softplus (beta 1, threshold 20)."""
    return np.where(x > 20.0, x, np.log1p(np.exp(np.minimum(x, 20.0))))


def _silu(x: np.ndarray) -> np.ndarray:
    """x * sigmoid(x), with the sigmoid as (1 + tanh(x / 2)) / 2 (no overflow for large |x|)."""
    return x * (np.float32(0.5) + np.float32(0.5) * np.tanh(np.float32(0.5) * x))


_ENSEMBLE_ACTIVATIONS = {"SiLU": _silu, "ReLU": lambda x: np.maximum(x, np.float32(0.0)), "Tanh": np.tanh}


class EnsembleVHat:
    """Numpy V-hat of eq. 20 for the upper layer's transition model (the ensemble M_phi of eq. 16,
    :class:`agents.upper.world_model.UpperTransitionModel`), one number per decision.

    Per candidate row k the model input is ``[row_k, row_a, masked mean, masked max, 1{k = a}]``;
    the members' (mean, log-variance) come from the normalised input, the log-variance is soft-bounded
    as in PETS, the mixture variance of eq. 19 is averaged over outputs, and V-hat is its mean
    over the valid rows. Built on views of the module's parameters and running statistics.

    :param params: the ensemble's ``state_dict`` arrays (``body.<k>.weight`` (M, in, out),
        ``body.<k>.bias`` (M, 1, out), ``head.*``, ``min_logvar``, ``max_logvar``, ``count``,
        ``in_mean``, ``in_m2``, ``out_mean``, ``out_m2``).
    :param spec: ``{"kind": "ensemble_vhat", "activation": "SiLU" | "ReLU" | "Tanh"}``.
    """

    KIND = "ensemble_vhat"

    def __init__(self, params: Mapping[str, np.ndarray], spec: Mapping[str, Any]) -> None:
        self.activation = spec_activation(spec, self.KIND, "SiLU", _ENSEMBLE_ACTIVATIONS)
        self._act = _ENSEMBLE_ACTIVATIONS[self.activation]
        need = {"head.weight", "head.bias", "min_logvar", "max_logvar", "count", "in_mean", "in_m2", "out_mean",
                "out_m2"}
        missing = need - set(params)
        if missing:
            raise ValueError(f"ensemble parameters missing: {sorted(missing)}")
        body: dict[int, dict[str, np.ndarray]] = {}
        for name, arr in params.items():
            m = LAYER_KEY.match(name)
            if m is not None and m["seq"] == "body":
                body.setdefault(int(m["idx"]), {})[m["kind"]] = np.asarray(arr)
            elif name not in need:
                raise ValueError(f"unexpected parameter {name!r} for an ensemble")
        self.params = dict(params)
        self.layers = [(body[k]["weight"], body[k]["bias"]) for k in sorted(body)]
        self.layers.append((np.asarray(params["head.weight"]), np.asarray(params["head.bias"])))
        for w, b in self.layers:
            if w.ndim != 3 or b.shape != (w.shape[0], 1, w.shape[2]):
                raise ValueError(f"ensemble layers need weight (M, in, out) and bias (M, 1, out), "
                                 f"got {w.shape}, {b.shape}")
        self.input_dim = int(self.layers[0][0].shape[1])
        self.output_dim = int(np.asarray(params["min_logvar"]).shape[-1])
        self.n_features = (self.input_dim - 1) // 4

    @classmethod
    def from_module(cls, upper_model: Any) -> EnsembleVHat:
        """From a live UpperTransitionModel (views of its CPU parameters; ValueError otherwise)."""
        ens = getattr(upper_model, "ensemble", None)
        params = None if ens is None else param_arrays(ens)
        acts = [type(m).__name__ for m in getattr(ens, "body", []) if not hasattr(m, "weight")]
        if params is None or len(set(acts)) != 1:
            raise ValueError("EnsembleVHat needs a CPU UpperTransitionModel with one activation")
        return cls(params, {"kind": cls.KIND, "activation": acts[0]})

    def spec(self) -> dict[str, Any]:
        return {"kind": self.KIND, "activation": self.activation, "n_features": self.n_features}

    def __call__(self, candidates: np.ndarray, action_mask: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """V-hat (n,) float32 for decisions (candidates (n, J, F), action_mask (n, J), actions (n,))."""
        cand = np.asarray(candidates, dtype=np.float32)
        n, n_j, f = cand.shape
        if f != self.n_features:
            raise ValueError(f"candidates must have {self.n_features} features, got {f}")
        if not np.isfinite(cand).all():
            raise ValueError("candidates contain NaN or inf")
        p = self.params
        valid = np.asarray(action_mask) > 0.5
        m = valid[..., None]
        mean = np.where(m, cand, np.float32(0.0)).sum(1) / np.maximum(valid.sum(1, keepdims=True), 1).astype(np.float32)
        mx = np.where(m, cand, np.float32(-np.inf)).max(1)
        mx[~np.isfinite(mx)] = 0.0
        a = np.asarray(actions).reshape(-1).astype(np.int64)
        x = np.empty((n, n_j, self.input_dim), np.float32)
        x[..., :f] = cand
        x[..., f:2 * f] = cand[np.arange(n), a][:, None]
        x[..., 2 * f:3 * f] = mean[:, None]
        x[..., 3 * f:4 * f] = mx[:, None]
        x[..., 4 * f] = np.arange(n_j)[None] == a[:, None]
        count = np.float32(max(float(p["count"]), 1.0))
        h = (x.reshape(1, n * n_j, -1) - p["in_mean"]) / np.maximum(np.sqrt(p["in_m2"] / count), np.float32(1e-6))
        for k, (w, b) in enumerate(self.layers):
            h = np.matmul(h, w) + b
            if k < len(self.layers) - 1:
                h = self._act(h)
        mu, logvar = h[..., :self.output_dim], h[..., self.output_dim:]
        lo, hi = p["min_logvar"], p["max_logvar"]
        logvar = hi - _softplus(hi - logvar)
        logvar = lo + _softplus(logvar - lo)
        mu_mean = mu.mean(0)
        var = np.maximum((np.exp(logvar) + mu * mu).mean(0) - mu_mean * mu_mean, np.float32(0.0))
        v_rows = var.mean(-1).reshape(n, n_j)
        return ((v_rows * valid).sum(1) / np.maximum(valid.sum(1), 1)).astype(np.float32)


def lean_vhat(upper_model: Any, check: bool = True, seed: int = 0) -> EnsembleVHat | None:
    """The numpy V-hat of an UpperTransitionModel, checked against its ``uncertainty`` on a random
    probe (to float32 tolerance); None when the module is not one this knows or the probe differs."""
    try:
        fwd = EnsembleVHat.from_module(upper_model)
    except (ValueError, AttributeError):
        return None
    if check:
        import torch as th

        rng = np.random.default_rng(seed)
        cand = rng.normal(size=(3, 6, fwd.n_features)).astype(np.float32)
        mask = (rng.uniform(size=(3, 6)) > 0.3).astype(np.float32)
        mask[:, 0] = 1.0
        act = np.zeros(3, dtype=np.int64)
        with th.no_grad():
            ref = upper_model.uncertainty(th.as_tensor(cand), th.as_tensor(mask), th.as_tensor(act)).cpu().numpy()
        if not np.allclose(fwd(cand, mask, act), ref, rtol=1e-4, atol=1e-6):
            return None
    return fwd

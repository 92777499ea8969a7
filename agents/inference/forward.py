"""Lean inference of the two UQ-HRL layers: the networks' forward passes without SB3's ``predict``.

SB3's ``predict`` re-sets training mode, re-checks the observation against the space, converts it
to a tensor and back on every call; for one world (B = 1) and networks of two 64-unit layers that
wrapper, and torch's per-operation overhead, cost far more than the arithmetic. The decision time
of the paper (Ti., Sec. V-B) is dominated by it. This module runs the same forward passes in numpy:

- :class:`QNetForward`: the size-free Q-network of the upper layer
  (:class:`agents.upper.policies.SwarmQNetwork`: row encoder phi, masked mean/max context,
  scorer psi; invalid candidates get Q = -inf) and its greedy masked argmax (eqs. 2-4).
- :class:`ActorForward`: the MADDPG actors pi_beta^i(z^i) of the lower layer (eq. 15) with their
  sharing groups and action head (``"tanh"`` or ``"polar"``).

Both are built from a plain mapping ``name -> array`` (the module's ``state_dict`` names) and a
JSON-able ``spec`` (:meth:`QNetForward.spec`, :meth:`ActorForward.spec`): the pieces of a
pickle-free deployment format (safetensors for the arrays, JSON for the spec). Built from a live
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
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from typing import Any

import numpy as np

#: actor heads the numpy forward implements (agents.lower.policies.MultiAgentActor.head)
ACTION_HEADS = ("tanh", "polar", "residual")
#: activations the numpy forward implements, by torch class name
ACTIVATIONS = {"ReLU": "relu", "Tanh": "tanh"}
_LAYER_KEY = re.compile(r"^(?P<seq>[a-z_]+)\.(?P<idx>\d+)\.(?P<kind>weight|bias)$")


def _activate(x: np.ndarray, name: str) -> np.ndarray:
    if name == "relu":
        return np.maximum(x, 0.0, out=x)
    if name == "tanh":
        return np.tanh(x, out=x)
    raise ValueError(f"activation must be one of {sorted(ACTIVATIONS.values())}, got {name!r}")


def _spec_activation(spec: Mapping[str, Any], kind: str, default: str, allowed: Any) -> str:
    """Check ``spec["kind"]`` and return its activation name, which must be in ``allowed``."""
    if spec.get("kind") != kind:
        raise ValueError(f"spec['kind'] must be {kind!r}, got {spec.get('kind')!r}")
    activation = str(spec.get("activation", default))
    if activation not in allowed:
        raise ValueError(f"spec['activation'] must be one of {sorted(allowed)}, got {activation!r}")
    return activation


def _as_f32(name: str, a: Any) -> np.ndarray:
    arr = np.asarray(a)
    if arr.dtype != np.float32:
        raise ValueError(f"parameter {name!r} must be float32, got {arr.dtype}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"parameter {name!r} contains NaN or inf")
    return arr


def _param_arrays(module: Any) -> dict[str, np.ndarray] | None:
    """The module's parameters and buffers as numpy views (shared memory), None if not on the CPU."""
    out = {}
    for name, t in module.state_dict(keep_vars=True).items():
        if t.device.type != "cpu":
            return None
        out[name] = t.detach().numpy()
    return out


def _activation_name(module: Any) -> str | None:
    cls = getattr(module, "activation_fn", None) or type(getattr(module, "activation", None))
    return ACTIVATIONS.get(getattr(cls, "__name__", ""))


_KERNELS: dict[str, Any] = {}
#: reassociation only (vectorised dot products); no assumption about NaN or inf, which the masks use
_FAST = {"reassoc", "contract", "nsz"}


def _kernels() -> dict[str, Any] | None:
    """The compiled forwards (numba, ``cache=True``; one call per batch instead of one numpy call
    per operation), None when numba does not import. They read the weight arrays in place, so
    views of live parameters stay current. Accumulation order differs from BLAS (float32 rounding)."""
    if "qnet" not in _KERNELS:
        try:
            from numba import njit
        except ImportError:
            _KERNELS["qnet"] = None
            return None

        @njit(cache=True, fastmath=_FAST)
        def linear(w, b, x, act):  # pragma: no cover - compiled
            """act(W x + b) for W (out, in) (torch's Linear layout); act 0 none, 1 relu, 2 tanh."""
            out = np.empty(w.shape[0], np.float32)
            for o in range(w.shape[0]):
                acc = np.float32(0.0)
                for i in range(w.shape[1]):
                    acc += w[o, i] * x[i]
                acc += b[o]
                if act == 1:
                    acc = max(acc, np.float32(0.0))
                elif act == 2:
                    acc = np.tanh(acc)
                out[o] = acc
            return out

        @njit(cache=True, fastmath=_FAST)
        def qnet(x, valid, enc_w, enc_b, sc_w, sc_b, act, meanmax, q):  # pragma: no cover - compiled
            n, n_j = x.shape[0], x.shape[1]
            n_enc, n_sc = len(enc_w), len(sc_w)
            d = enc_w[n_enc - 1].shape[0]
            h = np.zeros((n_j, d), np.float32)
            w0, b0 = sc_w[0], sc_b[0]
            for b in range(n):
                count = 0
                for j in range(n_j):
                    if valid[b, j]:
                        cur = x[b, j].copy()
                        for k in range(n_enc):
                            cur = linear(enc_w[k], enc_b[k], cur, act)
                        h[j] = cur
                        count += 1
                ctx_proj = b0.copy()                         # psi's first layer on the pooled context
                if meanmax:
                    ctx = np.zeros(2 * d, np.float32)
                    mx = np.full(d, -np.inf, np.float32)
                    for j in range(n_j):
                        if valid[b, j]:
                            for c in range(d):
                                ctx[c] += h[j, c]
                                mx[c] = max(mx[c], h[j, c])
                    for c in range(d):
                        ctx[c] = ctx[c] / np.float32(max(count, 1))
                        ctx[d + c] = mx[c] if count > 0 else np.float32(0.0)
                    for o in range(w0.shape[0]):
                        acc = np.float32(0.0)
                        for i in range(2 * d):
                            acc += w0[o, d + i] * ctx[i]
                        ctx_proj[o] += acc
                for j in range(n_j):
                    if not valid[b, j]:
                        q[b, j] = -np.inf
                        continue
                    cur = np.empty(w0.shape[0], np.float32)
                    for o in range(w0.shape[0]):
                        acc = np.float32(0.0)
                        for i in range(d):
                            acc += w0[o, i] * h[j, i]
                        cur[o] = acc + ctx_proj[o]
                    for k in range(1, n_sc):
                        if act == 1:
                            cur = np.maximum(cur, np.float32(0.0))
                        else:
                            cur = np.tanh(cur)
                        cur = linear(sc_w[k], sc_b[k], cur, 0)
                    q[b, j] = cur[0]

        @njit(cache=True)
        def stacked(x, groups, ws, bs, act, out):  # pragma: no cover - compiled
            """Rows of x (M, in) through the (G, in, out) layers of their group (act between layers)."""
            n_l = len(ws)
            for r in range(x.shape[0]):
                g = groups[r]
                cur = x[r].copy()
                for k in range(n_l):
                    w, bias = ws[k], bs[k]
                    nxt = bias[g].copy()
                    for i in range(w.shape[1]):
                        xi = cur[i]
                        if xi != 0.0:
                            for o in range(w.shape[2]):
                                nxt[o] += xi * w[g, i, o]
                    if k < n_l - 1:
                        if act == 1:
                            nxt = np.maximum(nxt, np.float32(0.0))
                        else:
                            nxt = np.tanh(nxt)
                    cur = nxt
                out[r] = cur

        @njit(cache=True)
        def residual(obs, x, speed, heading, out):  # pragma: no cover - compiled
            """The residual head (float32, as :func:`agents.lower.heads.residual_action`)."""
            one, two, pi = np.float32(1.0), np.float32(2.0), np.float32(math.pi)
            for r in range(x.shape[0]):
                rx, ry = obs[r, 2], obs[r, 3]
                if rx == 0.0 and ry == 0.0:
                    out[r, 0], out[r, 1] = -one, np.float32(0.0)
                    continue
                psi = np.arctan2(ry, rx) / pi
                a0 = one - speed * np.tanh(x[r, 0])
                out[r, 0] = min(max(a0, -one), one)
                out[r, 1] = np.remainder(psi + heading * np.tanh(x[r, 1]) + one, two) - one

        _KERNELS.update(qnet=qnet, stacked=stacked, residual=residual)
    return _KERNELS if _KERNELS.get("qnet") is not None else None


_ACT_CODE = {"relu": 1, "tanh": 2}


# --------------------------------------------------------------------------------------------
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
        self.activation = _spec_activation(spec, self.KIND, "relu", ACTIVATIONS.values())
        self.pooling = str(spec.get("pooling", "meanmax"))
        if self.pooling not in ("meanmax", "none"):
            raise ValueError(f"spec['pooling'] must be 'meanmax' or 'none', got {self.pooling!r}")
        layers: dict[str, dict[int, dict[str, np.ndarray]]] = {"encoder": {}, "scorer": {}}
        for name, arr in params.items():
            m = _LAYER_KEY.match(name)
            if m is None or m["seq"] not in layers:
                raise ValueError(f"unexpected parameter {name!r} for a SwarmQNetwork")
            layers[m["seq"]].setdefault(int(m["idx"]), {})[m["kind"]] = _as_f32(name, arr)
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
        self.compiled = _kernels() is not None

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
        params = _param_arrays(q_net)
        act = _activation_name(q_net)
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
            _KERNELS["qnet"](np.ascontiguousarray(x), valid, self._enc_w, self._enc_b, self._sc_w, self._sc_b,
                             _ACT_CODE[self.activation], self.pooling == "meanmax", q)
            if np.isnan(q).any():
                raise ValueError("Q-values contain NaN (non-finite weights or inputs)")
            return q
        h = x.reshape(n * n_j, -1)
        for w, b in self.encoder:
            h = _activate(h @ w + b, self.activation)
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
            z = _activate(z, self.activation) @ w + b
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


class ActorForward:
    """Numpy forward of MADDPG's :class:`~agents.lower.policies.MultiAgentActor` (eq. 15).

    Every layer holds the weights of G actors, ``(G, in, out)``; slot n of a swarm of N pursuers
    uses group ``groups_for(N)[n]`` (per pursuer, per ability level ``n % L``, or one for all).

    :param params: ``layers.<k>.weight`` (G, in, out), ``layers.<k>.bias`` (G, out) (and an
        optional ``groups`` buffer, ignored: the groups follow from the spec), float32.
    :param spec: ``{"kind": "maddpg_actor", "activation": "relu" | "tanh", "action_head":
        "tanh" | "polar", "share_actor": "per_agent" | "level" | "all", "n_ability_levels": L,
        "n_agents": I of the training swarm}``.
    """

    KIND = "maddpg_actor"

    def __init__(self, params: Mapping[str, np.ndarray], spec: Mapping[str, Any]) -> None:
        self.activation = _spec_activation(spec, self.KIND, "relu", ACTIVATIONS.values())
        self.action_head = str(spec.get("action_head", "tanh"))
        if self.action_head not in ACTION_HEADS:
            raise ValueError(f"spec['action_head'] must be one of {ACTION_HEADS}, got {self.action_head!r}")
        rs = spec.get("residual_scale", (1.0, 0.5))
        self.residual_scale = (float(rs[0]), float(rs[1]))
        self.share_actor = str(spec.get("share_actor", "level"))
        if self.share_actor not in ("per_agent", "level", "all"):
            raise ValueError(f"spec['share_actor'] must be 'per_agent', 'level' or 'all', got {self.share_actor!r}")
        self.n_ability_levels = int(spec.get("n_ability_levels", 5))
        self.n_agents = int(spec["n_agents"]) if "n_agents" in spec else None
        layers: dict[int, dict[str, np.ndarray]] = {}
        for name, arr in params.items():
            if name == "groups":
                continue
            m = _LAYER_KEY.match(name)
            if m is None or m["seq"] != "layers":
                raise ValueError(f"unexpected parameter {name!r} for a MultiAgentActor")
            layers.setdefault(int(m["idx"]), {})[m["kind"]] = _as_f32(name, arr)
        if not layers:
            raise ValueError("an actor needs at least one layer")
        self.params = dict(params)
        self.layers: list[tuple[np.ndarray, np.ndarray]] = []
        for k in sorted(layers):
            ent = layers[k]
            if set(ent) != {"weight", "bias"}:
                raise ValueError(f"layers.{k} needs a weight and a bias, got {sorted(ent)}")
            w, b = ent["weight"], ent["bias"]
            if w.ndim != 3 or b.shape != (w.shape[0], w.shape[2]):
                raise ValueError(f"layers.{k}: weight (G, in, out) and bias (G, out) expected, "
                                 f"got {w.shape}, {b.shape}")
            if self.layers and self.layers[-1][0].shape[2] != w.shape[1]:
                raise ValueError(f"layer sizes do not chain: {self.layers[-1][0].shape} then {w.shape}")
            self.layers.append((w, b))
        self.n_groups = int(self.layers[0][0].shape[0])
        expected = {"all": 1, "level": self.n_ability_levels, "per_agent": self.n_agents}[self.share_actor]
        if expected is not None and self.n_groups != expected:
            raise ValueError(f"share_actor={self.share_actor!r} needs {expected} weight sets, got {self.n_groups}")
        out = self.layers[-1][0].shape[2]
        want = {"polar": 3, "residual": 2}.get(self.action_head)
        if want is not None and out != want:
            raise ValueError(f"action_head={self.action_head!r} needs {want} outputs, got {out}")
        self.obs_dim = int(self.layers[0][0].shape[1])
        if self.action_head == "residual" and self.obs_dim < 4:
            raise ValueError(f"action_head='residual' reads the target columns 2-3 of eq. 7, obs_dim is {self.obs_dim}")
        self.act_dim = 2 if self.action_head == "polar" else int(out)
        self._groups: dict[int, np.ndarray] = {}
        self._row_groups: dict[tuple[int, int], np.ndarray] = {}
        self._act_code = _ACT_CODE[self.activation]
        self._rs32 = (np.float32(self.residual_scale[0]), np.float32(self.residual_scale[1]))
        self._ws = tuple(np.ascontiguousarray(w) for w, _ in self.layers)
        self._bs = tuple(np.ascontiguousarray(b) for _, b in self.layers)
        self.compiled = _kernels() is not None

    @classmethod
    def from_module(cls, actor: Any, share_actor: str, n_ability_levels: int, n_agents: int) -> ActorForward:
        """From a live MultiAgentActor (views of its CPU parameters; ValueError otherwise)."""
        params = _param_arrays(actor)
        act = _activation_name(actor)
        if params is None or act is None:
            raise ValueError("ActorForward needs a CPU MultiAgentActor with a ReLU or Tanh activation")
        return cls(params, {"kind": cls.KIND, "activation": act, "action_head": actor.action_head,
                            "residual_scale": list(getattr(actor, "residual_scale", (1.0, 0.5))),
                            "share_actor": share_actor, "n_ability_levels": n_ability_levels, "n_agents": n_agents})

    def spec(self) -> dict[str, Any]:
        """The JSON-able description that, with :attr:`params`, rebuilds this forward."""
        out = {"kind": self.KIND, "activation": self.activation, "action_head": self.action_head,
               "share_actor": self.share_actor, "n_ability_levels": self.n_ability_levels, "obs_dim": self.obs_dim,
               "act_dim": self.act_dim}
        if self.action_head == "residual":
            out["residual_scale"] = list(self.residual_scale)
        if self.n_agents is not None:
            out["n_agents"] = self.n_agents
        return out

    def groups_for(self, n: int) -> np.ndarray:
        """Group of each of ``n`` slots (as :meth:`MADDPGPolicy.groups_for`)."""
        g = self._groups.get(n)
        if g is None:
            if self.share_actor == "per_agent":
                if self.n_agents is not None and n != self.n_agents:
                    raise ValueError(f"share_actor='per_agent' has {self.n_agents} actors; got {n} agents")
                g = np.arange(n)
            elif self.share_actor == "level":
                g = np.arange(n) % self.n_ability_levels
            else:
                g = np.zeros(n, dtype=np.int64)
            self._groups[n] = g
        return g

    def __call__(self, obs: np.ndarray, check: bool = True) -> np.ndarray:
        """Actions (n, N, act_dim) float32 in [-1, 1] for observations (n, N, obs_dim) (or (N, obs_dim)).

        :param check: check the shape and finiteness (off for observations built by
            :func:`swarm_gym.observe.lower_observation` from a finite engine state).
        """
        x = np.asarray(obs, dtype=np.float32)
        single = x.ndim == 2
        if single:
            x = x[None]
        if check:
            if x.ndim != 3 or x.shape[-1] != self.obs_dim:
                raise ValueError(f"observation must have shape (n, N, {self.obs_dim}), got {np.shape(obs)}")
            if not np.isfinite(x).all():
                raise ValueError("observation contains NaN or inf")
        n, n_slots, _ = x.shape
        groups = self.groups_for(n_slots)
        if self.compiled:
            h = np.empty((n * n_slots, self._ws[-1].shape[2]), np.float32)
            flat = np.ascontiguousarray(x).reshape(n * n_slots, -1)
            _KERNELS["stacked"](flat, self._rows_groups(n, n_slots), self._ws, self._bs, self._act_code, h)
            if self.action_head == "residual":                  # the head in the same compiled pass
                out = np.empty((n * n_slots, 2), np.float32)
                _KERNELS["residual"](flat, h, self._rs32[0], self._rs32[1], out)
                out = out.reshape(n, n_slots, 2)
                return out[0] if single else out
            return self._head(x, h.reshape(n, n_slots, -1), single)
        identity = self.share_actor == "per_agent"
        if identity:
            h = x.transpose(1, 0, 2)                                     # (N, n, in): slot n, its own weights
        else:
            h = x.reshape(1, n * n_slots, -1)                            # every group on every row, then pick
            rows = np.arange(n * n_slots)
            g_rows = np.tile(groups, n)
        last = len(self.layers) - 1
        for k, (w, b) in enumerate(self.layers):
            if identity:
                h = np.matmul(h, w) + b[:, None, :]
            else:
                if self.n_groups == 1:
                    h = h @ w + b[:, None, :]                            # (1, M, out)
                else:
                    h = np.matmul(h, w)[g_rows, rows] + b[g_rows]       # (M, out)
                    h = h[None]
            if k < last:
                h = _activate(h, self.activation)
        h = h.transpose(1, 0, 2) if identity else h.reshape(n, n_slots, -1)
        return self._head(x, h, single)

    def _rows_groups(self, n: int, n_slots: int) -> np.ndarray:
        g = self._row_groups.get((n, n_slots))
        if g is None:
            g = self._row_groups[(n, n_slots)] = np.tile(self.groups_for(n_slots), n).astype(np.int64)
        return g

    def _head(self, x: np.ndarray, h: np.ndarray, single: bool) -> np.ndarray:
        """Actions in [-1, 1] from the last layer's outputs (the module's ``head``)."""
        if self.action_head == "polar":
            out = np.stack([np.tanh(h[..., 0]), np.arctan2(h[..., 2], h[..., 1]) / np.float32(math.pi)], axis=-1)
        elif self.action_head == "residual":
            out = self._residual(x, np.tanh(h))
        else:
            out = np.tanh(h)
        out = out.astype(np.float32, copy=False)
        return out[0] if single else out

    def _residual(self, obs: np.ndarray, c: np.ndarray) -> np.ndarray:
        """The ``"residual"`` head: straight-line pursuit towards the target of eq. 7's columns 2-3
        plus the bounded correction ``c`` (as :func:`agents.lower.heads.residual_action`)."""
        speed, heading = self.residual_scale
        rel = obs[..., 2:4]
        has = (rel != 0.0).any(axis=-1)
        psi = np.arctan2(rel[..., 1], rel[..., 0]) / np.float32(math.pi)
        a0 = np.clip(np.float32(1.0) - np.float32(speed) * c[..., 0], -1.0, 1.0)
        a1 = np.remainder(psi + np.float32(heading) * c[..., 1] + np.float32(1.0), np.float32(2.0)) - np.float32(1.0)
        out = np.stack([a0, a1], axis=-1)
        out[~has] = (-1.0, 0.0)
        return out

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """SB3-style ``predict`` (the actors are deterministic; exploration noise is the algorithm's)."""
        return self(observation), state


# --------------------------------------------------------------------------------------------
def _softplus(x: np.ndarray) -> np.ndarray:
    """torch's softplus (beta 1, threshold 20)."""
    return np.where(x > 20.0, x, np.log1p(np.exp(np.minimum(x, 20.0))))


def _silu(x: np.ndarray) -> np.ndarray:
    """x * sigmoid(x), with the sigmoid as (1 + tanh(x / 2)) / 2 (no overflow for large |x|)."""
    return x * (np.float32(0.5) + np.float32(0.5) * np.tanh(np.float32(0.5) * x))


_ENSEMBLE_ACTIVATIONS = {"SiLU": _silu, "ReLU": lambda x: np.maximum(x, np.float32(0.0)), "Tanh": np.tanh}


class EnsembleVHat:
    """Numpy V-hat of eq. 20 for the upper layer's transition model (the ensemble M_phi of eq. 16,
    :class:`agents.upper.imve_dqn.UpperTransitionModel`), one number per decision.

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
        self.activation = _spec_activation(spec, self.KIND, "SiLU", _ENSEMBLE_ACTIVATIONS)
        self._act = _ENSEMBLE_ACTIVATIONS[self.activation]
        need = {"head.weight", "head.bias", "min_logvar", "max_logvar", "count", "in_mean", "in_m2", "out_mean",
                "out_m2"}
        missing = need - set(params)
        if missing:
            raise ValueError(f"ensemble parameters missing: {sorted(missing)}")
        body: dict[int, dict[str, np.ndarray]] = {}
        for name, arr in params.items():
            m = _LAYER_KEY.match(name)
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
        params = None if ens is None else _param_arrays(ens)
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


# --------------------------------------------------------------------------------------------
class TorchQForward:
    """The Q-network's own ``forward`` under ``torch.inference_mode`` (no SB3 wrapper): the fallback
    of :func:`lean_upper` for networks the numpy forward does not know."""

    def __init__(self, q_net: Any) -> None:
        import torch as th

        self.th, self.q_net = th, q_net
        self.device = next(q_net.parameters()).device

    def q_values(self, candidates: np.ndarray, action_mask: np.ndarray) -> np.ndarray:
        th = self.th
        x = np.asarray(candidates, dtype=np.float32)
        if x.ndim != 3 or not np.isfinite(x).all():
            raise ValueError(f"candidates must be finite, shape (n, J, F), got {x.shape}")
        was = self.q_net.training
        self.q_net.train(False)
        try:
            with th.inference_mode():
                obs = {"candidates": th.as_tensor(x, device=self.device),
                       "action_mask": th.as_tensor(np.asarray(action_mask, dtype=np.float32), device=self.device)}
                return self.q_net(obs).cpu().numpy()
        finally:
            self.q_net.train(was)

    def act(self, candidates: np.ndarray, action_mask: np.ndarray, check: bool = True) -> np.ndarray:
        return np.argmax(self.q_values(candidates, action_mask), axis=1)


class TorchActorForward:
    """The actor module's own ``forward(obs, groups)`` under ``torch.inference_mode`` (no SB3
    wrapper): the fallback of :func:`lean_lower`."""

    def __init__(self, actor: Any, groups_for: Any) -> None:
        import torch as th

        self.th, self.actor, self._groups_for = th, actor, groups_for
        self.device = next(actor.parameters()).device
        self._groups: dict[int, Any] = {}

    def __call__(self, obs: np.ndarray, check: bool = True) -> np.ndarray:
        th = self.th
        x = np.asarray(obs, dtype=np.float32)
        single = x.ndim == 2
        if single:
            x = x[None]
        if x.ndim != 3 or not np.isfinite(x).all():
            raise ValueError(f"observation must be finite, shape (n, N, D), got {np.shape(obs)}")
        n = x.shape[1]
        if n not in self._groups:
            self._groups[n] = th.as_tensor(self._groups_for(n), device=self.device)
        was = self.actor.training
        self.actor.train(False)
        try:
            with th.inference_mode():
                out = self.actor(th.as_tensor(x, device=self.device), self._groups[n]).cpu().numpy()
        finally:
            self.actor.train(was)
        return out[0] if single else out


# --------------------------------------------------------------------------------------------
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

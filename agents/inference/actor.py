"""Numpy forward of the lower layer's MADDPG actors (:class:`agents.lower.policies.MultiAgentActor`)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from agents.common.sharing import ACTION_HEADS, SHARE_MODES, actor_groups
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
from swarm_gym.observe import POS_SCALE
from swarm_gym.policies import heading_action, lead_point
from swarm_gym.rewards import route_intercept, unit

#: the interception teacher's parameters (``agents.lower.teachers.InterceptPursuit.FIELDS``), which
#: the ``"intercept"`` head's spec carries as plain floats
TEACHER_FIELDS = ("target_x", "target_y", "half_x", "half_y", "on_route", "chase_range", "avoid_gain",
                  "zone_obstacle", "zone_neighbour")


def _repulsion(rel: np.ndarray, radius: float) -> np.ndarray:
    d2 = np.sum(rel * rel, axis=-1, keepdims=True)
    near = (d2 < radius * radius) & (d2 > 1e-12)
    return np.where(near, -rel / np.maximum(d2, 1e-12), 0.0)


def intercept_teacher(obs: np.ndarray, p: Mapping[str, float]) -> np.ndarray:
    """The interception teacher's action (``agents.lower.teachers.InterceptPursuit``, whose
    arithmetic this repeats step for step: this package may not import the lower layer) from eq. 7
    observations (..., N, D >= 12), float64 inside, float32 (..., N, 2) out (eq. 8)."""
    o = np.asarray(obs, dtype=np.float64)
    pos = o[..., 0:2] * np.array([p["half_x"], p["half_y"]])
    rel = o[..., 2:4] * POS_SCALE
    foot, along, lateral, route_len = route_intercept(pos, pos + rel, np.array([p["target_x"], p["target_y"]]))
    dist = np.sqrt(np.sum(rel * rel, axis=-1))
    icpt = (along > 0.0) & (along < route_len) & (dist > p["chase_range"]) & (lateral > p["on_route"])
    heading = unit(np.where(icpt[..., None], foot - pos, lead_point(rel, o[..., 10:12])))
    if p["avoid_gain"] > 0.0:
        rep = _repulsion(o[..., 6:8] * POS_SCALE, 2.0 * p["zone_obstacle"])
        rep = rep + _repulsion(o[..., 4:6] * POS_SCALE, 2.0 * p["zone_neighbour"])
        heading = unit(heading + p["avoid_gain"] * rep)
    return heading_action(heading, np.any(o[..., 2:4] != 0.0, axis=-1))


def teacher_spec(value: Any) -> dict[str, float]:
    """The ``teacher`` entry of an intercept head's spec, checked (ValueError naming the field)."""
    if not isinstance(value, Mapping) or set(value) != set(TEACHER_FIELDS):
        raise ValueError(f"spec['teacher'] must map exactly {', '.join(TEACHER_FIELDS)} to numbers, got {value!r}")
    out: dict[str, float] = {}
    for name in TEACHER_FIELDS:
        v = value[name]
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise ValueError(f"spec['teacher'][{name!r}] must be a finite number, got {v!r}")
        out[name] = float(v)
    return out


class ActorForward:
    """Numpy forward of MADDPG's :class:`~agents.lower.policies.MultiAgentActor` (eq. 15).

    Every layer holds the weights of G actors, ``(G, in, out)``; slot n of a swarm of N pursuers
    uses group ``groups_for(N)[n]`` (per pursuer, per ability level ``n % L``, or one for all).

    :param params: ``layers.<k>.weight`` (G, in, out), ``layers.<k>.bias`` (G, out) (and an
        optional ``groups`` buffer, ignored: the groups follow from the spec), float32.
    :param spec: ``{"kind": "maddpg_actor", "activation": "relu" | "tanh", "action_head":
        "tanh" | "polar" | "residual" | "intercept", "share_actor": "per_agent" | "level" | "all",
        "n_ability_levels": L, "n_agents": I of the training swarm}``, with ``"residual_scale":
        [speed, heading]`` for the residual and intercept heads and ``"teacher": {field: float}``
        (:data:`TEACHER_FIELDS`) for the intercept head (eq. 8 actions around the interception
        teacher's, :func:`intercept_teacher`).
    """

    KIND = "maddpg_actor"

    def __init__(self, params: Mapping[str, np.ndarray], spec: Mapping[str, Any]) -> None:
        self.activation = spec_activation(spec, self.KIND, "relu", ACTIVATIONS.values())
        self.action_head = str(spec.get("action_head", "tanh"))
        if self.action_head not in ACTION_HEADS:
            raise ValueError(f"spec['action_head'] must be one of {ACTION_HEADS}, got {self.action_head!r}")
        rs = spec.get("residual_scale", (1.0, 0.5))
        self.residual_scale = (float(rs[0]), float(rs[1]))
        self.teacher = teacher_spec(spec.get("teacher")) if self.action_head == "intercept" else None
        self.share_actor = str(spec.get("share_actor", "level"))
        if self.share_actor not in SHARE_MODES:
            raise ValueError(f"spec['share_actor'] must be one of {SHARE_MODES}, got {self.share_actor!r}")
        self.n_ability_levels = int(spec.get("n_ability_levels", 5))
        self.n_agents = int(spec["n_agents"]) if "n_agents" in spec else None
        layers: dict[int, dict[str, np.ndarray]] = {}
        for name, arr in params.items():
            if name == "groups":
                continue
            m = LAYER_KEY.match(name)
            if m is None or m["seq"] != "layers":
                raise ValueError(f"unexpected parameter {name!r} for a MultiAgentActor")
            layers.setdefault(int(m["idx"]), {})[m["kind"]] = as_f32(name, arr)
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
        want = {"polar": 3, "residual": 2, "intercept": 2}.get(self.action_head)
        if want is not None and out != want:
            raise ValueError(f"action_head={self.action_head!r} needs {want} outputs, got {out}")
        self.obs_dim = int(self.layers[0][0].shape[1])
        if self.action_head == "residual" and self.obs_dim < 4:
            raise ValueError(f"action_head='residual' reads the target columns 2-3 of eq. 7, obs_dim is {self.obs_dim}")
        if self.action_head == "intercept" and self.obs_dim < 12:
            raise ValueError(f"action_head='intercept' reads eq. 7's columns 0-11, obs_dim is {self.obs_dim}")
        self.act_dim = 2 if self.action_head == "polar" else int(out)
        self._groups: dict[int, np.ndarray] = {}
        self._row_groups: dict[tuple[int, int], np.ndarray] = {}
        self._act_code = ACT_CODE[self.activation]
        self._rs32 = (np.float32(self.residual_scale[0]), np.float32(self.residual_scale[1]))
        self._teacher64 = np.array([self.teacher[k] for k in TEACHER_FIELDS]) if self.teacher else np.zeros(0)
        self._ws = tuple(np.ascontiguousarray(w) for w, _ in self.layers)
        self._bs = tuple(np.ascontiguousarray(b) for _, b in self.layers)
        self.compiled = compiled_kernels() is not None

    @classmethod
    def from_module(cls, actor: Any, share_actor: str, n_ability_levels: int, n_agents: int) -> ActorForward:
        """From a live MultiAgentActor (views of its CPU parameters; ValueError otherwise)."""
        params = param_arrays(actor)
        act = activation_name(actor)
        if params is None or act is None:
            raise ValueError("ActorForward needs a CPU MultiAgentActor with a ReLU or Tanh activation")
        spec = {"kind": cls.KIND, "activation": act, "action_head": actor.action_head,
                "residual_scale": list(getattr(actor, "residual_scale", (1.0, 0.5))),
                "share_actor": share_actor, "n_ability_levels": n_ability_levels, "n_agents": n_agents}
        if actor.action_head == "intercept":
            spec["teacher"] = dict(actor.teacher)
        return cls(params, spec)

    def spec(self) -> dict[str, Any]:
        """The JSON-able description that, with :attr:`params`, rebuilds this forward."""
        out = {"kind": self.KIND, "activation": self.activation, "action_head": self.action_head,
               "share_actor": self.share_actor, "n_ability_levels": self.n_ability_levels, "obs_dim": self.obs_dim,
               "act_dim": self.act_dim}
        if self.action_head in ("residual", "intercept"):
            out["residual_scale"] = list(self.residual_scale)
        if self.teacher is not None:
            out["teacher"] = dict(self.teacher)
        if self.n_agents is not None:
            out["n_agents"] = self.n_agents
        return out

    def groups_for(self, n: int) -> np.ndarray:
        """Group of each of ``n`` slots (as :meth:`MADDPGPolicy.groups_for`)."""
        g = self._groups.get(n)
        if g is None:
            g = actor_groups(self.share_actor, n, self.n_ability_levels, n if self.n_agents is None else self.n_agents)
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
            KERNELS["stacked"](flat, self._rows_groups(n, n_slots), self._ws, self._bs, self._act_code, h)
            if self.action_head in ("residual", "intercept"):   # the head in the same compiled pass
                out = np.empty((n * n_slots, 2), np.float32)
                if self.teacher is None:
                    KERNELS["residual"](flat, h, self._rs32[0], self._rs32[1], out)
                else:
                    KERNELS["intercept"](flat, h, self._teacher64, POS_SCALE, self._rs32[0], self._rs32[1], out)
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
                h = activate(h, self.activation)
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
        elif self.action_head == "intercept":
            out = self._intercept(x, np.tanh(h))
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

    def _intercept(self, obs: np.ndarray, c: np.ndarray) -> np.ndarray:
        """The ``"intercept"`` head: the interception teacher's action plus the bounded correction
        ``c`` (as :func:`agents.lower.heads.intercept_action`, float32)."""
        assert self.teacher is not None
        base = intercept_teacher(obs, self.teacher)
        speed, heading = self._rs32
        a0 = np.clip(base[..., 0] - speed * c[..., 0], np.float32(-1.0), np.float32(1.0))
        a1 = base[..., 1] + heading * c[..., 1]
        wrap = np.abs(a1) > 1.0
        a1[wrap] = np.remainder(a1[wrap] + np.float32(1.0), np.float32(2.0)) - np.float32(1.0)
        out = np.stack([a0, a1], axis=-1)
        out[~(obs[..., 2:4] != 0.0).any(axis=-1)] = (-1.0, 0.0)
        return out

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """SB3-style ``predict`` (the actors are deterministic; exploration noise is the algorithm's)."""
        return self(observation), state

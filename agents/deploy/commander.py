"""SwarmCommander: a deployment bundle driving a real swarm, numpy in and out (paper Sec. VI).

``SwarmCommander.load(BUNDLE).act(pursuer_positions, evader_positions, obstacle_positions, ...)``
returns each pursuer's velocity command and the allocation in force, as the trained
:class:`~agents.hrl.policy.HierarchicalPolicy` would in the simulator: the positions and velocities
are written into a one-world :class:`~swarm_gym.engine.SwarmEngine` of the bundle's scenario, whose
observation builders (eqs. 3, 7) feed the bundle's numpy forwards; H comes from the ensemble's
V-hat through eq. 21 (or is fixed), the allocation is refreshed when a target leaves play if the
run was cross-trained so, and the commander keeps the allocation schedule between calls (one call
per control step). Nothing here imports SB3 or torch: a robot needs numpy, safetensors
and this package.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from agents.deploy.bundle import Bundle, read_bundle
from agents.hrl.policy import HFn, HierarchicalPolicy
from swarm_gym.constants import H_FIXED
from swarm_gym.engine import SwarmEngine
from swarm_gym.scenario import resolve
from swarm_gym.validation import check_int


def truncated_h(v_hat: np.ndarray, omega3: float, h_base: float, h_min: int, h_max: int, **_: Any) -> np.ndarray:
    """Eq. 21 in numpy: H = floor(-omega_3 V-hat + H_base) in [H_min, H_max] (as
    :func:`agents.upper.truncation.interaction_step`, without its torch import)."""
    v = np.asarray(v_hat, dtype=np.float64)
    if np.isnan(v).any():
        raise ValueError("v_hat contains NaN")
    return np.clip(np.floor(-omega3 * v + h_base), h_min, h_max).astype(np.int64)


def bundle_settings(bundle: Bundle) -> tuple[int | None, bool]:
    """How the bundle's run played its layers: (fixed H, or None for H from the ensemble by eq. 21;
    re-allocate when an allocated evader leaves play).

    Read from the bundle's ``config.json``: ``h_from_ensemble`` and ``interaction_step``, and
    ``refresh_on_loss`` (the run's ``end_on_loss``; for a bundle written before that key, the
    ``end_on_loss`` of its ``itm_config``, else off). ValueError naming the key when one is not of
    its type.
    """
    cfg = bundle.config
    where = f"{bundle.path}/config.json"
    itm = cfg.get("itm_config") or {}
    refresh = cfg.get("refresh_on_loss", itm.get("end_on_loss", False) if isinstance(itm, dict) else False)
    if not isinstance(refresh, bool):
        raise ValueError(f"{where}: refresh_on_loss must be true or false, got {refresh!r}")
    if not isinstance(cfg.get("h_from_ensemble", False), bool):
        raise ValueError(f"{where}: h_from_ensemble must be true or false, got {cfg['h_from_ensemble']!r}")
    if cfg.get("h_from_ensemble"):
        return None, refresh
    return check_int(f"{where}: interaction_step", cfg.get("interaction_step", H_FIXED)), refresh


def bundle_h_fn(bundle: Bundle) -> HFn:
    """H by eq. 21 from the bundle's ensemble: V-hat (eq. 20) of the round's last decision through
    :func:`truncated_h` with the run's truncation constants (as
    :func:`~agents.hrl.policy.ensemble_h_fn` does for the SB3 model)."""
    if "ensemble" not in bundle.forwards:
        raise ValueError(f"{bundle.path}: h_from_ensemble is set but the bundle has no ensemble network")
    vhat, trunc = bundle.forward("ensemble"), dict(bundle.config["truncation"])

    def h_fn(obs: dict[str, np.ndarray], action: np.ndarray) -> np.ndarray:
        return truncated_h(vhat(obs["candidates"], obs["action_mask"], action), **trunc)

    return h_fn


def bundle_policy(bundle: Bundle) -> HierarchicalPolicy:
    """The bundle's two layers as a :class:`HierarchicalPolicy` (numpy forwards), played as the run
    played them (:func:`bundle_settings`: H by eq. 21 from the ensemble's V-hat, or fixed;
    re-allocation on a lost target if the run was cross-trained so)."""
    fixed_h, refresh = bundle_settings(bundle)
    return HierarchicalPolicy(bundle.forward("upper"), bundle.forward("lower"),
                              interaction_step=H_FIXED if fixed_h is None else fixed_h,
                              h_fn=bundle_h_fn(bundle) if fixed_h is None else None,
                              ability_obs=bool(bundle.config.get("ability_obs", False)), refresh_on_loss=refresh,
                              lean=False)


class SwarmCommander:
    """Both layers of a bundle, acting on one swarm's measured state.

    :param bundle: a loaded bundle (:func:`agents.deploy.bundle.read_bundle`).
    """

    def __init__(self, bundle: Bundle) -> None:
        cfg = bundle.config
        self.bundle = bundle
        self.scenario = resolve(cfg.get("scenario", "V10"), **dict(cfg.get("overrides", {})))
        self.policy = bundle_policy(bundle)
        self.engine = SwarmEngine(self.scenario, n_worlds=1)
        self.reset()

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> SwarmCommander:
        """From a bundle folder (``swarm-hrl export``); BundleError if it is missing, damaged or edited."""
        return cls(read_bundle(path))

    def reset(self) -> None:
        """A new engagement: forget the allocation schedule."""
        self.engine.p_active[:] = True
        self.engine.e_active[:] = True
        self.engine.outcome[:] = 0
        self.engine.t[:] = 0
        self.engine.e_captured[:] = False
        self.engine.e_arrived[:] = False
        self.policy.reset(self.engine)

    def _set(self, name: str, value: Any, shape: tuple[int, ...], dtype: Any = np.float64) -> np.ndarray:
        arr = np.asarray(value, dtype=dtype)
        if arr.shape != shape:
            raise ValueError(f"{name} must have shape {shape} (scenario {self.scenario.name}), got {arr.shape}")
        if arr.dtype != bool and not np.isfinite(arr).all():
            raise ValueError(f"{name} contains NaN or inf")
        return arr

    def _position(self, name: str, value: Any, n: int) -> np.ndarray:
        """(n, 2) positions inside the arena of eq. 0, x in [-D1/2, D1/2] and y in [-D2/2, D2/2]
        (the engine keeps every agent there: a position outside is a frame or unit error, not a
        state the layers were trained on)."""
        arr = self._set(name, value, (n, 2))
        hx, hy = self.scenario.half_extent
        out = np.flatnonzero((np.abs(arr[:, 0]) > hx) | (np.abs(arr[:, 1]) > hy))
        if out.size:
            i = int(out[0])
            raise ValueError(f"{name}[{i}] = ({arr[i, 0]:g}, {arr[i, 1]:g}) is outside the arena of scenario "
                             f"{self.scenario.name}: x in [{-hx:g}, {hx:g}], y in [{-hy:g}, {hy:g}] metres "
                             f"({out.size} of {n} outside)")
        return arr

    def act(self, pursuer_positions: Any, evader_positions: Any, obstacle_positions: Any,
            pursuer_velocities: Any = None, evader_velocities: Any = None, obstacle_velocities: Any = None,
            pursuer_active: Any = None, evader_active: Any = None, evader_captured: Any = None,
            evader_arrived: Any = None, step: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """One control step's commands.

        :param pursuer_positions: (I, 2) metres, the arena frame of the scenario: x in
            [-D1/2, D1/2], y in [-D2/2, D2/2] (``scenario.half_extent``); a position outside is a
            ValueError naming the field and the bounds.
        :param evader_positions: (J, 2). :param obstacle_positions: (K, 2).
        :param pursuer_velocities: (I, 2) m/s (default zero); likewise for evaders and obstacles.
        :param pursuer_active: (I,) bool, pursuers still in play (default all); likewise for evaders
            (an evader captured or arrived is inactive).
        :param evader_captured, evader_arrived: (J,) bool, the evaders captured and those that
            reached the target so far (default none): the score that the extended candidate rows
            show the upper layer (``swarm_gym.observe_ext``).
        :param step: control steps since the engagement began, the clock of the extended rows
            (default: the calls of :meth:`act` since :meth:`reset`).
        :return: (velocity commands (I, 2) m/s, allocation (I,) int, the evader each pursuer
            pursues, -1 for none).
        """
        e, c = self.engine, self.scenario
        n_i, n_j, n_k = c.n_pursuers, c.n_evaders, c.n_obstacles
        e.p_pos[0] = self._position("pursuer_positions", pursuer_positions, n_i)
        e.e_pos[0] = self._position("evader_positions", evader_positions, n_j)
        e.o_pos[0] = self._position("obstacle_positions", obstacle_positions, n_k)
        zeros = np.zeros
        e.p_vel[0] = self._set("pursuer_velocities", zeros((n_i, 2)) if pursuer_velocities is None
                               else pursuer_velocities, (n_i, 2))
        e.e_vel[0] = self._set("evader_velocities", zeros((n_j, 2)) if evader_velocities is None
                               else evader_velocities, (n_j, 2))
        e.o_vel[0] = self._set("obstacle_velocities", zeros((n_k, 2)) if obstacle_velocities is None
                               else obstacle_velocities, (n_k, 2))
        e.p_active[0] = True if pursuer_active is None else self._set("pursuer_active", pursuer_active, (n_i,), bool)
        e.e_active[0] = True if evader_active is None else self._set("evader_active", evader_active, (n_j,), bool)
        e.e_captured[0] = False if evader_captured is None else self._set("evader_captured", evader_captured,
                                                                          (n_j,), bool)
        e.e_arrived[0] = False if evader_arrived is None else self._set("evader_arrived", evader_arrived, (n_j,), bool)
        if step is not None:
            e.t[0] = check_int("step", step, minimum=0)
        e.outcome[0] = 0
        vel, alloc = self.policy.step(e)
        e.t[0] += 1
        return vel[0], alloc[0]


__all__ = ["SwarmCommander", "bundle_h_fn", "bundle_policy", "bundle_settings", "truncated_h"]

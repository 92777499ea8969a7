"""SwarmCommander refuses a position outside the arena with one line naming the field and the
arena's bounds (a frame or unit error, not a state the layers were trained on)."""

from __future__ import annotations

import numpy as np
import pytest

from agents.deploy.commander import SwarmCommander


def test_commander_rejects_positions_outside_the_arena_naming_the_field_and_bounds(itm_bundle):
    c = SwarmCommander.load(itm_bundle)
    s = c.scenario
    hx, hy = s.half_extent
    inside = {"pursuer_positions": np.zeros((s.n_pursuers, 2)), "evader_positions": np.zeros((s.n_evaders, 2)),
              "obstacle_positions": np.zeros((s.n_obstacles, 2))}
    inside["pursuer_positions"][0] = (hx, -hy)                      # the boundary is in the arena
    c.act(**inside)
    for field, corner in (("pursuer_positions", (hx + 0.5, 0.0)), ("evader_positions", (0.0, -hy - 1.0)),
                          ("obstacle_positions", (-100.0, 3.0))):
        bad = {k: v.copy() for k, v in inside.items()}
        bad[field][1] = corner
        with pytest.raises(ValueError) as exc:
            c.act(**bad)
        assert str(exc.value) == (f"{field}[1] = ({corner[0]:g}, {corner[1]:g}) is outside the arena of scenario "
                                  f"{s.name}: x in [{-hx:g}, {hx:g}], y in [{-hy:g}, {hy:g}] metres (1 of "
                                  f"{len(bad[field])} outside)")

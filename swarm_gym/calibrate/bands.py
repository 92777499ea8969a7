"""The design bands, and the search for a capture-radius scale inside them, as pure functions.

The band checks read a table of :class:`~swarm_gym.calibrate.runner.CalibrationRow`; the search
(:func:`bisect_scale`, :func:`choose_scale`) takes the function that scores a scale, so that it
runs no game itself (``swarm_gym.calibrate.fit`` hands it one that plays the fixed instances).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

from swarm_gym.calibrate.registry import reference_policies

if TYPE_CHECKING:
    from swarm_gym.calibrate.runner import CalibrationRow

#: the floor: pursuers that never move (not a contender for "strongest")
FLOOR = "stand-still"
#: design bands of the strongest scripted policy's win rate, by obstacle count; the floor's ceiling
BANDS: dict[int, tuple[float, float]] = {4: (0.60, 0.80), 8: (0.55, 0.85)}
FLOOR_MAX = 0.10
#: the fit aims at the band's centre, searching scales in this range
FIT_TARGET = 0.70
FIT_RANGE = (0.2, 1.0)

#: a scale's score: (win rate on the instances, on their first subset, the policy that wins it)
Rates = tuple[float, float, str]


def strongest(rows: Sequence[CalibrationRow]) -> dict[str, CalibrationRow]:
    """Per scenario, the row of the strongest scripted policy (highest win rate; the floor and the
    references of :func:`~swarm_gym.calibrate.registry.reference_policies` excluded)."""
    best: dict[str, CalibrationRow] = {}
    for r in rows:
        if r.policy != FLOOR and r.policy not in reference_policies() and (
                r.scenario not in best or r.win_rate > best[r.scenario].win_rate):
            best[r.scenario] = r
    return best


def band_violations(rows: Sequence[CalibrationRow]) -> list[str]:
    """The design bands checked on a table: a list of violations (empty when all hold).

    The strongest scripted policy wins 60-80% with 4 obstacles, 55-85% with 8 (other obstacle
    counts are not banded); the floor (stand-still) wins at most 10%.
    """
    out = []
    for r in rows:
        if r.policy == FLOOR and r.win_rate > FLOOR_MAX:
            out.append(f"{FLOOR} at {r.scenario}: {r.win_rate:.0%} > {FLOOR_MAX:.0%}")
    for s, r in strongest(rows).items():
        lo, hi = BANDS.get(r.n_obstacles, (0.0, 1.0))
        if not lo <= r.win_rate <= hi:
            out.append(f"strongest ({r.policy}) at {s}: {r.win_rate:.0%} outside [{lo:.0%}, {hi:.0%}]")
    return out


def fit_band(n_obstacles: int) -> tuple[float, float]:
    """The band that the fit holds a preset with ``n_obstacles`` obstacles to (4's where unbanded)."""
    return BANDS[n_obstacles if n_obstacles in BANDS else 4]


def in_band(rates: Rates, band: tuple[float, float]) -> bool:
    """Both win rates of ``rates`` (the instances' and their subset's) lie in ``band``."""
    lo, hi = band
    return lo <= rates[0] <= hi and lo <= rates[1] <= hi


def bisect_scale(score: Callable[[float], Rates], band: tuple[float, float], iterations: int = 12,
                 tolerance: float = 0.03) -> dict[float, Rates]:
    """Every scale tried, with its score, by the search for a scale in ``band``.

    ``score`` grows with the scale. Scale 1 (the paper's radii) comes first and ends the search
    when it is in band; otherwise the bisection on :data:`FIT_RANGE` aims at :data:`FIT_TARGET`
    (scales rounded to 1e-3) and stops after ``iterations``, at a scale already tried, or once a
    scale is in band within ``tolerance`` of the target.
    """
    tried = {1.0: score(1.0)}
    if in_band(tried[1.0], band):
        return tried
    lo, hi = FIT_RANGE
    for _ in range(iterations):
        mid = round((lo + hi) / 2, 3)
        if mid in tried:
            break
        tried[mid] = score(mid)
        if in_band(tried[mid], band) and abs(tried[mid][0] - FIT_TARGET) <= tolerance:
            break
        lo, hi = (mid, hi) if tried[mid][0] < FIT_TARGET else (lo, mid)
    return tried


def choose_scale(tried: dict[float, Rates], band: tuple[float, float]) -> float | None:
    """Of the scales tried, 1 if it is in band, else the one in band closest to :data:`FIT_TARGET`
    (the smaller of a tie); None when none is in band."""
    if 1.0 in tried and in_band(tried[1.0], band):
        return 1.0
    good = [s for s in tried if in_band(tried[s], band)]
    return min(good, key=lambda s: (abs(tried[s][0] - FIT_TARGET), s)) if good else None

"""The calibration table as text: GitHub Markdown for the documents, CSV for the data."""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Sequence
from dataclasses import asdict, fields

from swarm_gym.calibrate.bands import strongest
from swarm_gym.calibrate.runner import CalibrationRow
from swarm_gym.io import atomic_write_text


def to_markdown(rows: Sequence[CalibrationRow]) -> str:
    """The table as GitHub Markdown: one line per scenario (with its capture-radius scale and time
    limit), one column per policy: W.R. [95% Wilson CI] (captured fraction / arrived fraction /
    collisions per episode), the strongest in bold. Rows of several families or obstacle counts
    give one titled table each."""
    groups = list(dict.fromkeys((r.family, r.n_obstacles) for r in rows))
    if len(groups) > 1:
        return "\n".join(f"{fam} presets, {k} obstacles:\n\n" +
                         _markdown_table([r for r in rows if (r.family, r.n_obstacles) == (fam, k)])
                         for fam, k in groups)
    return _markdown_table(rows)


def _markdown_table(rows: Sequence[CalibrationRow]) -> str:
    pols = list(dict.fromkeys(r.policy for r in rows))
    scen = list(dict.fromkeys(r.scenario for r in rows))
    cell = {(r.scenario, r.policy): r for r in rows}
    head = "| scenario | rho_c scale | T_l | n | " + " | ".join(pols) + " |"
    lines = [head, "|---|---|---|---|" + "---|" * len(pols)]
    best = {s: r.policy for s, r in strongest(rows).items()}
    for s in scen:
        first = next(cell[(s, p)] for p in pols if (s, p) in cell)
        cells = []
        for p in pols:
            r = cell.get((s, p))
            text = "" if r is None else (f"{r.win_rate:.0%} [{r.ci_low:.0%}, {r.ci_high:.0%}] "
                                         f"({r.captured_fraction:.2f} / {r.arrived_fraction:.2f} / {r.collisions:.0f})")
            cells.append(f"**{text}**" if r is not None and best.get(s) == p else text)
        lines.append(f"| {s} | {first.capture_radius_scale:g} | {first.max_steps} | {first.n_instances} | "
                     + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def to_csv(rows: Sequence[CalibrationRow]) -> str:
    """The table as CSV: one line per row, the columns :class:`CalibrationRow`'s fields."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=[f.name for f in fields(CalibrationRow)], lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow(asdict(r))
    return buf.getvalue()


def write_table(rows: Sequence[CalibrationRow], path: str | os.PathLike) -> None:
    """Write the table as CSV (``.csv``) or Markdown (anything else), atomically."""
    text = to_csv(rows) if str(path).lower().endswith(".csv") else to_markdown(rows)
    atomic_write_text(path, text)

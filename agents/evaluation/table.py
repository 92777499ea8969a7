"""The one Markdown table writer of the evaluation tables (hierarchy, upper layer, lower layer)."""

from __future__ import annotations

from collections.abc import Iterable, Sequence


def markdown_table(headers: Sequence[str], rows: Iterable[Sequence[object]], right_align: bool = False) -> list[str]:
    """The lines of a Markdown table: a header, the separator, one line per row.

    :param right_align: right-align every column but the first (numeric columns).
    """
    rows = [list(map(str, row)) for row in rows]
    for k, row in enumerate(rows):
        if len(row) != len(headers):
            raise ValueError(f"row {k} has {len(row)} cells, the header {len(headers)}")
    sep = ["---"] + ["---:" if right_align else "---"] * (len(headers) - 1)
    return ["| " + " | ".join(headers) + " |", "|" + "|".join(sep) + "|", *("| " + " | ".join(r) + " |" for r in rows)]

"""agents.evaluation.table: the one Markdown table writer."""

from __future__ import annotations

import pytest

from agents.evaluation.table import markdown_table


def test_markdown_table_lines():
    assert markdown_table(["a", "b", "c"], [[1, "x", 2.5]]) == ["| a | b | c |", "|---|---|---|", "| 1 | x | 2.5 |"]
    assert markdown_table(["a", "b"], [], right_align=True) == ["| a | b |", "|---|---:|"]


def test_markdown_table_rejects_ragged_rows():
    with pytest.raises(ValueError, match="row 1 has 1 cells, the header 2"):
        markdown_table(["a", "b"], [[1, 2], [3]])

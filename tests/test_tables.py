"""The result tables of README.md and docs/ are the committed result files' (bench/tables.py):
a marked block that differs from what ``python -m bench.tables`` writes fails here."""

from __future__ import annotations

from pathlib import Path

import pytest

from bench import tables
from bench.tables import ROOT, TableError, heldout, render, stale


def test_every_marked_table_matches_the_result_files():
    changed = stale(ROOT)
    assert not changed, f"stale tables in {sorted(map(str, changed))}: run python -m bench.tables"


def test_the_readme_and_the_calibration_page_quote_the_result_files():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert "<!-- table:heldout -->\n" in readme
    calibration = (ROOT / "docs" / "calibration.md").read_text(encoding="utf-8")
    for n in (1, 2, 3, 4):
        assert f"<!-- table:results/calibration/table.md#{n} -->\n" in calibration


HELDOUT = """# V10

1000 instances from seed 20000.

| policy | W.R. % per seed | W.R. % pooled | minus it |
|---|---|---|---|
| full method | 1 / 2 / 3 | {full} | |
| expert_system | | {expert} | +1 |
"""


def _root(tmp_path: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(text, encoding="utf-8")
    (tmp_path / "docs").mkdir(exist_ok=True)
    return tmp_path


def test_a_stale_block_is_found_and_rewritten(tmp_path):
    root = _root(tmp_path, {"results/x/t.md": "intro\n\n| a | b |\n|---|---|\n| 1 | 2 |\n\nafter\n",
                            "docs/page.md": "text\n<!-- table:results/x/t.md#1 -->\n| a | b |\n|---|---|\n| 1 | 3 |\n"
                                            "<!-- /table:results/x/t.md#1 -->\nmore\n",
                            "README.md": "no tables\n"})
    changed = stale(root)
    assert list(changed) == [Path("docs/page.md")]
    assert "| 1 | 2 |\n<!-- /table" in changed[Path("docs/page.md")]
    assert render(changed[Path("docs/page.md")], root, Path("docs/page.md")) == changed[Path("docs/page.md")]


def test_a_missing_heldout_file_is_a_dash_and_a_new_one_fills_it(tmp_path, monkeypatch):
    monkeypatch.setattr(tables, "HELDOUT_ROWS", (("full", (("results/l/full_{size}.md", "full method"),)),))
    root = _root(tmp_path, {"results/l/full_V10.md": HELDOUT.format(full="92.3", expert="68.7")})
    row = heldout(root, Path("README.md")).splitlines()[2]
    assert row == f"| full | [92.3](results/l/full_V10.md) | {tables.NOT_MEASURED} | {tables.NOT_MEASURED} |"
    assert "(../results/l/full_V10.md)" in heldout(root, Path("docs/results.md"))   # links from where it is written
    _root(tmp_path, {"results/l/full_V20.md": HELDOUT.format(full="80.0", expert="50.0")})
    assert heldout(root, Path("README.md")).splitlines()[2].endswith("| [80.0](results/l/full_V20.md) |")


def test_heldout_sources_must_agree_and_be_heldout(tmp_path, monkeypatch):
    monkeypatch.setattr(tables, "HELDOUT_ROWS", (("expert", (("results/a_{size}.md", "expert_system"),
                                                              ("results/b_{size}.md", "expert_system"))),))
    root = _root(tmp_path, {"results/a_V10.md": HELDOUT.format(full="1", expert="68.7"),
                            "results/b_V10.md": HELDOUT.format(full="1", expert="68.8")})
    with pytest.raises(TableError, match="disagree"):
        heldout(root, Path("README.md"))
    (root / "results/b_V10.md").write_text(HELDOUT.format(full="1", expert="68.7").replace("20000", "10000"))
    with pytest.raises(TableError, match="not a held-out measurement"):
        heldout(root, Path("README.md"))


@pytest.mark.parametrize("text, message", [
    ("<!-- table:nothing -->\n<!-- /table:nothing -->\n", "unknown table"),
    ("<!-- table:results/none.md#1 -->\n<!-- /table:results/none.md#1 -->\n", "no such result file"),
    ("<!-- table:results/x.md#3 -->\n<!-- /table:results/x.md#3 -->\n", "has 1 table"),
    ("<!-- table:results/x.md#1 -->\nno end\n", "without its closing"),
])
def test_a_bad_marker_is_an_error(tmp_path, text, message):
    root = _root(tmp_path, {"results/x.md": "| a |\n|---|\n"})
    with pytest.raises(TableError, match=message):
        render(text, root, Path("README.md"))


def test_a_marker_quoted_inside_a_sentence_is_not_a_block(tmp_path):
    text = "Write `<!-- table:NAME -->` on a line of its own.\n"
    assert render(text, tmp_path, Path("README.md")) == text

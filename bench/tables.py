"""The result tables of README.md and docs/, written from the committed result files.

``python -m bench.tables`` rewrites every marked block of README.md and docs/**/*.md, each marker a
line of its own::

    <!-- table:NAME -->
    ...generated, do not edit...
    <!-- /table:NAME -->

``python -m bench.tables --check`` writes nothing and exits 1 naming each block that differs from
what the files under results/ give (``tests/test_tables.py`` runs the same check).

NAME is either

- a result file and the number of a table in it, ``results/calibration/table.md#2``: that table,
  copied line for line (a table is a run of lines that start with ``|``; ``#1`` is the first), or a
  CSV file, ``results/bench/itm_batched.csv``, written out as one Markdown table; or
- one of :data:`BUILT`, a table put together from several files: ``heldout``, the held-out W.R.
  of every method at V10, V15 and V20 (README's one results table).

So a new result reaches the docs by committing its file and adding a marker; a cell of ``heldout``
without a file shows "—" (not yet measured) and fills in once the file named in
:data:`HELDOUT_ROWS` is committed. How to add a results file: docs/results.md.
"""

from __future__ import annotations

import argparse
import csv
import os
import re
import sys
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: a marker is a line of its own (so that a page may quote one inside a sentence)
OPENING = re.compile(r"^<!-- table:(\S+) -->$", re.M)
MARKER = re.compile(r"^<!-- table:(?P<name>\S+) -->\n(?P<body>.*?)^<!-- /table:(?P=name) -->$", re.S | re.M)

#: the sizes of the held-out table, its columns
HELDOUT_SIZES = ("V10", "V15", "V20")
#: what every held-out source file must say it measured
HELDOUT_INSTANCES = "1000 instances from seed 20000"
_FULL = "results/learning/full_method_{size}.md"
_IMITATION = "results/learning/imitation_{size}_from_{size}_teacher.md"
#: the held-out table's rows: the label shown, and where its cells come from: (file, with {size} for
#: the column's size; the first column of the row in that file's table). A cell takes the row's
#: "W.R. % pooled" from every listed file that exists; two files that disagree are an error.
HELDOUT_ROWS: tuple[tuple[str, tuple[tuple[str, str], ...]], ...] = (
    ("**UQ-HRL, the full method**", ((_FULL, "full method"),)),
    ("its pre-trained layers (before cross-training)", ((_FULL, "pre-trained layers"),)),
    ("HRL/IMVE (the full method without IMVE)", ((_FULL, "noIMVE"),)),
    ("the full method's models played at a fixed H = 13", ((_FULL, "full method played at H = 13"),)),
    ("the full method on the paper's candidate rows", ((_FULL, "paper"),)),
    ("its pre-trained layers on the paper's rows", ((_FULL, "paper, pre-trained layers"),)),
    ("phase 1 alone: the imitated upper layer over the interception teacher",
     ((_IMITATION, "imitated upper + teacher"),)),
    ("end-to-end DRL", ()),
    ("`threshold_intercept` (our scripted reference)",
     ((_FULL, "threshold_intercept"), (_IMITATION, "threshold_intercept"))),
    ("expert system", ((_FULL, "expert_system"), (_IMITATION, "expert_system"))),
    ("heuristic", ((_FULL, "heuristic"), (_IMITATION, "heuristic"))),
    ("game theory", ((_FULL, "game_theory"), (_IMITATION, "game_theory"))),
)
NOT_MEASURED = "—"


class TableError(ValueError):
    """A marker that names no table, or a result file that does not give it."""


def tables_of(text: str) -> list[list[str]]:
    """Every Markdown table of ``text``: each a list of its lines, right-stripped."""
    out: list[list[str]] = []
    current: list[str] = []
    for line in text.splitlines():
        if line.lstrip().startswith("|"):
            current.append(line.rstrip())
        elif current:
            out.append(current)
            current = []
    if current:
        out.append(current)
    return out


def cells(line: str) -> list[str]:
    """The cells of one table line, stripped."""
    return [c.strip() for c in line.strip().strip("|").split("|")]


def _read(root: Path, rel: str) -> str:
    path = root / rel
    if not path.is_file():
        raise TableError(f"{rel}: no such result file")
    return path.read_text(encoding="utf-8")


def file_table(root: Path, spec: str) -> str:
    """``FILE.md#N`` (the N-th table, 1-based) or ``FILE.csv`` (all of it), as Markdown lines."""
    rel, _, index = spec.partition("#")
    text = _read(root, rel)
    if rel.endswith(".csv"):
        if index:
            raise TableError(f"{spec}: a CSV file is one table; name it without '#'")
        rows = list(csv.reader(text.splitlines()))
        if not rows:
            raise TableError(f"{rel}: empty")
        lines = ["| " + " | ".join(rows[0]) + " |", "|" + "---|" * len(rows[0])]
        lines += ["| " + " | ".join(r) + " |" for r in rows[1:]]
        return "\n".join(lines)
    if not index.isdigit() or int(index) < 1:
        raise TableError(f"{spec}: name a table of a Markdown file by its number, FILE.md#1")
    found = tables_of(text)
    if int(index) > len(found):
        raise TableError(f"{spec}: {rel} has {len(found)} table(s)")
    return "\n".join(found[int(index) - 1])


def pooled_wr(root: Path, rel: str, row: str) -> str | None:
    """The "W.R. % pooled" of ``row`` in the held-out file ``rel``; None where the file is not there
    or does not measure that row (a report without the variant, e.g. no ``noIMVE`` run yet)."""
    if not (root / rel).is_file():
        return None
    text = _read(root, rel)
    if HELDOUT_INSTANCES not in text:
        raise TableError(f"{rel}: not a held-out measurement (it does not say '{HELDOUT_INSTANCES}')")
    for table in tables_of(text):
        head = cells(table[0])
        if "W.R. % pooled" not in head:
            continue
        col = head.index("W.R. % pooled")
        for line in table[2:]:
            row_cells = cells(line)
            if row_cells[0] == row:
                if not row_cells[col]:
                    raise TableError(f"{rel}: row '{row}' has no pooled W.R.")
                return row_cells[col]
    return None


def heldout(root: Path, doc: Path) -> str:
    """The held-out W.R. of every method at :data:`HELDOUT_SIZES`; each number links to its file
    (relative to ``doc``, the file the table is written into)."""
    lines = ["| method | " + " | ".join(HELDOUT_SIZES) + " |", "|---|" + "---|" * len(HELDOUT_SIZES)]
    for label, sources in HELDOUT_ROWS:
        row = [label]
        for size in HELDOUT_SIZES:
            found = {}
            for pattern, name in sources:
                rel = pattern.format(size=size)
                value = pooled_wr(root, rel, name)
                if value is not None:
                    found[rel] = value
            if len(set(found.values())) > 1:
                raise TableError(f"{label} at {size}: the result files disagree: {found}")
            if found:
                rel, value = next(iter(found.items()))
                link = Path(os.path.relpath(root / rel, (root / doc).parent)).as_posix()
                row.append(f"[{value}]({link})")
            else:
                row.append(NOT_MEASURED)
        lines.append("| " + " | ".join(row) + " |")
    lines += ["", f"W.R. %, pooled over each file's training seeds, on the {HELDOUT_INSTANCES} "
              "that nothing is fitted or selected on; a scripted policy is one deterministic run. Each number "
              f"links to the file it comes from. {NOT_MEASURED}: not yet measured."]
    return "\n".join(lines)


#: the tables put together from several files, by marker name: (repository root, the document
#: written into, relative to the root) -> Markdown
BUILT: dict[str, Callable[[Path, Path], str]] = {"heldout": heldout}


def table(name: str, root: Path, doc: Path) -> str:
    """The Markdown of the marker ``name`` in the document ``doc`` (relative to ``root``)."""
    if name in BUILT:
        return BUILT[name](root, doc)
    if name.startswith("results/"):
        return file_table(root, name)
    raise TableError(f"unknown table '{name}': a result file under results/ or one of {sorted(BUILT)}")


def render(text: str, root: Path, doc: Path) -> str:
    """``text`` (the document ``doc``) with every marked block regenerated."""
    def block(m: re.Match) -> str:
        name = m.group("name")
        return f"<!-- table:{name} -->\n{table(name, root, doc)}\n<!-- /table:{name} -->"
    opened = OPENING.findall(text)
    closed = [m.group("name") for m in MARKER.finditer(text)]
    if opened != closed:
        unclosed = sorted(set(opened) - set(closed)) or opened
        raise TableError(f"a marker without its closing <!-- /table:NAME --> (or nested): {unclosed}")
    return MARKER.sub(block, text)


def documents(root: Path = ROOT) -> list[Path]:
    """README.md and every Markdown page under docs/, relative to ``root``."""
    docs = sorted(p.relative_to(root) for p in (root / "docs").rglob("*.md"))
    return [Path("README.md"), *docs]


def stale(root: Path = ROOT) -> dict[Path, str]:
    """The documents whose marked blocks differ from the result files: path -> the text they should have."""
    out = {}
    for doc in documents(root):
        text = (root / doc).read_text(encoding="utf-8")
        try:
            new = render(text, root, doc)
        except TableError as exc:
            raise TableError(f"{doc}: {exc}") from None
        if new != text:
            out[doc] = new
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.tables", description=__doc__.split("\n\n")[0])
    parser.add_argument("--check", action="store_true", help="write nothing; exit 1 if a marked block is stale")
    args = parser.parse_args(argv)
    try:
        changed = stale(ROOT)
    except TableError as exc:
        print(f"bench.tables: error: {exc}", file=sys.stderr)
        return 2
    for doc, text in changed.items():
        if args.check:
            print(f"{doc}: stale tables (run python -m bench.tables)")
        else:
            (ROOT / doc).write_text(text, encoding="utf-8")
            print(f"{doc}: tables rewritten")
    if not changed:
        print("every marked table matches the result files")
    return 1 if changed and args.check else 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Tables in the docs generated from result files: each lies between two marker lines
naming it, so this script can rewrite it and a test can check it is what the files give.

A module that makes tables lists them in ``DOC_TABLES`` (a list of :class:`DocTable`)
and is named in :data:`TABLE_MODULES`.

    .venv/bin/python benchmarks/doc_tables.py          # rewrite every table
    .venv/bin/python benchmarks/doc_tables.py --check  # exit 1 where a table is stale
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

#: the repository root and its docs folder
ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
#: the modules (in ``benchmarks/``) whose ``DOC_TABLES`` make the docs' tables
TABLE_MODULES = (
    "tolerance_calibration",
    "pointmaze_tolerances",
    "evaluation_set",
    "flow_planning",
    "cem_seen_radius",
    "benchmark_tables",
    "results_tables",
)


@dataclass(frozen=True)
class DocTable:
    """A generated table: its name (in its markers), the file it is in (relative to the
    repository root) and the function that makes its rows from the result files."""

    name: str
    doc: str
    rows: Callable[[], list[str]]


def markers(name: str) -> tuple[str, str]:
    """The lines before and after the generated table ``name``."""
    return (
        f"<!-- generated table {name}: do not edit, rerun its command -->",
        f"<!-- end of generated table {name} -->",
    )


def with_table(markdown: str, name: str, rows: list[str]) -> str:
    """``markdown`` with the lines between table ``name``'s markers replaced by ``rows``.

    :raises ValueError: if ``markdown`` lacks the markers
    """
    begin, end = markers(name)
    if begin not in markdown or end not in markdown:
        raise ValueError(f"no {begin!r} ... {end!r} lines to put table {name!r} between")
    head, rest = markdown.split(begin, 1)
    _, tail = rest.split(end, 1)
    return head + begin + "\n" + "\n".join(rows) + "\n" + end + tail


def write_table(doc: Path, name: str, rows: list[str]) -> None:
    """Rewrite table ``name`` in ``doc``."""
    doc.write_text(with_table(doc.read_text(), name, rows))


def registered() -> list[DocTable]:
    """Every table of :data:`TABLE_MODULES`."""
    if str(Path(__file__).parent) not in sys.path:
        sys.path.insert(0, str(Path(__file__).parent))
    return [
        table for module in TABLE_MODULES for table in importlib.import_module(module).DOC_TABLES
    ]


def marked_tables() -> list[tuple[str, str]]:
    """The name of every table marked in the README and docs, with the file it is in (a
    table marked twice is listed twice)."""
    found = []
    for path in [ROOT / "README.md", *sorted(DOCS.glob("*.md"))]:
        for line in path.read_text().splitlines():
            if line.startswith("<!-- generated table "):
                name = line.removeprefix("<!-- generated table ").split(":")[0]
                found.append((name, str(path.relative_to(ROOT))))
    return found


def stale_tables() -> list[str]:
    """The tables whose text in the docs differs from what their files give."""
    stale = []
    for table in registered():
        text = (ROOT / table.doc).read_text()
        if with_table(text, table.name, table.rows()) != text:
            stale.append(f"{table.doc}: {table.name}")
    return stale


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only say which tables are stale")
    args = parser.parse_args()
    if args.check:
        stale = stale_tables()
        print("\n".join(stale) or "every table is current")
        sys.exit(1 if stale else 0)
    for table in registered():
        write_table(ROOT / table.doc, table.name, table.rows())
        print(f"{table.doc}: {table.name}")


if __name__ == "__main__":
    main()

"""Every generated table in the README and docs equals what its result files give
(``.venv/bin/python benchmarks/doc_tables.py`` rewrites them), and every marked table
has a maker."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

from doc_tables import ROOT, marked_tables, markers, registered, with_table  # noqa: E402

TABLES = registered()


@pytest.mark.parametrize("table", TABLES, ids=[table.name for table in TABLES])
def test_the_table_in_the_docs_is_what_its_files_give(table) -> None:
    text = (ROOT / table.doc).read_text()
    assert markers(table.name)[1] in text, f"{table.doc}: table {table.name} has no end marker"
    assert with_table(text, table.name, table.rows()) == text, (
        f"{table.doc}: table {table.name} is stale; run .venv/bin/python benchmarks/doc_tables.py"
    )


def test_every_marked_table_has_a_maker() -> None:
    assert sorted(marked_tables()) == sorted((table.name, table.doc) for table in TABLES)

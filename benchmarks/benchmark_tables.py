"""Tables of docs/benchmarks.md made from their result files (:mod:`doc_tables`)."""

from __future__ import annotations

from doc_tables import DocTable

#: the tables this module makes
DOC_TABLES: list[DocTable] = []

"""Every generated table in the docs equals what its result file gives (rerun the
command its markers' section names to update one)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import pointmaze_tolerances  # noqa: E402
import tolerance_calibration  # noqa: E402
from doc_tables import DOCS, markers, with_table  # noqa: E402


def test_the_tolerance_calibration_table_is_the_result_files() -> None:
    doc = (DOCS / "planning.md").read_text()
    rows = tolerance_calibration.table_rows(json.loads(tolerance_calibration.RESULT.read_text()))
    assert with_table(doc, tolerance_calibration.TABLE, rows) == doc


def test_the_pointmaze_tolerances_table_is_the_result_files() -> None:
    doc = (DOCS / "planning.md").read_text()
    rows = tolerance_calibration.table_rows(json.loads(pointmaze_tolerances.RESULT.read_text()))
    assert with_table(doc, pointmaze_tolerances.TABLE, rows) == doc


def test_every_generated_table_in_the_docs_is_checked() -> None:
    """A new generated table needs its own check here (or in test_evaluation_set.py)."""
    checked = {"tolerance_calibration", "pointmaze_tolerances", "evaluation_set"}
    found = set()
    for path in DOCS.glob("*.md"):
        text = path.read_text()
        for line in text.splitlines():
            if line.startswith("<!-- generated table "):
                name = line.removeprefix("<!-- generated table ").split(":")[0]
                assert markers(name)[1] in text, f"{path.name}: table {name} has no end"
                found.add(name)
    assert found == checked

"""The result files' rules (benchmarks/results_provenance.py): each is cited by the docs and
says where it comes from."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

from results_provenance import (  # noqa: E402
    RESULTS,
    broken_rules,
    citations,
    expand_braces,
    has_provenance,
    is_cited,
)


def test_every_result_file_is_cited_and_says_where_it_comes_from() -> None:
    uncited, unknown = broken_rules()
    assert not uncited, f"no doc cites {uncited[:5]}: cite them or git rm them"
    assert not unknown, f"{unknown[:5]} record no provenance"


def test_brace_patterns_stand_for_each_name() -> None:
    assert expand_braces("a_{x,y}.json") == ["a_x.json", "a_y.json"]
    assert expand_braces("p{,_v8}_{s0,s1}.json") == [
        "p_s0.json",
        "p_s1.json",
        "p_v8_s0.json",
        "p_v8_s1.json",
    ]
    assert expand_braces("plain.json") == ["plain.json"]


def test_citations_name_files_folders_and_globs() -> None:
    texts = {
        "doc.md": "Files: `benchmarks/results/runs_x/grid/` and `ptp27_{a,b}_*.json`, "
        "see benchmarks/results/evaluation_set/ for the cells."
    }
    patterns = citations(texts)
    assert {"runs_x/grid", "ptp27_a_*.json", "ptp27_b_*.json", "evaluation_set"} <= patterns
    assert is_cited(RESULTS / "runs_x" / "grid" / "tdm" / "seed0" / "evaluations.csv", patterns)
    assert is_cited(RESULTS / "ptp27_b_100k_s2.json", patterns)
    assert is_cited(RESULTS / "evaluation_set" / "M" / "m" / "seed0" / "alone_pair0.json", patterns)
    assert not is_cited(RESULTS / "ptp27_c_100k.json", patterns)
    assert not is_cited(RESULTS / "runs_x" / "other" / "state.json", patterns)
    # a bare name cites a file directly in the results, not every file of that name
    bare = citations({"doc.md": "each run keeps `state.json` and `evaluations.csv`"})
    assert is_cited(RESULTS / "state.json", bare)
    assert not is_cited(RESULTS / "runs_y" / "grid" / "tdm" / "seed0" / "state.json", bare)


def test_a_legacy_record_vouches_for_its_content_only(tmp_path) -> None:
    """A reconstructed record holds the file's git blob id: rewrite the file and it no
    longer vouches for it; a JSON ``provenance`` must be a record naming a commit."""
    import results_provenance

    path = RESULTS / "legacy_probe_for_the_test.json"
    try:
        path.write_text('{"rows": []}')
        record = {"legacy_probe_for_the_test.json": {"blob": results_provenance.blob(path)}}
        assert has_provenance(path, record)
        path.write_text('{"rows": [1]}')
        assert not has_provenance(path, record)
        path.write_text('{"rows": [], "provenance": null}')
        assert not has_provenance(path, {})
        path.write_text('{"rows": [], "provenance": {"commit": "abc"}}')
        assert has_provenance(path, {})
    finally:
        path.unlink(missing_ok=True)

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

"""The result files' rules (benchmarks/results_provenance.py): each is cited by the docs and
says where it comes from."""

from __future__ import annotations

import re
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

#: what marks a part of a name (between underscores) as the round or version that made
#: it: a bare number (``latent_costs_35``), a word ending in two or more digits other than
#: seeds and segment lengths (``ptp35``, ``her21``, ``runs_tuning33``; ``s01`` and
#: ``seg12`` are settings), a version (``v3``, ``v6a``), a letter after a number other
#: than thousands (``fig1d``; ``40k`` is steps)
ROUND_MARKS = (
    re.compile(r"^\d+$"),
    re.compile(r"^(?!s\d|seed\d|seg\d)[a-z]+\d{2,}$"),
    re.compile(r"^v\d"),
    re.compile(r"\d[a-jl-z]$"),
)


def round_marks(name: str) -> list[str]:
    """The parts of a result file's or folder's name that say which round made it, and
    ``avoid_failed`` (the planner's old flag) if the name holds it."""
    parts = Path(name).stem.split("_")
    marks = [part for part in parts if any(mark.search(part) for mark in ROUND_MARKS)]
    return marks + (["avoid_failed"] if "avoid_failed" in name else [])


def test_round_marks() -> None:
    for name in (
        "ptp35_state_tdm_short_s0.json",
        "planner_comparison_td3_her21_40k.json",
        "planner_comparison_tdm_40k_avoid_failed_v3.json",
        "planner_comparison_td3_her_40k_v6a_reach_spacing.json",
        "latent_costs_35.json",
        "tdm_throughput_34_1env.json",
        "runs_tuning33",
        "runs_fig1d",
    ):
        assert round_marks(name), name
    for name in (
        "ptp_dyn1_state_tdm_long_100k_100ep_s01.json",
        "planner_comparison_sac_her_40k_seg12.json",
        "pointmass_learning_100k_td3_her_seed2.json",
        "tdm_throughput_1env_tdm_2threads.json",
        "ptp_vae10k_tdm_short_s0.json",
        "pointmass_fig1_final_positions.json",
        "runs_fig1",
    ):
        assert not round_marks(name), name


def test_result_names_say_what_a_file_is_not_which_round_made_it() -> None:
    """docs/results.md: a result file is named for what it holds (its kind, task,
    learner, steps, setting, seed), not for the development round or version."""
    marked = {path.name: round_marks(path.name) for path in RESULTS.iterdir()}
    assert not {name: marks for name, marks in marked.items() if marks}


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

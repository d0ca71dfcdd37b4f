"""The seen-state radius benchmark's table (benchmarks/cem_seen_radius.py), on a small
result file."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

from cem_seen_radius import table_rows  # noqa: E402


def test_the_table_pools_the_tasks_of_each_radius_rule() -> None:
    def row(rule: str, radius: float, success: float, plans: int, direct: float) -> dict:
        return {
            "rule": rule,
            "radius": radius,
            "passing_share": 0.5 if rule == "default" else 0.75,
            "episodes": 2,
            "success_rate": success,
            "plans": plans,
            "direct_plan_share": direct,
        }

    result = {
        "settings": {"maze": "PointMaze_Corridors", "model": "tdm_max_tau_25", "seed": 0},
        "rows": [
            row("default", 0.0072, 0.0, 30, 1.0),
            row("default", 0.0072, 0.5, 10, 0.5),
            row("longest_moves", 0.0543, 1.0, 20, 0.25),
            row("longest_moves", 0.0543, 0.5, 20, 0.0),
        ],
    }
    header, rule, default, longest = table_rows(result)
    assert header.startswith("| PointMaze_Corridors, tdm_max_tau_25 seed 0 (tuning set)")
    assert rule.count("---") == 5
    assert default == "| default (2x the median spacing) | 0.007 | 50% | 1 of 4 | 35 of 40 |"
    assert longest == "| longest moves | 0.054 | 75% | 3 of 4 | 5 of 40 |"

"""The flow benchmark's table (benchmarks/flow_planning.py), on a small result file."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

from flow_planning import PLANNERS, table_rows  # noqa: E402


def test_the_table_gives_each_planner_its_success_and_plan_time() -> None:
    result = {
        "episodes": 20,
        "models": [
            {
                "model": "tests/fixtures",
                "fit": {"fit_s": 20.44, "fit_steps": 1450},
                "rows": [
                    {"planner": "cem", "success": 1.0, "plan_ms": 159.1},
                    {"planner": "cem_flow", "success": 0.95, "plan_ms": 709.5},
                    {"planner": "paper", "success": 0.0, "plan_ms": 106.2},
                ],
            }
        ],
    }
    header, rule, row = table_rows(result)
    assert header == "| model | flow fit | " + " | ".join(PLANNERS) + " |"
    assert rule.count("---") == 2 + len(PLANNERS)
    assert row == (
        "| tests/fixtures | 20.4 s, 1450 steps | 100%, 159 ms a plan | 95%, 710 ms a plan "
        "| 0%, 106 ms a plan | not run |"
    )

"""Small shared pieces: a wrapper's plan statistics per plan, and computing a function
once per distinct row."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_ptp.common.row_cache import rows_once
from sb3_ptp.planning.plans import Plan, PlanStats


def plan(subgoals: int, seconds: float) -> Plan:
    return Plan(
        step=0,
        start=np.zeros(2),
        goal=np.ones(2),
        subgoals=np.zeros((subgoals, 2)),
        segment_values=np.zeros(subgoals + 1),
        objective=0.0,
        seconds=seconds,
    )


def test_plan_stats_average_over_the_plans() -> None:
    stats = PlanStats()
    assert stats.ms_per_plan == 0.0 and stats.direct_share == 0.0  # before any plan
    for subgoals, seconds in ((0, 0.1), (2, 0.2), (0, 0.3), (1, 0.2)):
        stats.record(plan(subgoals, seconds))
    assert stats.ms_per_plan == pytest.approx(200.0)
    assert stats.direct_share == 0.5
    assert stats.per_plan(stats.subgoals) == 0.75


def test_rows_once_computes_each_distinct_row_once() -> None:
    calls: list[int] = []

    def double(rows: np.ndarray) -> np.ndarray:
        calls.append(len(rows))
        return 2 * rows

    cache: dict[bytes, np.ndarray] = {}
    rows = np.array([[1.0, 2.0], [3.0, 4.0], [1.0, 2.0]])
    np.testing.assert_array_equal(rows_once(cache, rows, double), 2 * rows)
    again = np.array([[3.0, 4.0], [5.0, 6.0]])
    np.testing.assert_array_equal(rows_once(cache, again, double), 2 * again)
    assert calls == [3, 1]  # the repeated row of one call is computed with it; seen rows never

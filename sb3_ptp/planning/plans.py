"""What a planner records of its plans, and which planned segments repeat a failed one."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: a segment that overran its budget is not planned again: no segment from within this
#: fraction of its length of where it failed to as near its sub-goal (``failed_region``;
#: 1.0 fixed a SAC+HER cell and cost seven TD3+HER ones: docs/planning.md)
FAILED_REGION_FRACTION = 0.5


@dataclass
class Plan:
    """One (re)planning: what CEM chose and what the value function thought of it.

    :param step: episode step at which the plan was made
    :param start: achieved goal at that step
    :param goal: the episode's goal
    :param subgoals: ``(n, goal_dim)`` remaining sub-goals, in order
    :param segment_values: ``(n + 1,)`` value of each segment, ``V(start, s_1, T)`` first
    :param objective: the planning objective of the plan (``"steps"``: minus its steps)
    :param seconds: wall-clock time spent planning
    :param value_seconds: of which in the value function (the compute floor)
    :param segment_steps: ``(n + 1,)`` steps expected for each segment (``"steps"``)
    :param direct_steps: steps expected going straight to the goal (``"steps"``)
    :param reason: why this plan was chosen
    """

    step: int
    start: np.ndarray
    goal: np.ndarray
    subgoals: np.ndarray
    segment_values: np.ndarray
    objective: float
    seconds: float
    value_seconds: float = 0.0
    segment_steps: np.ndarray | None = None
    direct_steps: float | None = None
    reason: str = ""


@dataclass
class PlanStats:
    """Running totals over every plan a wrapper made (for latency and diagnostics)."""

    plans: int = 0
    seconds: float = 0.0
    value_seconds: float = 0.0
    subgoals: int = 0
    direct: int = 0

    def record(self, plan: Plan) -> None:
        self.plans += 1
        self.seconds += plan.seconds
        self.value_seconds += plan.value_seconds
        self.subgoals += len(plan.subgoals)
        self.direct += int(len(plan.subgoals) == 0)


def repeats_failure(
    failures: list[tuple[np.ndarray, np.ndarray]],
    sources: np.ndarray,
    targets: np.ndarray,
    fraction: float = FAILED_REGION_FRACTION,
) -> np.ndarray:
    """Which segments ``sources -> targets`` repeat one that failed: the source within
    ``fraction`` of the failed segment's length of where it failed, and the target as near
    its sub-goal. ``sources`` and ``targets`` (``(..., goal_dim)``) broadcast against each
    other: ``(m, d)`` and ``(m, d)`` pair them row by row, ``(a, 1, d)`` and ``(1, b, d)``
    give every source with every target, ``(a, b)``.

    A sub-goal the policy could not reach in its budget is one its value is wrong about
    from there (it expected the steps, the policy did not take them); the same segment
    planned again would fail the same way.
    """
    repeats = np.zeros(np.broadcast_shapes(sources.shape[:-1], targets.shape[:-1]), dtype=bool)
    for where, subgoal in failures:
        radius = fraction * float(np.linalg.norm(subgoal - where))
        near_where = np.linalg.norm(sources - where, axis=-1) <= radius
        repeats |= near_where & (np.linalg.norm(targets - subgoal, axis=-1) <= radius)
    return repeats

"""What a planner records of its plans."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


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

    def per_plan(self, total: float) -> float:
        """``total`` (one of these totals) averaged over the plans; 0 before any plan."""
        return total / max(self.plans, 1)

    @property
    def ms_per_plan(self) -> float:
        """Mean milliseconds a plan took."""
        return 1000 * self.per_plan(self.seconds)

    @property
    def direct_share(self) -> float:
        """Share of the plans that went straight to the goal (no sub-goals)."""
        return self.per_plan(self.direct)

"""Sub-goal planning with goal-conditioned value functions (paper Section 3, Eq. 3)."""

from sb3_ptp.planning.cem import CEM, CEMResult
from sb3_ptp.planning.values import (
    FunctionValue,
    HerValue,
    TDMValue,
    ValueAdapter,
    make_value_adapter,
)
from sb3_ptp.planning.wrapper import Plan, PlanningWrapper, planning_objective, steps_needed

__all__ = [
    "CEM",
    "CEMResult",
    "FunctionValue",
    "HerValue",
    "Plan",
    "PlanningWrapper",
    "TDMValue",
    "ValueAdapter",
    "make_value_adapter",
    "planning_objective",
    "steps_needed",
]

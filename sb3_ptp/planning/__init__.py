"""Sub-goal planning with goal-conditioned values (paper Section 3, Eq. 3): CEM over
sub-goals and graph search over seen states, both by the policy's own step counts."""

from sb3_ptp.planning.cem import CEM, CEMResult
from sb3_ptp.planning.graph import GraphSearch, all_pairs_shortest_paths, shortest_paths_from
from sb3_ptp.planning.objective import plan_steps, planning_objective, steps_needed
from sb3_ptp.planning.plans import Plan, PlanStats, repeats_failure
from sb3_ptp.planning.support import SeenStates
from sb3_ptp.planning.values import (
    FunctionValue,
    HerValue,
    TDMValue,
    ValueAdapter,
    calibrated_tolerances,
    make_value_adapter,
    sparse_reward_steps,
    tdm_steps,
)
from sb3_ptp.planning.wrapper import PlanningWrapper

__all__ = [
    "CEM",
    "CEMResult",
    "FunctionValue",
    "GraphSearch",
    "HerValue",
    "Plan",
    "PlanStats",
    "PlanningWrapper",
    "SeenStates",
    "TDMValue",
    "ValueAdapter",
    "all_pairs_shortest_paths",
    "shortest_paths_from",
    "calibrated_tolerances",
    "make_value_adapter",
    "plan_steps",
    "planning_objective",
    "repeats_failure",
    "sparse_reward_steps",
    "steps_needed",
    "tdm_steps",
]
